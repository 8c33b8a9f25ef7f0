"""What a study leaves on disk: ``OUT/NAME/`` with one CSV per table, the PNG figures,
``key_numbers.json`` and ``summary.md`` (:func:`run_study`, :func:`write_study`).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from trackdeg.studies.cases import N1, N3, Resolution, Tables, count_not_converged, not_converged, resolution
from trackdeg.studies.registry import study


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers, tuples as lists, keys as text and NaN/inf as
    ``None``: what :func:`json.dumps` writes as standard JSON."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def convergence_summary(tables: Tables) -> dict[str, Any]:
    """How many solves of a study are converged: per table with a ``converged`` column the
    rows and the rows flagged not converged [-], the largest ``error_estimate`` [-] and the
    range of ``sleeper_harmonics`` [-] (what the summary's note and the key numbers report)."""
    out: dict[str, Any] = {}
    for tname, df in tables.items():
        if "converged" not in df.columns or tname == "energy":
            continue
        entry: dict[str, Any] = {"rows": len(df), "not_converged": count_not_converged(df)}
        if "error_estimate" in df.columns:
            entry["max_error_estimate"] = float(df["error_estimate"].max())
        if "sleeper_harmonics" in df.columns:
            entry["sleeper_harmonics_range"] = [int(df["sleeper_harmonics"].min()), int(df["sleeper_harmonics"].max())]
        out[tname] = entry
    return out


def key_numbers(name: str, tables: Tables) -> dict[str, Any]:
    """The key numbers of study ``name`` from its tables (JSON-serialisable; the numbers quoted
    in docs/REPRODUCTION.md), with ``solves``: :func:`convergence_summary`."""
    out: dict[str, Any] = jsonable(study(name).key_numbers(tables))
    out["solves"] = jsonable(convergence_summary(tables))
    return out


def _convergence_note(name: str, tables: Tables) -> list[str]:
    """The summary's paragraph on non-converged rows (empty list when every row converged)."""
    bad = not_converged(tables)
    if not bad:
        return ["Every solve converged (error estimate within the 0.5 % tolerance).", ""]
    total = sum(bad.values())
    where = ", ".join(f"`{t}.csv`: {n}" for t, n in bad.items())
    text = (f"**Not converged: {total} row(s)** ({where}) have an error estimate above the 0.5 % tolerance "
            "(column `converged` = False; `error_estimate`, `sleeper_harmonics` say how far off and at which nh). ")
    if name == "convergence":
        text += "This study pins nh = 1, 2, 4, 8 on purpose: the flagged rows are pinned variants. "
    else:
        text += ("They needed more sleeper harmonics than the studies' cap (`--max-harmonics`); rerun with a higher "
                 "cap to converge them. ")
    return [text, ""]


def plot(name: str, tables: Tables, folder: Path) -> list[Path]:
    """Draw study ``name``'s figures into ``folder`` (created if missing); the PNG paths."""
    folder.mkdir(parents=True, exist_ok=True)
    return study(name).plot(tables, folder)


def _md_lines(d: Any, indent: int = 0) -> list[str]:
    """Nested key numbers as a markdown list, one level of indentation per level of nesting."""
    pad = "  " * indent
    lines = []
    if isinstance(d, dict):
        for k, v in d.items():
            if isinstance(v, dict | list) and v and not all(isinstance(x, int | float | str | None) for x in
                                                            (v.values() if isinstance(v, dict) else v)):
                lines.append(f"{pad}- **{k}**:")
                lines.extend(_md_lines(v, indent + 1))
            else:
                lines.append(f"{pad}- **{k}**: {_fmt(v)}")
    elif isinstance(d, list):
        for v in d:
            lines.extend(_md_lines(v, indent) if isinstance(v, dict) else [f"{pad}- {_fmt(v)}"])
    return lines


def _fmt(v: Any) -> str:
    """One value of the summary: floats to 4 significant digits, flat dicts and lists inline."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def write_study(
    name: str, tables: Tables, out: Path, *, resolution_name: str, elapsed_s: float, jobs: int,
    max_harmonics: int | None = None,
) -> Path:
    """Write ``out/name/``: one CSV per table, the PNG figures, ``key_numbers.json`` and
    ``summary.md`` (which quotes ``resolution_name``, ``elapsed_s`` [s], ``jobs``, the cap
    ``max_harmonics`` of the automatic harmonics [-] (default the resolution's) and says how
    many rows are not converged).

    Returns
    -------
    pathlib.Path
        The folder written.
    """
    s = study(name)
    if max_harmonics is None:
        max_harmonics = resolution(resolution_name).max_harmonics
    folder = Path(out) / name
    folder.mkdir(parents=True, exist_ok=True)
    csvs = []
    for tname, df in tables.items():
        path = folder / f"{tname}.csv"
        df.to_csv(path, index=False)
        csvs.append(path.name)
    pngs = [p.name for p in s.plot(tables, folder)]
    keys = key_numbers(name, tables)
    (folder / "key_numbers.json").write_text(json.dumps(keys, indent=2) + "\n")
    n_solves = sum(len(df) for t, df in tables.items() if "end_deviation" in df.columns and t != "energy")
    lines = [
        f"# {name}: {s.title}",
        "",
        f"Resolution `{resolution_name}`, {n_solves} solves in {elapsed_s:.0f} s with {jobs} job(s). "
        f"Settings: harmonics automatic and checked (the solver's choice with max_harmonics = {max_harmonics}: nh <= "
        f"{max(max_harmonics - 1, 1)}, each result checked against a pass at nh + 1; "
        f"`sleeper_harmonics`, `error_estimate`, `converged` per row), N1 = {N1}, N3 = {N3} "
        f"(N_e = {N1 + 1 + N3} supports; N3 lengthened where "
        f"the §3.2 end criterion fails: `end_deviation`, `n3_period`), constant damping ratio unless stated.",
        "",
        *_convergence_note(name, tables),
        "## Key numbers",
        "",
        *_md_lines(keys),
        "",
        "## Files",
        "",
        *[f"- `{f}`" for f in pngs + csvs + ["key_numbers.json"]],
        "",
        *[f"![{p}]({p})" for p in pngs],
        "",
    ]
    (folder / "summary.md").write_text("\n".join(lines))
    return folder


def run_study(
    name: str, out: Path, *, res: str | Resolution = "full", jobs: int = 1, show_progress: bool = True
) -> tuple[Path, Tables]:
    """Compute study ``name`` at resolution ``res`` over ``jobs`` processes and write it into
    ``out/name/`` (:func:`write_study`).

    Returns
    -------
    tuple
        (the folder written, the study's tables).

    Raises
    ------
    trackdeg.errors.ParameterError
        For an unknown study or resolution.
    """
    s = study(name)
    t0 = time.perf_counter()
    tables = s.compute(res, jobs=jobs, show_progress=show_progress)
    elapsed = time.perf_counter() - t0
    r = resolution(res)
    folder = write_study(name, tables, Path(out), resolution_name=r.name, elapsed_s=elapsed, jobs=jobs,
                         max_harmonics=r.max_harmonics)
    return folder, tables
