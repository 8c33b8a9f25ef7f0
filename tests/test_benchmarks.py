"""The benchmarks run: each script parses its options, and the harmonics benchmark measures a
real network (a benchmark that fails on an import or a moved name prints no figure at all).

The figures themselves are not asserted (speed targets are checked by the benchmarks, not by
timed tests); only that each run produces them, and that what it prints is consistent.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted(p for p in (ROOT / "benchmarks").glob("*.py") if "argparse" in p.read_text())


def test_every_benchmark_has_a_docstring_with_its_command() -> None:
    for path in (ROOT / "benchmarks").glob("*.py"):
        text = path.read_text()
        assert text.startswith('"""'), f"{path.name}: no module docstring"
        assert path.name in text.split('"""')[1], f"{path.name}: its docstring does not show its command"


@pytest.mark.parametrize("path", BENCHMARKS, ids=lambda p: p.name)
def test_benchmark_parses_its_options(path: Path) -> None:
    done = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


def test_bench_harmonics_measures_the_sample_network(capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("bench_harmonics", ROOT / "benchmarks" / "bench_harmonics.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sample = ROOT / "data" / "sample"
    module.bench("sample", sample / "profile.csv", sample / "operations.csv")
    line = capsys.readouterr().out
    m = re.search(r"(\d+) evaluations in (\d+) groups; checked ([\d.]+) s \(calibration ([\d.]+) s \+ solves "
                  r"([\d.]+) s\), 0\.2 nh=1 unchecked ([\d.]+) s, ratio ([\d.]+); one pass per evaluation at its "
                  r"needed nh ([\d.]+) s \(checked / one-pass ([\d.]+), one-pass / nh=1 ([\d.]+)\)", line)
    assert m, line
    n_eval, groups = int(m[1]), int(m[2])
    checked, calibration, solves, legacy, ratio, oracle = (float(m[i]) for i in (3, 4, 5, 6, 7, 8))
    assert n_eval == 30
    assert 1 <= groups <= n_eval
    assert calibration > 0.0  # a fresh calibration, not the map step's cached one
    assert checked == pytest.approx(calibration + solves, abs=0.02)
    assert ratio == pytest.approx(checked / legacy, rel=0.02)
    assert legacy > 0.0
    assert oracle > 0.0
    assert float(m[9]) == pytest.approx(checked / oracle, rel=0.02)  # the ratios printed are those of the seconds
    assert float(m[10]) == pytest.approx(oracle / legacy, rel=0.02)
    assert f"converged {n_eval}/{n_eval}" in line
