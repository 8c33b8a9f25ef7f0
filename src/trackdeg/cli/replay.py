"""``trackdeg replay RUN.rrd``: open a run's Rerun recording in the viewer.

Where a display exists (``DISPLAY`` or ``WAYLAND_DISPLAY`` set) the Rerun viewer that ships with
``rerun-sdk`` is started on the file (and on its part files ``<stem>.part-NNN.rrd`` beside it, where
a large run's recording continues: the viewer merges them into one recording); otherwise (or with
``--print``) the command checks the files and prints how to open them elsewhere, and exits 0. A
missing file, a directory or a file that is no Rerun recording exits with code 2, the path shown
literally (control characters escaped).
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Annotated

import typer

from trackdeg.cli.app import app, fail

DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY")


def has_display() -> bool:
    """Whether a graphical display is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    return any(os.environ.get(name) for name in DISPLAY_VARIABLES)


def viewer_command(path: Path, parts: list[Path] | None = None) -> list[str]:
    """The command that opens ``path`` and its part files (default: those beside it,
    :func:`trackdeg.io.recordings.rrd_parts_of`; the viewer merges files of one recording id)
    in the Rerun viewer: the ``rerun`` next to this Python, else on PATH, else ``python -m rerun``."""
    from trackdeg.io.recordings import rrd_parts_of

    files = [str(path), *(str(p) for p in (rrd_parts_of(path) if parts is None else parts))]
    local = Path(sys.executable).with_name("rerun")
    if local.is_file():
        return [str(local), *files]
    found = shutil.which("rerun")
    if found:
        return [found, *files]
    return [sys.executable, "-m", "rerun", *files]


def _launch_viewer(command: list[str]) -> int:
    """Run the viewer until it is closed; its exit code."""
    return subprocess.call(command)  # our own rerun executable on a checked file


def _instructions(path: Path, parts: list[Path]) -> str:
    # a path with spaces or quotes pastes into a shell as it is
    arg = " ".join(shlex.quote(str(p)) for p in (path, *parts))
    return "\n".join(
        [
            f"{path}: no display here (DISPLAY and WAYLAND_DISPLAY are unset).",
            "Open it on a machine with a display:",
            f"    rerun {arg}",
            "or inspect it headless:",
            f"    rerun rrd stats {arg}",
            f"    rerun rrd print {arg}",
        ]
    )


@app.command()
def replay(
    recording: Annotated[Path, typer.Argument(help="A run's Rerun recording (run-<id>.rrd).", show_default=False)],
    print_only: Annotated[
        bool, typer.Option("--print", help="Only check the file and print how to open it; start no viewer.")
    ] = False,
) -> None:
    """Open a run's Rerun recording in the viewer (where a display exists), else say how to open it."""
    from trackdeg.cli.ingest import check_input_files, printable
    from trackdeg.errors import RecordingError
    from trackdeg.io.recordings import check_rrd_set

    check_input_files(recording)
    try:  # a large run's recording continues in part files beside it, of the same recording id
        parts = check_rrd_set(recording)[1:]
    except RecordingError as err:
        raise fail(printable(err)) from err
    if print_only or not has_display():
        typer.echo(_instructions(Path(printable(recording)), [Path(printable(p)) for p in parts]))
        return
    code = _launch_viewer(viewer_command(recording, parts))
    if code != 0:
        raise fail(f"the Rerun viewer exited with code {code}", code=1)
