"""``trackdeg sections`` and ``trackdeg synth``: measured profiles -> model sections, and
synthetic networks with known hotspots.

Bad input exits with code 2, listing every problem (file, row, column) on stderr; nothing is
printed to stdout or written then. Every string that comes from the user (ids, traffic names,
file names) reaches the console as literal text (:func:`literal`): no Rich markup in an id is
interpreted, and control characters are shown escaped.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer

from trackdeg.cli.app import app, fail
from trackdeg.cli.options import MergeGapOpt, ModeOpt, ThresholdOpt, WindowOpt, detection_settings
from trackdeg.errors import InputError, ParameterError, SectionError, TrackdegError
from trackdeg.network.detection import DEFAULT_HALF_WINDOW, DEFAULT_MERGE_GAP, DEFAULT_THRESHOLD

#: Warnings printed one by one; the rest are counted.
WARNINGS_SHOWN = 50
#: The largest synthetic network ``trackdeg synth`` writes [track-km] (10,000 km: ~17 M sleepers,
#: ~0.5 GB of CSV, ~0.27 GB of Parquet).
SYNTH_MAX_KM = 10_000.0

if TYPE_CHECKING:
    from rich.text import Text


def printable(value: object) -> str:
    """``str(value)`` with every non-printable character (control characters, line breaks)
    written as its escape (``\\x1b``, ``\\n``), so console output keeps one line per row and no
    terminal escape sequence from a file reaches the terminal."""
    text = str(value)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def literal(value: object) -> Text:
    """``value`` as a Rich :class:`~rich.text.Text` shown exactly as written (``[bold]x[/]``
    stays ``[bold]x[/]``: a Text is never parsed for markup), via :func:`printable`."""
    from rich.text import Text

    return Text(printable(value))


def check_input_files(*paths: Path) -> None:
    """Exit 2 naming the first of ``paths`` that cannot be read as an input file: missing, a
    directory, not a regular file, unreadable (:func:`trackdeg.io.readers.input_file_problem`)."""
    from trackdeg.io.readers import input_file_problem

    for path in paths:
        problem = input_file_problem(path)
        if problem is not None:
            raise fail(f"{printable(path)}: {problem}")


@app.command()
def sections(
    profile: Annotated[Path, typer.Argument(help="Profile file (CSV or Parquet), docs/INPUT.md.")],
    operations: Annotated[Path, typer.Argument(help="Operations file (CSV), docs/INPUT.md.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list of sections.")] = False,
    mode: ModeOpt = "idealised",
    threshold: ThresholdOpt = DEFAULT_THRESHOLD,
    window: WindowOpt = DEFAULT_HALF_WINDOW,
    merge_gap: MergeGapOpt = DEFAULT_MERGE_GAP,
    n1: Annotated[int | None, typer.Option(help="N1 (default: solver calibration).")] = None,
    n3: Annotated[int | None, typer.Option(help="N3 (default: solver calibration).")] = None,
) -> None:
    """The hotspots of a measured network as model sections (N1 / N2 / N3), per direction,
    for each track's fastest traffic class."""
    from trackdeg.network.sections import check_section_keys
    from trackdeg.pipeline.mapping import map_network

    check_input_files(profile, operations)
    detection = detection_settings(threshold, window, merge_gap, mode)  # the settings `run` takes
    try:
        result = map_network(profile, operations, n1=n1, n3=n3, **detection.as_mapping())
        check_section_keys(result.sections)
    except InputError as exc:
        raise fail(str(exc)) from exc
    except (SectionError, ParameterError) as exc:
        raise fail(str(exc)) from exc
    except TrackdegError as exc:
        raise fail(str(exc), code=1) from exc
    for w in result.warnings[:WARNINGS_SHOWN]:
        typer.echo(f"warning: {printable(w)}", err=True)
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
    title = literal(profile.name).append(f": {result.n_rows} rows, {len(result.summaries)} tracks")
    tracks = Table(title=title)
    for col in ("line", "track", "length [m]", "sleepers", "mean k [MN/m]", "CoV", "degraded",
                "hotspots"):
        tracks.add_column(col, justify="right")
    for s in result.summaries:
        d = s.to_dict()
        tracks.add_row(literal(s.line_id), literal(s.track), f"{s.length:.0f}", str(s.n_sleepers),
                       f"{d['stiffness_mean_MN_per_m']:.1f}", f"{s.cov:.3f}",
                       f"{s.share_degraded:.2%}", str(s.n_hotspots))
    console.print(tracks)
    table = Table(title=f"{len(result.sections)} sections ({mode})")
    for col in ("line", "track", "dir", "sleepers", "chainage [m]", "N2", "min r",
                "baseline [MN/m]", "N1", "N3", "traffic"):
        table.add_column(col, justify="right")
    for sec in result.sections:
        d = sec.to_dict()
        table.add_row(literal(d["line_id"]), literal(d["track"]), d["direction"],
                      f"{d['first_sleeper']}-{d['last_sleeper']}", f"{d['chainage_m']:.1f}",
                      str(d["n_degraded"]), f"{d['min_r']:.2f}", f"{d['baseline_MN_per_m']:.1f}",
                      str(d["n1"]), str(d["n3"]), literal(d["traffic"]))
    console.print(table)


#: ``--format`` of ``trackdeg synth``: the profile's file format.
SynthFormatOpt = Annotated[Literal["csv", "parquet"], typer.Option(
    "--format",
    help="Profile file format: csv (profile.csv) or parquet (profile.parquet: one row group per track, "
         "at most 1,000,000 rows each, zstd; columns line_id, track: string, sleeper: int64, "
         "chainage_m, support_stiffness_MN_per_m: float64). operations.csv and truth.json either way.")]


@app.command()
def synth(
    outdir: Annotated[Path, typer.Argument(help="Folder for profile.csv (or profile.parquet), operations.csv, "
                                                "truth.json.")],
    km: Annotated[float, typer.Option(help="Total track length [km] (all tracks).")] = 5.0,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    profile_format: SynthFormatOpt = "csv",
) -> None:
    """Write a synthetic measured network with known injected hotspots.

    The profile is written track by track, so memory stays at one track's rows (a few MB)
    whatever --km is (10,000 km: ~17 M rows, ~0.5 GB of CSV). --format parquet writes
    profile.parquet with one Parquet row group per track (a track longer than 1,000,000 rows
    split into row groups of at most that many rows), in file order line_id, track, sleeper:
    the same rows and values as profile.csv of the same --km and --seed.
    """
    from trackdeg.testing.synthetic import write_network

    if not (0 < km <= SYNTH_MAX_KM):
        raise fail(f"--km must be > 0 and at most {SYNTH_MAX_KM:g} km, got {km:.6g}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    if outdir.exists() and not outdir.is_dir():
        raise fail(f"{printable(outdir)}: is not a directory (give a folder for the network's files)")
    try:
        paths = write_network(outdir, km, seed, profile_format=profile_format)
    except ParameterError as exc:
        raise fail(str(exc)) from exc
    except OSError as exc:
        raise fail(f"cannot write the network into {printable(outdir)}: {exc.strerror or exc}") from None
    truth = json.loads(paths["truth"].read_text(encoding="utf-8"))
    typer.echo(f"wrote {printable(paths['profile'])}, {printable(paths['operations'])}, {printable(paths['truth'])}: "
               f"{len(truth['tracks'])} tracks, {len(truth['hotspots'])} injected hotspots")
