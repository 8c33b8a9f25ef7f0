"""Case files: one wheel passage over one period, as JSON (``schemas/v1/case.schema.json``).

Units are in the key names (MN/m, kNs/m, kN, km/h); they are converted to SI here, once.
Anything omitted takes the nominal value of Table 1 in [1]. A bad file raises
:class:`trackdeg.errors.CaseFileError` naming the key (JSON path) and the problem.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trackdeg.errors import CaseFileError, ParameterError
from trackdeg.model import SolverSettings, calibrate_section_lengths
from trackdeg.params import (
    NOMINAL_SLEEPER_SPACING,
    NOMINAL_SUPPORT,
    RAIL_PROFILES,
    Rail,
    Support,
    Track,
    Wheel,
    hotspot_track,
)

MN = 1e6  # MN/m -> N/m, MN m^2 -> N m^2
KN = 1e3  # kN -> N, kNs/m -> N s/m
KMH = 1.0 / 3.6  # km/h -> m/s


@dataclass(frozen=True)
class Case:
    """A parsed case: the period, wheel, speed [m/s] and solver settings."""

    track: Track
    wheel: Wheel
    speed: float
    settings: SolverSettings
    n1_chosen: bool = False


def _rail(spec: Any) -> Rail:
    if spec is None:
        return RAIL_PROFILES["54E1"]
    if isinstance(spec, str):
        return RAIL_PROFILES[spec]
    return Rail(bending_stiffness=spec["EI_MNm2"] * MN, mass_per_length=spec["mass_kg_per_m"], name="custom")


def _nominal_support(spec: dict[str, Any]) -> Support:
    n = NOMINAL_SUPPORT
    return Support(
        pad_stiffness=spec.get("pad_stiffness_MN_per_m", n.pad_stiffness / MN) * MN,
        pad_damping=spec.get("pad_damping_kNs_per_m", n.pad_damping / KN) * KN,
        sleeper_mass=spec.get("sleeper_mass_kg", n.sleeper_mass),
        ballast_stiffness=spec.get("ballast_stiffness_MN_per_m", n.ballast_stiffness / MN) * MN,
        ballast_damping=spec.get("ballast_damping_kNs_per_m", n.ballast_damping / KN) * KN,
    )


def parse_case(data: Any, source: str = "<case>") -> Case:
    """Validate ``data`` (a decoded case file) against the schema and build the :class:`Case`."""
    import jsonschema

    from trackdeg.ingest import load_schema

    validator = jsonschema.Draft202012Validator(load_schema("case"))
    errors = sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        # oneOf failures: report the most specific sub-error
        if err.context:
            err = min(err.context, key=lambda e: (len(e.schema_path), str(e.message)))
        key = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        raise CaseFileError(source, key, err.message)
    try:
        rail = _rail(data.get("rail"))
        wheel_spec = data.get("wheel", {})
        override = wheel_spec.get("contact_stiffness_MN_per_m")
        wheel = Wheel(
            unsprung_mass=wheel_spec.get("unsprung_mass_kg", 900.0),
            static_load=wheel_spec.get("static_load_kN", 100.0) * KN,
            contact_stiffness_override=None if override is None else override * MN,
        )
        track_spec = data.get("track", {})
        spacing = track_spec.get("sleeper_spacing_m", NOMINAL_SLEEPER_SPACING)
        nominal = _nominal_support(track_spec)
        damping_model = data.get("damping_model", "constant_ratio")
        speed = data["speed_kmh"] * KMH
        settings = SolverSettings(
            tolerance=data.get("tolerance", 0.005),
            harmonics=data.get("harmonics"),
            method=data.get("method", "structured"),
        )
        section = data.get("section", {"degraded": []})
        if "support_stiffness_MN_per_m" in section:
            stiff = section["support_stiffness_MN_per_m"]
            supports = tuple(nominal.with_ballast_stiffness(k * MN, damping_model) for k in stiff)
            differ = tuple(i for i, s in enumerate(supports) if s != nominal)
            track = Track(rail, spacing, supports, nominal, differ)
            return Case(track, wheel, speed, settings)
        ratios = [float(r) for r in section.get("degraded", [])]
        n1, n3 = section.get("n1"), section.get("n3")
        chosen = n1 is None or n3 is None
        if chosen:
            if ratios:
                c1, c3 = calibrate_section_lengths(
                    rail, nominal, ratios, wheel, speed,
                    sleeper_spacing=spacing, damping_model=damping_model, tolerance=settings.tolerance,
                )
            else:
                c1, c3 = 0, 0  # uniform track: one support per period is exact
            n1 = c1 if n1 is None else n1
            n3 = c3 if n3 is None else n3
        if not ratios and n1 + n3 == 0:
            n1 = 1
        track = hotspot_track(rail, nominal, ratios, n1, n3, spacing, damping_model)
        return Case(track, wheel, speed, settings, chosen)
    except ParameterError as exc:
        raise CaseFileError(source, exc.parameter, exc.problem) from exc


def load_case(path: str | Path) -> Case:
    """Read and parse a case file; errors name the file and the key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseFileError(str(path), "(file)", f"cannot read: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CaseFileError(str(path), f"(line {exc.lineno})", f"not valid JSON: {exc.msg}") from exc
    return parse_case(data, str(path))
