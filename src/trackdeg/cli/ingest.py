"""``trackdeg sections`` and ``trackdeg synth``: measured profiles -> model sections, and
synthetic networks with known hotspots.

Bad input exits with code 2, listing every problem (file, row, column) on stderr; nothing is
printed to stdout or written then.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from trackdeg.cli.app import app, fail
from trackdeg.errors import InputError, ParameterError, SectionError, TrackdegError
from trackdeg.network.detection import DEFAULT_HALF_WINDOW, DEFAULT_MERGE_GAP, DEFAULT_THRESHOLD

#: Warnings printed one by one; the rest are counted.
WARNINGS_SHOWN = 50


@app.command()
def sections(
    profile: Annotated[Path, typer.Argument(help="Profile file (CSV or Parquet), docs/INPUT.md.")],
    operations: Annotated[Path, typer.Argument(help="Operations file (CSV), docs/INPUT.md.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list of sections.")] = False,
    mode: Annotated[str, typer.Option(help="idealised | measured")] = "idealised",
    threshold: Annotated[float, typer.Option(help="Degraded below this r [-].")] = DEFAULT_THRESHOLD,
    window: Annotated[int, typer.Option(help="Half window W of the rolling median [sleepers].")] = DEFAULT_HALF_WINDOW,
    merge_gap: Annotated[int, typer.Option(help="Merge hotspots this close [sleepers].")] = DEFAULT_MERGE_GAP,
    n1: Annotated[int | None, typer.Option(help="N1 (default: solver calibration).")] = None,
    n3: Annotated[int | None, typer.Option(help="N3 (default: solver calibration).")] = None,
) -> None:
    """The hotspots of a measured network as model sections (N1 / N2 / N3), per direction,
    for each track's fastest traffic class."""
    from trackdeg.pipeline.mapping import map_network

    for path in (profile, operations):
        if not path.is_file():
            raise fail(f"{path}: no such file")
    try:
        result = map_network(profile, operations, mode=mode, half_window=window,
                             threshold=threshold, merge_gap=merge_gap, n1=n1, n3=n3)
    except InputError as exc:
        raise fail(str(exc)) from exc
    except (SectionError, ParameterError) as exc:
        raise fail(str(exc)) from exc
    except TrackdegError as exc:
        raise fail(str(exc), code=1) from exc
    for w in result.warnings[:WARNINGS_SHOWN]:
        typer.echo(f"warning: {w}", err=True)
    if len(result.warnings) > WARNINGS_SHOWN:
        typer.echo(f"warning: ... and {len(result.warnings) - WARNINGS_SHOWN} more warnings", err=True)
    if as_json:
        typer.echo(json.dumps([s.to_dict() for s in result.sections], indent=1))
        return
    from rich.console import Console
    from rich.table import Table

    console = Console()
    if not console.is_terminal:
        console = Console(width=160)  # piped or captured: do not truncate the columns
    tracks = Table(title=f"{profile.name}: {result.n_rows} rows, {len(result.summaries)} tracks")
    for col in ("line", "track", "length [m]", "sleepers", "mean k [MN/m]", "CoV", "degraded",
                "hotspots"):
        tracks.add_column(col, justify="right")
    for s in result.summaries:
        d = s.to_dict()
        tracks.add_row(s.line_id, s.track, f"{s.length:.0f}", str(s.n_sleepers),
                       f"{d['stiffness_mean_MN_per_m']:.1f}", f"{s.cov:.3f}",
                       f"{s.share_degraded:.2%}", str(s.n_hotspots))
    console.print(tracks)
    table = Table(title=f"{len(result.sections)} sections ({mode})")
    for col in ("line", "track", "dir", "sleepers", "chainage [m]", "N2", "min r",
                "baseline [MN/m]", "N1", "N3", "traffic"):
        table.add_column(col, justify="right")
    for sec in result.sections:
        d = sec.to_dict()
        table.add_row(d["line_id"], d["track"], d["direction"],
                      f"{d['first_sleeper']}-{d['last_sleeper']}", f"{d['chainage_m']:.1f}",
                      str(d["n_degraded"]), f"{d['min_r']:.2f}", f"{d['baseline_MN_per_m']:.1f}",
                      str(d["n1"]), str(d["n3"]), str(d["traffic"]))
    console.print(table)


@app.command()
def synth(
    outdir: Annotated[Path, typer.Argument(help="Folder for profile.csv, operations.csv, truth.json.")],
    km: Annotated[float, typer.Option(help="Total track length [km] (all tracks).")] = 5.0,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
) -> None:
    """Write a synthetic measured network with known injected hotspots."""
    from trackdeg.testing.synthetic import write_network

    if not (km > 0):
        raise fail(f"--km must be > 0, got {km}")
    try:
        paths = write_network(outdir, km, seed)
    except ParameterError as exc:
        raise fail(str(exc)) from exc
    truth = json.loads(paths["truth"].read_text(encoding="utf-8"))
    typer.echo(f"wrote {paths['profile']}, {paths['operations']}, {paths['truth']}: "
               f"{len(truth['tracks'])} tracks, {len(truth['hotspots'])} injected hotspots")
