"""``trackdeg report --html`` (issue 15): one self-contained report.html per run, checked in a
real headless chromium (the page loads without a console error or uncaught exception, its
script runs to the end, the work list shows the top hotspot, the screenshot is not blank), and
the redrawn PNG charts (bands of a minimum width, labels in rows that do not overlap)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from campaign_data import WORSE, campaigns
from trackdeg.cli.app import app
from trackdeg.store import hotspots
from trackdeg.store.report import label_rows
from trackdeg.store.report_html import svg_map

runner = CliRunner()
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _chromium() -> str:
    if CHROMIUM is None:
        if os.environ.get("CI") or os.environ.get("TRACKDEG_REQUIRE_CHROMIUM"):
            pytest.fail("chromium is not installed; .ci/run installs it (apt-get install -y chromium)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return CHROMIUM


def _browse(page: Path, tmp_path: Path, *, screenshot: Path | None = None) -> tuple[str, str]:
    """``(DOM after the scripts ran, chromium's log)`` of ``page`` in headless chromium."""
    args = [_chromium(), "--headless", "--disable-gpu", "--no-sandbox", "--enable-logging=stderr", "--v=0",
            f"--user-data-dir={tmp_path / 'chromium-profile'}", "--window-size=1280,2000", "--hide-scrollbars",
            "--no-first-run", "--disable-extensions"]
    args += [f"--screenshot={screenshot}"] if screenshot is not None else ["--dump-dom"]
    done = subprocess.run([*args, page.as_uri()], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout, done.stderr


def _console_errors(log: str) -> list[str]:
    return [line for line in log.splitlines()
            if "Uncaught" in line or ("CONSOLE" in line and re.search(r"error", line, re.IGNORECASE))]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    c = campaigns()
    out = tmp_path_factory.mktemp("report")
    result = runner.invoke(app, ["report", "--db", c.url, "--out", str(out), "--html", "--json"])
    assert result.exit_code == 0, result.output
    files = [Path(p) for p in json.loads(result.stdout)["files"]]
    page = out / f"run-{c.run_b}" / "report.html"
    assert page in files
    assert all(p.is_file() for p in files)
    return page


def test_page_is_self_contained(report: Path) -> None:
    text = report.read_text(encoding="utf-8")
    # nothing fetched at view time: no remote script, style, image or font
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "<link" not in text
    assert "@import" not in text
    assert "url(" not in text
    assert text.count("data:image/png;base64,") == 4  # one chart per track, embedded
    assert "<svg" in text  # the map: campaign B's profile has coordinates
    for needed in ("campaign B", "2026-09-01", "profile_b.csv", "threshold = 0.75", "1 new, 1 worse"):
        assert needed in text


def test_page_in_headless_chromium(report: Path, tmp_path: Path) -> None:
    dom, log = _browse(report, tmp_path)
    assert _console_errors(log) == [], _console_errors(log)
    assert 'data-ready="yes"' in dom  # the inline script ran to its last line
    c = campaigns()
    top = hotspots(c.url, run=c.run_b).iloc[0]
    assert (top["line_id"], top["track"], top["first_sleeper"]) == WORSE[:3]
    first_row = re.search(r'<table class="sortable" id="worklist">.*?<tbody><tr>(.*?)</tr>', dom, re.DOTALL)
    assert first_row is not None
    cells = re.findall(r"<td[^>]*>(.*?)</td>", first_row.group(1))
    assert cells[0] == "1"
    assert cells[2] == top["line_id"]
    assert cells[4] == f"{WORSE[2]}–{WORSE[3]}"
    assert "worse" in cells
    shot = tmp_path / "shot.png"
    _browse(report, tmp_path, screenshot=shot)
    from matplotlib.image import imread

    pixels = np.asarray(imread(shot), dtype=float)[..., :3]
    assert pixels.shape[0] >= 1000
    assert pixels.std() > 0.05
    assert (pixels.mean(axis=2) < 0.5).mean() > 0.01  # some dark ink


def test_console_errors_are_seen(tmp_path: Path) -> None:
    """The check of the page would see a failing script (a negative control)."""
    page = tmp_path / "broken.html"
    page.write_text("<html><body><script>throw new Error('boom')</script></body></html>")
    _, log = _browse(page, tmp_path)
    assert _console_errors(log)


def test_label_rows_do_not_overlap() -> None:
    xs = [0.0, 1.0, 2.0, 10.0, 10.5, 30.0]
    rows = label_rows(xs, spacing=3.0, rows=4)
    for r in set(rows):
        mine = sorted(x for x, row in zip(xs, rows, strict=True) if row == r)
        assert all(b - a >= 3.0 for a, b in zip(mine, mine[1:], strict=False))
    assert rows[0] == 0
    assert rows[5] == 0


def test_svg_map_without_coordinates_is_empty() -> None:
    assert svg_map([], []) == ""
    svg = svg_map([[(5.0, 52.0), (5.1, 52.0)]], [([(5.05, 52.0)], "urgent", "#1 <L1>")])
    assert svg.startswith("<svg")
    assert "&lt;L1&gt;" in svg
