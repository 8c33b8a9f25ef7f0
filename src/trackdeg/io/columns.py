"""The column contract of the measurement files, read from the packaged JSON Schemas.

``schemas/v1/profile.schema.json`` and ``schemas/v1/operations.schema.json`` name every column,
its type, unit, bounds and the SI name and factor it is converted to (``x-si-name``,
``x-si-factor``: value_SI = value_file * factor). :func:`column_specs` turns a schema into
:class:`ColumnSpec` objects; :data:`PROFILE_VARIABLE_MAP` / :data:`OPERATIONS_VARIABLE_MAP`
map file columns to SI columns (as ``pvlib``'s ``VARIABLE_MAP``).
"""

from __future__ import annotations

from dataclasses import dataclass

from trackdeg.io.schemas import SCHEMA_VERSION, load_schema


@dataclass(frozen=True)
class ColumnSpec:
    """One column of the contract, read from the schema.

    ``kind`` is ``text``, ``integer`` or ``number``; bounds are in file units; values are
    multiplied by ``si_factor`` to give ``si_name`` in SI units. Text columns may have a
    ``max_length`` [characters] and a ``pattern`` (a regular expression the whole value must
    match, ``pattern_description`` saying in words what it asks for).
    """

    name: str
    kind: str
    required: bool
    nullable: bool
    si_name: str
    si_factor: float = 1.0
    unit: str = ""
    exclusive_minimum: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_maximum: float | None = None
    warn_minimum: float | None = None
    warn_maximum: float | None = None
    enum: tuple[str, ...] = ()
    max_length: int | None = None
    pattern: str | None = None
    pattern_description: str = ""


def column_specs(name: str, version: str = SCHEMA_VERSION) -> dict[str, ColumnSpec]:
    """The columns of schema ``name`` as :class:`ColumnSpec`, in contract order.

    Parameters
    ----------
    name : {"profile", "operations"}
        The schema ``schemas/<version>/<name>.schema.json``.
    version : str
        Schema version (:data:`~trackdeg.io.schemas.SCHEMA_VERSION`).

    Returns
    -------
    dict
        File column name -> :class:`ColumnSpec`.
    """
    schema = load_schema(name, version)
    required = set(schema["required"])
    specs: dict[str, ColumnSpec] = {}
    for col, prop in schema["properties"].items():
        types = prop["type"] if isinstance(prop["type"], list) else [prop["type"]]
        kind = "text" if "string" in types else ("integer" if "integer" in types else "number")
        specs[col] = ColumnSpec(
            name=col,
            kind=kind,
            required=col in required,
            nullable="null" in types,
            si_name=prop.get("x-si-name", col),
            si_factor=float(prop.get("x-si-factor", 1.0)),
            unit=prop.get("x-unit", ""),
            exclusive_minimum=prop.get("exclusiveMinimum"),
            minimum=prop.get("minimum"),
            maximum=prop.get("maximum"),
            exclusive_maximum=prop.get("exclusiveMaximum"),
            warn_minimum=prop.get("x-warn-minimum"),
            warn_maximum=prop.get("x-warn-maximum"),
            enum=tuple(v for v in prop.get("enum", ()) if v is not None),
            max_length=prop.get("maxLength"),
            pattern=prop.get("pattern"),
            pattern_description=prop.get("x-pattern-description", ""),
        )
    return specs


#: File column -> SI column of the profile (pvlib ``VARIABLE_MAP`` style).
PROFILE_VARIABLE_MAP: dict[str, str] = {c: s.si_name for c, s in column_specs("profile").items()}
#: File column -> SI column of the operations file.
OPERATIONS_VARIABLE_MAP: dict[str, str] = {
    c: s.si_name for c, s in column_specs("operations").items()
}
