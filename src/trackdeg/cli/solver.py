"""``trackdeg solve``, ``trackdeg sweep`` and ``trackdeg receptance``: the physics core on one case file.

Exit codes: 0 a converged result, 2 bad input (a message naming the file and the key; nothing
is printed to stdout), 3 a result that did not converge (:data:`EXIT_NOT_CONVERGED`: printed
in full, its error parts and the failing one on stderr and in the output).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer

from trackdeg.cli.app import app, fail
from trackdeg.errors import CaseFileError, ConvergenceWarning, ParameterError
from trackdeg.units import KMH_PER_M_PER_S, N_PER_M_PER_MN_PER_M

if TYPE_CHECKING:
    from trackdeg.io.case import Case

CaseArg = Annotated[Path, typer.Argument(help="Case file (JSON, schemas/v1/case.schema.json).")]

#: Exit code of a command whose result (or one of whose results) did not converge: the numbers are
#: printed, with their error estimate, but they are not within the tolerance.
EXIT_NOT_CONVERGED = 3


def _load(path: Path) -> Case:
    from trackdeg.io.case import load_case

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            case = load_case(path)
    except CaseFileError as exc:
        raise fail(str(exc)) from exc
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    return case


@app.command()
def solve(
    case: CaseArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """Energy dissipated in each ballast damper per wheel passage, and the indicators.

    Exit code 0 converged, 2 bad input, 3 not converged (the numbers are printed with their
    error estimate and the part that failed)."""
    from rich.console import Console
    from rich.table import Table

    from trackdeg.cli.ingest import literal
    from trackdeg.io.case import solve_case

    c = _load(case)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            result = solve_case(c)
    except ParameterError as exc:
        key = "speed_kmh" if exc.parameter == "speed" else exc.parameter
        raise fail(f"{case}: {key}: {exc.problem}") from exc
    except CaseFileError as exc:
        raise fail(str(exc)) from exc
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    if as_json:
        typer.echo(json.dumps(result.to_dict(), indent=2))
    else:
        console = Console()
        # the file name is the user's text: a Text is never parsed as Rich markup
        table = Table(title=literal(f"{case.name}: {c.speed * KMH_PER_M_PER_S:.0f} km/h, N = {c.track.n_supports}"))
        table.add_column("support", justify="right")
        table.add_column("k_b [MN/m]", justify="right")
        table.add_column("E [J]", justify="right")
        table.add_column("DD [J]", justify="right")
        for i, e in enumerate(result.energy):
            dd = f"{result.dd[i]:+.4f}" if i < result.dd.size else ""
            mark = " *" if i in c.track.degraded else ""
            k_b = c.track.supports[i].ballast_stiffness / N_PER_M_PER_MN_PER_M  # N/m -> MN/m
            table.add_row(f"{i}{mark}", f"{k_b:.1f}", f"{e:.4f}", dd)
        console.print(table)
        console.print(
            f"RMS {result.rms:.4f} J   RMS(DD) {result.rms_dd:.4f} J   MDD {result.mdd:.4f} J at DD index "
            f"{result.mdd_index}   uniform E {result.uniform_energy:.4f} J", markup=False
        )
        s = result.settings
        console.print(f"{s['status']}; nh = {s['sleeper_harmonics']} (Nt = {s['harmonics_nt']}, checked against "
                      f"{_reference_text(s)}), period check: {s['period_check']}", soft_wrap=True, markup=False)
    if not result.converged:
        raise typer.Exit(EXIT_NOT_CONVERGED)


def _reference_text(s: dict) -> str:  # type: ignore[type-arg]
    if s["truncation_check"] == "pair":
        return f"nh = {s['truncation_reference_harmonics']} and the uniform-track proxy"
    if s["truncation_check"] == "uniform-series":
        return f"the uniform track's series to nh = {s['truncation_reference_harmonics']}"
    return "a supplied estimate"


@app.command()
def receptance(
    case: CaseArg,
    support: Annotated[
        int | None, typer.Option(help="Support index in the period (default: first degraded, else 0).")
    ] = None,
    midspan: Annotated[bool, typer.Option("--midspan", help="Halfway between the support and the next.")] = False,
    fmin: Annotated[float, typer.Option(help="Lowest frequency [Hz].")] = 5.0,
    fmax: Annotated[float, typer.Option(help="Highest frequency [Hz].")] = 2500.0,
    points: Annotated[int, typer.Option(help="Number of frequencies (log-spaced).")] = 400,
    tolerance: Annotated[float, typer.Option(
        help="Target truncation error, relative to |alpha| at every frequency; nh is chosen for it.")] = 0.01,
    harmonics: Annotated[int | None, typer.Option(help="Pin the sleeper harmonics nh instead.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Stationary rail receptance (displacement / force) of the case's track period.

    The sleeper harmonics are chosen for the requested frequencies (the truncation error
    grows with frequency) to --tolerance of |alpha|; exit code 3 if it could not be reached."""
    from trackdeg.core.receptance import receptance as track_receptance

    c = _load(case)
    if not 0 < fmin < fmax:
        raise fail(f"--fmin/--fmax: need 0 < fmin < fmax, got {fmin}, {fmax}")
    if points < 2:
        raise fail(f"--points: need at least 2, got {points}")
    try:
        r = track_receptance(c.track, np.geomspace(fmin, fmax, points), support=support, midspan=midspan,
                             sleeper_harmonics=harmonics, tolerance=tolerance)
    except ParameterError as exc:
        raise fail(f"{case}: --{exc.parameter}: {exc.problem}") from exc
    status = (f"nh = {r.sleeper_harmonics}, estimated truncation error {r.error_estimate:.3g} of |alpha| "
              f"(target {tolerance if harmonics is None else 0.01:g})")
    if as_json:
        out = {
            "frequency_Hz": r.frequency.tolist(),
            "receptance_re_m_per_N": r.receptance.real.tolist(),
            "receptance_im_m_per_N": r.receptance.imag.tolist(),
            "peaks_Hz": r.peaks_Hz.tolist(),
            "position_m": r.position,
            "sleeper_harmonics": r.sleeper_harmonics,
            "error_estimate": None if not np.isfinite(r.error_estimate) else r.error_estimate,
            "tolerance": tolerance if harmonics is None else None,
            "converged": r.converged,
        }
        typer.echo(json.dumps(out))
    else:
        typer.echo(f"receptance at x = {r.position:.3f} m of the period ({status}); peaks of |alpha|:")
        for f in r.peaks_Hz:
            i = int(np.argmin(np.abs(r.frequency - f)))
            typer.echo(f"  {f:8.1f} Hz   |alpha| = {abs(r.receptance[i]):.3e} m/N")
    if not r.converged:
        typer.echo(f"warning: receptance NOT CONVERGED: {status}", err=True)
        raise typer.Exit(EXIT_NOT_CONVERGED)


