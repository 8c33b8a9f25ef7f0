"""The flat module paths of trackdeg 0.1 keep working for one release, with a DeprecationWarning
that names the new path (``trackdeg._deprecated``)."""

from __future__ import annotations

import importlib
import sys

import pytest

import trackdeg
from trackdeg._deprecated import MOVED

#: names users' scripts took from the old modules, each of which must still resolve
OLD_NAMES = {
    "trackdeg.model": ("solve", "solve_hotspot", "receptance", "SolverSettings", "Result", "calibrate_section_lengths"),
    "trackdeg.params": ("Track", "Wheel", "Support", "TABLE1", "hotspot_track", "rail_profile"),
    "trackdeg.sections": ("build_sections", "analyse_track", "detect_hotspots"),
    "trackdeg.settings": ("resolve_db_url", "get_settings"),
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_path_warns_and_gives_the_new_module(old: str) -> None:
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=MOVED[old].replace(".", r"\.")):
        module = importlib.import_module(old)
    new = importlib.import_module(MOVED[old])
    assert module is new
    assert new.__spec__ is not None
    assert new.__spec__.name == MOVED[old]  # the alias leaves the new module's own spec alone
    for name in OLD_NAMES.get(old, ()):
        assert hasattr(module, name), f"{old}.{name} no longer resolves"


def test_from_import_of_an_old_path() -> None:
    sys.modules.pop("trackdeg.model", None)
    with pytest.warns(DeprecationWarning, match=r"import trackdeg\.core instead"):
        from trackdeg.model import solve
    assert solve is trackdeg.solve


def test_front_door_names_and_pipeline_entry_point_resolve() -> None:
    for name in trackdeg.__all__:
        assert getattr(trackdeg, name) is not None
    from trackdeg.pipeline import evaluate_network

    assert callable(evaluate_network)


def test_unknown_old_name_is_still_an_import_error() -> None:
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("trackdeg.no_such_module")


def test_old_module_as_an_attribute_of_the_package() -> None:
    sys.modules.pop("trackdeg.model", None)
    vars(trackdeg).pop("model", None)  # an earlier import of the alias set it on the package
    with pytest.warns(DeprecationWarning, match=r"trackdeg\.model is deprecated"):
        solve = trackdeg.model.solve  # type: ignore[attr-defined]
    assert solve is trackdeg.solve
    with pytest.raises(AttributeError):
        trackdeg.no_such_thing  # type: ignore[attr-defined]  # noqa: B018


def test_python_m_of_an_old_module_path_runs_the_new_one() -> None:
    import subprocess

    run = subprocess.run([sys.executable, "-W", "default::DeprecationWarning", "-m", "trackdeg.testing_alias_probe"],
                         capture_output=True, text=True, check=False)
    assert run.returncode != 0  # an unknown old name is still "No module named"
    assert "No module named" in run.stderr
    run = subprocess.run([sys.executable, "-W", "default::DeprecationWarning", "-c",
                          "import runpy, trackdeg; "
                          "code = runpy._get_module_details('trackdeg.sweep')[2]; print(code.co_filename)"],
                         capture_output=True, text=True, check=True)
    assert run.stdout.strip().endswith("pipeline/sweep.py")
    assert "trackdeg.sweep is deprecated" in run.stderr
