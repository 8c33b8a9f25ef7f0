"""trackdeg's JSON Schemas, shipped inside the package: ``trackdeg/io/schemas/<version>/<name>.schema.json``.

Case files, measurement rows and recording messages are all validated against these; this
module only finds and reads them (the standard library only; :mod:`jsonschema` lazily in
:func:`row_validator`), so that reading a case file does not import the ingest stack (pandas
alone is ~0.6 s of start-up). The repository's ``schemas/v1`` is a link to the package copy;
``schemas/README.md`` describes the schemas and their versioning.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

#: The schema version of the files this release reads and writes.
SCHEMA_VERSION = "v1"


def schemas_dir() -> Path:
    """The folder of the packaged schemas (``<site-packages>/trackdeg/io/schemas``); the
    schemas of version ``v`` are in ``schemas_dir() / v``."""
    return Path(__file__).resolve().parent


@cache
def _load_schema_text(name: str, version: str) -> str:
    path = schemas_dir() / version / f"{name}.schema.json"
    return path.read_text(encoding="utf-8")


def load_schema(name: str, version: str = SCHEMA_VERSION) -> dict[str, Any]:
    """The JSON Schema ``schemas/<version>/<name>.schema.json`` (``profile``, ``operations``,
    ``case``, the recordings' messages), a fresh copy on each call."""
    schema: dict[str, Any] = json.loads(_load_schema_text(name, version))
    return schema


def row_validator(name: str, version: str = SCHEMA_VERSION) -> Any:
    """A ``jsonschema`` Draft 2020-12 validator of one row of ``name`` (lazy import)."""
    import jsonschema

    schema = load_schema(name, version)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)
