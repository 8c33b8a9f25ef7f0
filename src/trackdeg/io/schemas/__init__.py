"""The repository's JSON Schemas (``schemas/<version>/<name>.schema.json``), without pandas.

Case files, measurement rows and recording messages are all validated against these; this
module only finds and reads them (``trackdeg.io.readers`` re-exports the names), so that reading
a case file does not import the ingest stack (pandas alone is ~0.6 s of start-up).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

#: The schema version of the files this release reads and writes.
SCHEMA_VERSION = "v1"


def schemas_dir() -> Path:
    """The repository's ``schemas/`` folder (``<repo>/schemas``, next to ``src/``)."""
    return Path(__file__).resolve().parent


@cache
def _load_schema_text(name: str, version: str) -> str:
    path = schemas_dir() / version / f"{name}.schema.json"
    return path.read_text(encoding="utf-8")


def load_schema(name: str, version: str = SCHEMA_VERSION) -> dict[str, Any]:
    """The JSON Schema ``schemas/<version>/<name>.schema.json`` (``profile``, ``operations``,
    ``case``, the recordings' messages)."""
    return json.loads(_load_schema_text(name, version))


def row_validator(name: str, version: str = SCHEMA_VERSION) -> Any:
    """A ``jsonschema`` Draft 2020-12 validator of one row of ``name`` (lazy import)."""
    import jsonschema

    schema = load_schema(name, version)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)
