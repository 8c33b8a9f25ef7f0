"""The wheel on its own: built from this tree, installed into a fresh venv WITHOUT the
``service`` extra, it solves a case file (the schemas ship inside it) and has none of the
service stack installed.

Needs the package index for numpy, scipy and the command line's small dependencies (pip's
cache makes a repeat quick); marked ``packaging`` and run by ``.ci/run`` like every test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "data" / "cases" / "nominal_r025_300.json"  # automatic (checked) harmonics: converged
#: packages of the service extra that a solver-only install must not pull in
SERVICE_PACKAGES = ("pandas", "matplotlib", "pyarrow", "sqlalchemy", "alembic", "psycopg", "psycopg-binary", "prefect",
                    "prefect-dask", "distributed", "dask", "mcap", "rerun-sdk", "pydantic-settings")

pytestmark = [pytest.mark.packaging, pytest.mark.slow]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                    "--wheel-dir", str(out), str(ROOT)], check=True, cwd=out)
    (whl,) = out.glob("trackdeg-*.whl")
    return whl


def test_wheel_ships_the_schemas_and_migrations(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for schema in ("case", "profile", "operations", "mcap_dissipation"):
        assert f"trackdeg/io/schemas/v1/{schema}.schema.json" in names
    assert any(n.startswith("trackdeg/store/migrations/versions/") for n in names)
    assert "trackdeg/py.typed" in names


def test_solver_only_install_solves_a_case(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    python = env_dir / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                    "-c", str(ROOT / "constraints.txt"), str(wheel)], check=True, env=env)
    listed = subprocess.run([str(python), "-m", "pip", "list", "--format", "json"], check=True,
                            capture_output=True, text=True, env=env).stdout
    installed = {p["name"].lower() for p in json.loads(listed)}
    assert {"numpy", "scipy", "trackdeg"} <= installed
    assert installed.isdisjoint(SERVICE_PACKAGES)
    trackdeg = str(env_dir / "bin" / "trackdeg")
    run = subprocess.run([trackdeg, "solve", str(CASE), "--json"], capture_output=True, text=True, env=env,
                         cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["mdd_J"] > 0
    assert result["converged"] is True
    for command in (["sweep", str(CASE), "--speeds", "100:300:100"], ["receptance", str(CASE), "--fmax", "200"]):
        run = subprocess.run([trackdeg, *command], capture_output=True, text=True, env=env, cwd=tmp_path)
        assert run.returncode == 0, f"{command}: {run.stderr}"
        assert run.stdout.strip()
    # a service command says which extra it needs instead of a traceback
    run = subprocess.run([trackdeg, "runs"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 2
    assert "pip install 'trackdeg[" in run.stderr
    assert "Traceback" not in run.stderr