@app.command()
def sweep(
    case: CaseArg,
    speeds: Annotated[str, typer.Option(help="START:STOP:STEP (inclusive) or a comma list [km/h].")] = "10:300:5",
    jobs: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """The indicators over a speed range (the x-axis of every figure in the paper).

    Every speed is checked as a single solve is; the automatic harmonic count is carried from
    one speed to the next. Exit code 3 if any speed did not converge."""
    from trackdeg.pipeline.sweep import sweep_case

    if jobs < 1:
        raise fail(f"--jobs: need at least 1 worker process, got {jobs}")
    c = _load(case)
    try:
        from trackdeg.pipeline.sweep import parse_speeds

        kmh = parse_speeds(speeds)
        if kmh.size == 0:
            raise ParameterError("speeds", "no speed given")
        critical_kmh = c.track.critical_speed() * KMH_PER_M_PER_S  # m/s -> km/h
        for v in kmh:  # every speed checked before any solve
            if not 0 < v < critical_kmh:
                raise ParameterError("speeds", f"{v:g} km/h is not in (0, critical speed {critical_kmh:.0f} km/h)")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            # N1/N3 that the case leaves open are chosen again at every speed
            results = sweep_case(c, list(kmh / KMH_PER_M_PER_S), jobs=jobs)  # km/h -> m/s
    except ParameterError as exc:
        name = "--speeds" if exc.parameter in ("speeds", "speed") else exc.parameter
        raise fail(f"{case}: {name}: {exc.problem}") from exc
    except CaseFileError as exc:
        raise fail(str(exc)) from exc
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    out = {
        "speed_kmh": kmh.tolist(),
        "rms_J": [r.rms for r in results],
        "mdd_J": [r.mdd for r in results],
        "mdd_index": [r.mdd_index for r in results],
        "rms_dd_J": [r.rms_dd for r in results],
        "dd_degraded_J": [None if np.isnan(r.dd_degraded) else r.dd_degraded for r in results],
        "uniform_energy_J": [r.uniform_energy for r in results],
        "converged": [r.converged for r in results],
        "error_estimate": [r.error_estimate for r in results],
        "truncation_error": [r.settings["truncation_error"] for r in results],
        "period_error": [r.settings["period_error"] for r in results],
        "sleeper_harmonics": [r.settings["sleeper_harmonics"] for r in results],
    }
    if as_json:
        typer.echo(json.dumps(out))
    else:
        typer.echo(f"{'km/h':>7} {'RMS [J]':>9} {'MDD [J]':>9} {'at':>4} {'RMS(DD)':>9} {'E_uni [J]':>9} {'nh':>3} "
                   f"{'error':>7}")
        for i, v in enumerate(kmh):
            flag = "" if out["converged"][i] else "  (not converged)"
            typer.echo(f"{v:7.1f} {out['rms_J'][i]:9.4f} {out['mdd_J'][i]:9.4f} {out['mdd_index'][i]:4d} "
                       f"{out['rms_dd_J'][i]:9.4f} {out['uniform_energy_J'][i]:9.4f} {out['sleeper_harmonics'][i]:3d} "
                       f"{out['error_estimate'][i]:7.2%}{flag}")
    if not all(out["converged"]):
        raise typer.Exit(EXIT_NOT_CONVERGED)
