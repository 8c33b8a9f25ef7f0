"""``trackdeg study`` and ``trackdeg design``: the paper's parametric studies and its design
chart (§3 of Sadri, Lu & Steenbergen 2019) from the command line.

Heavy imports (pandas, matplotlib) stay inside the commands so that ``trackdeg --help`` stays
fast; the study names and the defaults of Table 1 come from :mod:`trackdeg.studies.names` and
:mod:`trackdeg.studies.cases`, which import neither.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from trackdeg.cli.app import app, fail
from trackdeg.core.params import RAIL_PROFILES, TABLE1
from trackdeg.studies.cases import NOMINAL_RAIL, PAD_RANGE_MN, STUDY_MAX_HARMONICS
from trackdeg.studies.names import STUDY_NAMES


@app.command()
def study(
    name: Annotated[str, typer.Argument(help=f"One of: {', '.join(STUDY_NAMES)}, or all.")],
    out: Annotated[Path, typer.Option(help="Output folder; each study writes OUT/NAME/.")] = Path("study"),
    jobs: Annotated[int, typer.Option(help="Worker processes (default: all cores).")] = 0,
    resolution: Annotated[
        str, typer.Option(help="full (10-300 km/h in 5 km/h steps) or coarse (a quick look).")
    ] = "full",
    max_harmonics: Annotated[
        int, typer.Option(help="Largest sleeper harmonics nh of the automatic, checked choice; rows needing more "
                          "are flagged converged=False (the solver allows up to 24).")
    ] = STUDY_MAX_HARMONICS,
) -> None:
    """Reproduce a figure of the paper: PNG + CSV + summary.md in OUT/NAME/.

    Every solve takes the solver's automatic, truncation-checked harmonics (up to
    --max-harmonics), carried along each curve; every row carries converged, error_estimate
    and sleeper_harmonics, and summary.md counts the rows that are not converged.
    """
    import os
    from dataclasses import replace

    from trackdeg.errors import ParameterError
    from trackdeg.studies import RESOLUTIONS, run_study
    from trackdeg.studies.cases import not_converged

    names = list(STUDY_NAMES) if name == "all" else [name]
    if name != "all" and name not in STUDY_NAMES:
        raise fail(f"unknown study {name!r}; valid: {', '.join(STUDY_NAMES)}, all")
    if resolution not in RESOLUTIONS:
        raise fail(f"--resolution: unknown {resolution!r}; valid: {', '.join(RESOLUTIONS)}")
    if jobs < 0:
        raise fail(f"--jobs: must be >= 0 (0 = all cores), got {jobs}")
    if max_harmonics < 1:
        raise fail(f"--max-harmonics: must be >= 1, got {max_harmonics}")
    res = replace(RESOLUTIONS[resolution], max_harmonics=max_harmonics)
    jobs = jobs or (os.cpu_count() or 1)
    t_all = time.perf_counter()
    for n in names:
        t0 = time.perf_counter()
        try:
            folder, tables = run_study(n, out, res=res, jobs=jobs)
        except ParameterError as exc:
            raise fail(str(exc)) from exc
        typer.echo(f"{n}: {time.perf_counter() - t0:.0f} s -> {folder}/summary.md")
        bad = not_converged(tables)
        if bad:
            typer.echo(f"note: {n}: {sum(bad.values())} row(s) not converged "
                       f"({', '.join(f'{t}.csv: {k}' for t, k in bad.items())}); see summary.md", err=True)
    if len(names) > 1:
        typer.echo(f"all studies: {time.perf_counter() - t_all:.0f} s")


@app.command()
def design(
    speed: Annotated[float, typer.Option("--speed", help="Operating speed, km/h.")],
    ballast_stiffness: Annotated[
        float, typer.Option("--ballast-stiffness", help="Ballast/subgrade stiffness k_b per support [MN/m].")
    ],
    r: Annotated[float, typer.Option("--r", help="Stiffness ratio r = k_b,0/k_b,1 of the degraded support.")] = 0.25,
    rail: Annotated[str, typer.Option(help=f"Rail profile: {' or '.join(RAIL_PROFILES)}.")] = NOMINAL_RAIL.name,
    unsprung_mass: Annotated[float, typer.Option(help="Unsprung wheel mass, kg.")] = TABLE1["unsprung_mass"].nominal,
    pad_min: Annotated[float, typer.Option(help="Lowest pad stiffness [MN/m].")] = PAD_RANGE_MN[0],
    pad_max: Annotated[float, typer.Option(help="Highest pad stiffness [MN/m].")] = PAD_RANGE_MN[1],
    points: Annotated[int, typer.Option(help="Pad stiffnesses on the curve (log-spaced).")] = 25,
    max_harmonics: Annotated[
        int, typer.Option(help="Largest sleeper harmonics nh of the automatic, checked choice; points needing "
                          "more are flagged not converged.")
    ] = STUDY_MAX_HARMONICS,
    jobs: Annotated[int, typer.Option(help="Worker processes (default: all cores).")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    out: Annotated[
        Path | None, typer.Option(help="Also write design.png and design.csv into this folder.")
    ] = None,
) -> None:
    """The pad stiffness that minimises expected degradation (MDD, and RMS) for your track.

    The design chart of §3.6 in the paper for one speed and ballast stiffness: MDD and RMS
    over pad stiffness, with one degraded support of ratio r (constant damping ratio).
    Harmonics are the solver's automatic, checked choice (up to --max-harmonics); points
    whose error estimate exceeds 0.5 % are marked and noted.
    """
    import os

    from trackdeg.core.params import Wheel, rail_profile
    from trackdeg.errors import ParameterError
    from trackdeg.studies import design as run_design
    from trackdeg.studies import plot_design
    from trackdeg.studies.cases import count_not_converged

    if not speed > 0:
        raise fail(f"--speed: must be > 0 km/h, got {speed}")
    if not ballast_stiffness > 0:
        raise fail(f"--ballast-stiffness: must be > 0 MN/m, got {ballast_stiffness}")
    if jobs < 0:
        raise fail(f"--jobs: must be >= 0 (0 = all cores), got {jobs}")
    try:
        result = run_design(
            speed, ballast_stiffness, ratio=r, pad_range_MN=(pad_min, pad_max), points=points,
            rail=rail_profile(rail), wheel=Wheel(unsprung_mass=unsprung_mass), max_harmonics=max_harmonics,
            jobs=jobs or (os.cpu_count() or 1), show_progress=not as_json,
        )
    except ParameterError as exc:
        option = {"rail_profile": "rail", "pad_range": "pad-min/--pad-max", "speed": "speed"}.get(
            exc.parameter, exc.parameter.replace("_", "-"))
        raise fail(f"--{option}: {exc.problem}") from exc
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        result.curve.to_csv(out / "design.csv", index=False)
        plot_design(result, out / "design.png")
    flagged = count_not_converged(result.curve)
    note = (f"note: {flagged} of {len(result.curve)} points not converged (error estimate above 0.5 %; "
            f"column converged, error_estimate); a higher --max-harmonics may converge them") if flagged else ""
    if as_json:
        typer.echo(json.dumps(result.to_dict()))
        if note:
            typer.echo(note, err=True)
        return
    typer.echo(f"{speed:g} km/h, k_b = {ballast_stiffness:g} MN/m, r = {r:g}, {rail}, m_w = {unsprung_mass:g} kg")
    typer.echo(f"{'k_p [MN/m]':>11} {'MDD [J]':>9} {'RMS [J]':>9} {'nh':>3} {'error':>7}")
    c = result.curve
    for kp, mdd, rms, nh, err, ok in zip(c["kp_MN"], c["mdd_J"], c["rms_J"], c["sleeper_harmonics"],
                                         c["error_estimate"], c["converged"], strict=True):
        typer.echo(f"{kp:11.1f} {mdd:9.4f} {rms:9.4f} {nh:3d} {err:7.2%}{'' if ok else '  NOT CONVERGED'}")
    for label, k, value, ok in (("MDD", result.kp_opt_mdd_MN, result.mdd_min_J, result.mdd_opt_converged),
                                ("RMS", result.kp_opt_rms_MN, result.rms_min_J, result.rms_opt_converged)):
        typer.echo(f"pad stiffness minimising {label}: {k:.0f} MN/m ({label} {value:.4f} J)"
                   f"{'' if ok else '  NOT CONVERGED (taken from points that are not)'}")
    for label, k in (("MDD", result.kp_opt_mdd_MN), ("RMS", result.kp_opt_rms_MN)):
        if k <= pad_min * 1.0001 or k >= pad_max * 0.9999:
            typer.echo(f"note: the {label} optimum lies at the end of the range searched", err=True)
    if note:
        typer.echo(note, err=True)
    if out is not None:
        typer.echo(f"curve: {out / 'design.csv'}, figure: {out / 'design.png'}")
