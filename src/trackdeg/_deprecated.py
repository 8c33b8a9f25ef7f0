"""Old module paths of trackdeg 0.1 (the flat package), kept for one release.

``import trackdeg.model`` (or ``from trackdeg.model import solve``) still works and gives the
module of the new layout, with a :class:`DeprecationWarning` that names the new path. The
finder is installed by :mod:`trackdeg`'s ``__init__``; it resolves only the names of
:data:`MOVED` and nothing else.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import CodeType, ModuleType

#: old module -> the module that holds its names now
MOVED: dict[str, str] = {
    "trackdeg.params": "trackdeg.core.params",
    "trackdeg.quadrature": "trackdeg.core.quadrature",
    "trackdeg.model": "trackdeg.core",
    "trackdeg.timedomain": "trackdeg.core.timedomain",
    "trackdeg.sections": "trackdeg.network.sections",
    "trackdeg.ranking": "trackdeg.network.ranking",
    "trackdeg.ingest_errors": "trackdeg.io.problems",
    "trackdeg.ingest": "trackdeg.io.readers",
    "trackdeg.schemas": "trackdeg.io.schemas",
    "trackdeg.case": "trackdeg.io.case",
    "trackdeg.recordings": "trackdeg.io.recordings",
    "trackdeg.settings": "trackdeg.io.settings",
    "trackdeg.runtime": "trackdeg.pipeline.executors",
    "trackdeg.sweep": "trackdeg.pipeline.sweep",
    "trackdeg.mapping": "trackdeg.pipeline.mapping",
    "trackdeg.flows": "trackdeg.orchestration.flow",
    "trackdeg.synthetic": "trackdeg.testing.synthetic",
    "trackdeg.store.synthetic": "trackdeg.testing.store_runs",
    "trackdeg.demo": "trackdeg.cli.demo",
    "trackdeg.store.errors": "trackdeg.errors",
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new
        self.spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(f"{self.old} is deprecated and will be removed in trackdeg 0.3; import {self.new} instead",
                      DeprecationWarning, stacklevel=2)
        module = importlib.import_module(self.new)
        self.spec = module.__spec__
        return module

    def get_code(self, fullname: str) -> CodeType | None:
        """The new module's code, for ``python -m OLD`` (runpy asks the loader for it)."""
        warnings.warn(f"{self.old} is deprecated and will be removed in trackdeg 0.3; run {self.new} instead",
                      DeprecationWarning, stacklevel=2)
        spec = importlib.util.find_spec(self.new)
        loader = spec.loader if spec is not None else None
        get_code = getattr(loader, "get_code", None)
        return get_code(self.new) if get_code is not None else None

    def exec_module(self, module: ModuleType) -> None:
        # the new module is already executed; the import system has just set its __spec__ to the
        # alias's spec (it does so unconditionally): give it back its own, or the module would
        # stop being a package (importlib.resources, submodule imports)
        module.__spec__ = self.spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: object = None, target: object = None,
                  ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        if new is None:
            return None
        # origin: where the code really is (runpy sets __file__ from it for ``python -m OLD``)
        target = importlib.util.find_spec(new)
        origin = target.origin if target is not None else None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(fullname, new), origin=origin)


def moved_attribute(package: str, name: str) -> ModuleType:
    """``trackdeg.<name>`` as an attribute of the package (``import trackdeg; trackdeg.model``),
    for the old module paths of :data:`MOVED`: imports the alias, with its warning."""
    old = f"{package}.{name}"
    if old not in MOVED:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return importlib.import_module(old)


def install() -> None:
    """Put the finder on :data:`sys.meta_path` (once)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
