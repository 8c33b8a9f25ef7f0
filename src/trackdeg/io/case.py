"""Case files: one wheel passage over one period, as JSON (``schemas/v1/case.schema.json``).

Units are in the key names (MN/m, kNs/m, kN, km/h); they are converted to SI here, once.
Anything omitted takes the nominal value of Table 1 in [1]. A bad file raises
:class:`trackdeg.errors.CaseFileError` naming the key (JSON path) and the problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from trackdeg.core import Result, SolverSettings, calibrate_section_lengths, solve
from trackdeg.core.params import (
    NOMINAL_SLEEPER_SPACING,
    NOMINAL_SUPPORT,
    RAIL_PROFILES,
    TABLE1,
    DampingModel,
    Rail,
    Support,
    Track,
    Wheel,
    hotspot_track,
)
from trackdeg.core.solver import next_start_harmonics
from trackdeg.errors import CaseFileError, ParameterError
from trackdeg.network.types import DEFAULT_RAIL_PROFILE
from trackdeg.units import KMH_PER_M_PER_S, N_PER_KN, N_PER_M_PER_MN_PER_M, NS_PER_M_PER_KNS_PER_M

#: MN m^2 -> N m^2 (rail bending stiffness EI): N per MN, the factor of MN/m -> N/m.
N_M2_PER_MN_M2 = N_PER_M_PER_MN_PER_M
#: km/h -> m/s as a factor, as the operations schema's ``x-si-factor`` of ``speed_kmh``: a case and
#: an operations row with the same km/h give the same speed, to the last bit.
M_PER_S_PER_KMH = 1.0 / KMH_PER_M_PER_S
#: The solver settings a case file leaves at their defaults.
DEFAULT_SETTINGS = SolverSettings()


#: Where a model parameter comes from in the case file (for error messages).
PARAMETER_KEYS = {
    "speed": "speed_kmh",
    "pad_stiffness": "track/pad_stiffness_MN_per_m",
    "pad_damping": "track/pad_damping_kNs_per_m",
    "sleeper_mass": "track/sleeper_mass_kg",
    "ballast_stiffness": "track/ballast_stiffness_MN_per_m",
    "ballast_damping": "track/ballast_damping_kNs_per_m",
    "sleeper_spacing": "track/sleeper_spacing_m",
    "unsprung_mass": "wheel/unsprung_mass_kg",
    "static_load": "wheel/static_load_kN",
    "contact_stiffness": "wheel/contact_stiffness_MN_per_m",
    "rail.bending_stiffness": "rail/EI_MNm2",
    "rail.mass_per_length": "rail/mass_kg_per_m",
    "r": "section/degraded",
    "tolerance": "tolerance",
    "harmonics": "harmonics",
    "quadrature_tolerance": "tolerance",
    "period": "section (n1 + degraded + n3, or support_stiffness_MN_per_m: the supports of the period)",
}

#: Deepest nesting of a valid case file (top level -> section -> degraded -> a number) is 3;
#: deeper files are refused before the schema (and Python's recursion) sees them [levels].
MAX_CASE_DEPTH = 8


def _depth_exceeds(data: Any, limit: int) -> bool:
    """Whether ``data`` (decoded JSON) nests deeper than ``limit`` levels (iteratively: no
    recursion, so any depth is safe)."""
    stack = [(data, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth >= limit:
                return True
            children = item.values() if isinstance(item, dict) else item
            stack.extend((child, depth + 1) for child in children)
    return False


@dataclass(frozen=True)
class Case:
    """A parsed case: the period at the case's speed, the wheel, speed [m/s], solver settings,
    and (for a hotspot section) what is needed to rebuild the period at another speed."""

    track: Track
    wheel: Wheel
    speed: float
    settings: SolverSettings
    ratios: tuple[float, ...] | None = None  # None: a measured period (support_stiffness list)
    n1: int | None = None  # as given in the file (None: chosen by convergence)
    n3: int | None = None
    damping_model: DampingModel = "constant_ratio"
    source: str = "<case>"  # the file, for messages

    @property
    def n1_chosen(self) -> bool:
        """Whether the file left N1 or N3 to the convergence criterion (hotspot cases only)."""
        return self.ratios is not None and (self.n1 is None or self.n3 is None)

    def track_at(self, speed: float) -> Track:
        """The period for ``speed`` [m/s]: N1/N3 that the file left open are chosen again by
        the convergence criterion at that speed (the wake lengthens with speed)."""
        if not self.n1_chosen or not self.ratios:
            return self.track
        t = self.track
        c1, c3 = calibrate_section_lengths(
            t.rail, t.reference, self.ratios, self.wheel, speed,
            sleeper_spacing=t.sleeper_spacing, damping_model=self.damping_model,
            tolerance=self.settings.tolerance,
        )
        n1 = c1 if self.n1 is None else self.n1
        n3 = c3 if self.n3 is None else self.n3
        return hotspot_track(t.rail, t.reference, self.ratios, n1, n3, t.sleeper_spacing,
                             self.damping_model)


def solve_case_at(case: Case, speed: float, *, start_harmonics: int | None = None) -> Result:
    """Solve ``case`` at ``speed`` [m/s] (N1/N3 re-chosen there if the file left them open).

    ``start_harmonics``: the nh to try first when the harmonics are automatic (a sweep passes
    the previous speed's). A :class:`~trackdeg.errors.ParameterError` of the solver (its cost
    budget) is raised as a :class:`~trackdeg.errors.CaseFileError` naming the case-file key.
    """
    try:
        return solve(case.track_at(speed), case.wheel, speed, case.settings, start_harmonics=start_harmonics)
    except ParameterError as exc:
        if exc.parameter == "speed":
            raise
        raise CaseFileError(case.source, PARAMETER_KEYS.get(exc.parameter, exc.parameter), exc.problem) from exc


def solve_case(case: Case) -> Result:
    """Solve ``case`` at its own speed on its own period (N1/N3 as parsed); the solver's
    :class:`~trackdeg.errors.ParameterError` (its cost budget) is raised as a
    :class:`~trackdeg.errors.CaseFileError` naming the case-file key."""
    try:
        return solve(case.track, case.wheel, case.speed, case.settings)
    except ParameterError as exc:
        if exc.parameter == "speed":
            raise
        raise CaseFileError(case.source, PARAMETER_KEYS.get(exc.parameter, exc.parameter), exc.problem) from exc


def sweep_case(case: Case, speeds: Sequence[float]) -> list[Result]:
    """``case`` at every speed [m/s] of ``speeds``, in order, carrying the harmonic count from
    one speed to the next (the automatic choice starts one below the previous speed's nh: the
    required nh changes slowly with speed). Every result is checked as a single solve is
    (:func:`trackdeg.core.solver.solve`); only where the search starts differs.

    Parameters
    ----------
    case : Case
        The parsed case (its settings; N1/N3 re-chosen per speed where the file left them open).
    speeds : sequence of float
        v [m/s].

    Returns
    -------
    list of Result
        One per speed.
    """
    case = replace(case, settings=replace(case.settings, histories=False))  # a sweep reports indicators only
    out: list[Result] = []
    start: int | None = None
    for v in speeds:
        r = solve_case_at(case, v, start_harmonics=start)
        out.append(r)
        if case.settings.harmonics is None:
            start = next_start_harmonics(r.settings["sleeper_harmonics"])
    return out


def _non_finite(data: Any, path: str = "") -> str | None:
    """The JSON path of the first NaN or infinite number in ``data``, if any."""
    if isinstance(data, float) and not math.isfinite(data):
        return path or "(top level)"
    if isinstance(data, dict):
        for k, v in data.items():
            found = _non_finite(v, f"{path}/{k}" if path else str(k))
            if found:
                return found
    if isinstance(data, list):
        for i, v in enumerate(data):
            found = _non_finite(v, f"{path}/{i}")
            if found:
                return found
    return None


def _rail(spec: Any) -> Rail:
    if spec is None:
        return RAIL_PROFILES[DEFAULT_RAIL_PROFILE]
    if isinstance(spec, str):
        return RAIL_PROFILES[spec]
    return Rail(bending_stiffness=spec["EI_MNm2"] * N_M2_PER_MN_M2, mass_per_length=spec["mass_kg_per_m"],
                name="custom")


def _nominal_support(spec: dict[str, Any]) -> Support:
    n = NOMINAL_SUPPORT
    mn, kns = N_PER_M_PER_MN_PER_M, NS_PER_M_PER_KNS_PER_M
    return Support(
        pad_stiffness=spec.get("pad_stiffness_MN_per_m", n.pad_stiffness / mn) * mn,
        pad_damping=spec.get("pad_damping_kNs_per_m", n.pad_damping / kns) * kns,
        sleeper_mass=spec.get("sleeper_mass_kg", n.sleeper_mass),
        ballast_stiffness=spec.get("ballast_stiffness_MN_per_m", n.ballast_stiffness / mn) * mn,
        ballast_damping=spec.get("ballast_damping_kNs_per_m", n.ballast_damping / kns) * kns,
    )


def _most_specific(validator: Any, data: Any) -> Any:
    """The schema error to report: for a failed ``oneOf``, the error of the branch the data
    was meant for (the one whose required keys are present, else the deepest error)."""
    from jsonschema.exceptions import best_match

    errors = list(validator.iter_errors(data))
    if not errors:
        return None
    err = best_match(errors)
    while err.context:
        instance = err.instance if isinstance(err.instance, dict) else {}
        branches: dict[int, list[Any]] = {}
        for sub in err.context:
            branches.setdefault(sub.relative_schema_path[0], []).append(sub)
        options = err.schema.get("oneOf") or err.schema.get("anyOf") or []

        def fits(i: int, options: list[Any] = options, instance: dict[str, Any] = instance) -> bool:
            branch = options[i] if i < len(options) else {}
            return bool(branch.get("required")) and all(k in instance for k in branch["required"])

        chosen = [subs for i, subs in branches.items() if fits(i)]
        pool = chosen[0] if chosen else [e for subs in branches.values() for e in subs]
        err = max(pool, key=lambda e: len(e.absolute_path))
    return err


def parse_case(data: Any, source: str = "<case>") -> Case:
    """Validate ``data`` (a decoded case file) against the schema and build the :class:`Case`."""
    import jsonschema

    from trackdeg.io.schemas import load_schema

    if _depth_exceeds(data, MAX_CASE_DEPTH):
        raise CaseFileError(source, "(top level)", f"nested deeper than {MAX_CASE_DEPTH} levels; a case file is "
                            "an object of objects and lists at most 3 levels deep (schemas/v1/case.schema.json)")
    bad = _non_finite(data)
    if bad:
        raise CaseFileError(source, bad, "must be a finite number (NaN and infinity are not allowed)")
    validator = jsonschema.Draft202012Validator(load_schema("case"))
    err = _most_specific(validator, data)
    if err is not None:
        key = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        raise CaseFileError(source, key, err.message)
    try:
        rail = _rail(data.get("rail"))
        wheel_spec = data.get("wheel", {})
        override = wheel_spec.get("contact_stiffness_MN_per_m")
        load_kn = wheel_spec.get("static_load_kN", TABLE1["static_load"].nominal / N_PER_KN)
        wheel = Wheel(
            unsprung_mass=wheel_spec.get("unsprung_mass_kg", TABLE1["unsprung_mass"].nominal),
            static_load=load_kn * N_PER_KN,
            contact_stiffness_override=None if override is None else override * N_PER_M_PER_MN_PER_M,
        )
        track_spec = data.get("track", {})
        spacing = track_spec.get("sleeper_spacing_m", NOMINAL_SLEEPER_SPACING)
        nominal = _nominal_support(track_spec)
        damping_model = data.get("damping_model", "constant_ratio")
        speed = data["speed_kmh"] * M_PER_S_PER_KMH
        settings = SolverSettings(
            tolerance=data.get("tolerance", DEFAULT_SETTINGS.tolerance),
            harmonics=data.get("harmonics", DEFAULT_SETTINGS.harmonics),
            method=data.get("method", DEFAULT_SETTINGS.method),
        )
        section = data.get("section", {"degraded": []})
        if "support_stiffness_MN_per_m" in section:
            stiff = section["support_stiffness_MN_per_m"]
            supports = tuple(nominal.with_ballast_stiffness(k * N_PER_M_PER_MN_PER_M, damping_model) for k in stiff)
            differ = tuple(i for i, s in enumerate(supports) if s != nominal)
            track = Track(rail, spacing, supports, nominal, differ)
            return Case(track, wheel, speed, settings, damping_model=damping_model, source=source)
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
        return Case(track, wheel, speed, settings, tuple(ratios), section.get("n1"), section.get("n3"),
                    damping_model, source)
    except ParameterError as exc:
        raise CaseFileError(source, PARAMETER_KEYS.get(exc.parameter, exc.parameter), exc.problem) from exc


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
    except RecursionError as exc:
        raise CaseFileError(str(path), "(top level)", f"nested too deep to read (deeper than {MAX_CASE_DEPTH} levels; "
                            "a case file is at most 3 levels deep, schemas/v1/case.schema.json)") from exc
    return parse_case(data, str(path))
