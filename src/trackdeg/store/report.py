"""The per-track report of one run: a CSV summary and one PNG chart per track.

Files written into ``out_dir/run-<id>/``:

- ``tracks.csv``: one row per line and track: length, sleepers, hotspot count, worst score
  [J/yr], share of the length degraded, support stiffness mean / CoV / min [MN/m];
- ``lines.csv``: the same per line (stiffness statistics pooled over the line's sleepers,
  share degraded weighted by length);
- ``hotspots.csv``: the run's rows of the ``hotspot_ranking`` view;
- ``<line>_<track>.png``: support stiffness along chainage (the stored, possibly decimated
  profile) with its rolling-median baseline and the detection threshold line, above the
  differential dissipation DD_i = E_{i+1} - E_i (Eq. (45) in [1]) of each hotspot's worst
  traffic class, drawn at the mid chainage of supports i and i+1 and marked at its MDD; the
  hotspots as shaded bands (a minimum drawn width) labelled with their rank in rows that do
  not overlap, a legend and units on every axis. The chart's name is made of the ids
  by the recordings' :func:`~trackdeg.io.recordings.naming.safe_name` (``L001_1.png``; any
  id gives a safe name of bounded length) and disambiguated where two tracks would share one
  (:func:`chart_names`);
- ``report.html`` (with ``html=True``): one self-contained page (:mod:`trackdeg.store.report_html`).

The report is written atomically: every file into a staging folder beside ``run-<id>``, which
is renamed into place when complete (replacing an older report of the run); an error leaves
``out_dir`` as it was.

matplotlib runs on the Agg backend (no display needed).

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import uuid
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy.engine import URL

from trackdeg.io.geometry import LineGeometry
from trackdeg.io.recordings.naming import safe_name
from trackdeg.network.campaigns import DEFAULT_UNCHANGED_BAND, PriorityThresholds
from trackdeg.store.campaigns import run_info
from trackdeg.store.read import RunRef, report_data
from trackdeg.store.report_html import html_inputs, render_html

#: Longest stem of a chart's file name [characters] before a disambiguating suffix: 48
#: characters of at most 4 UTF-8 bytes each, the 7-character suffix and ``.png`` stay well
#: under the 255-byte file-name limit of common file systems.
CHART_NAME_MAX_LENGTH = 48

#: Columns of ``tracks.csv``.
TRACK_REPORT_COLUMNS = (
    "run_id",
    "line_id",
    "track",
    "length_m",
    "n_sleepers",
    "n_hotspots",
    "worst_score_J_per_year",
    "share_degraded",
    "stiffness_mean_MN_per_m",
    "stiffness_cov",
    "stiffness_min_MN_per_m",
)


def chart_names(tracks: Iterable[tuple[str, str]]) -> dict[tuple[str, str], str]:
    """``(line_id, track) -> <line>_<track>.png``, the file name of each track's chart.

    The stem is :func:`~trackdeg.io.recordings.naming.safe_name` of the two ids (``L001``,
    ``1`` -> ``L001_1``; path separators, markup, control characters and punctuation become
    ``_``), at most :data:`CHART_NAME_MAX_LENGTH` characters (longer ones end in a hash of the
    ids). Where distinct tracks give one stem (``"X Y"`` and ``"X/Y"``; also stems equal up to
    letter case, one file on a case-insensitive file system), each gets ``-`` + 6 hex digits
    of the SHA-1 of its ids, as :func:`~trackdeg.io.recordings.naming.unique_names` does.
    """
    groups: dict[str, list[tuple[str, str]]] = {}
    originals: dict[tuple[str, str], str] = {}
    for pair in dict.fromkeys(tracks):
        original = json.dumps(list(pair), ensure_ascii=False)  # unambiguous for any two ids
        originals[pair] = original
        stem = safe_name(original, CHART_NAME_MAX_LENGTH)
        groups.setdefault(stem.casefold(), []).append(pair)
    names: dict[tuple[str, str], str] = {}
    for members in groups.values():
        for pair in members:
            stem = safe_name(originals[pair], CHART_NAME_MAX_LENGTH)
            if len(members) > 1:
                stem += "-" + hashlib.sha1(originals[pair].encode("utf-8")).hexdigest()[:6]
            names[pair] = f"{stem}.png"
    return names


def track_table(data: dict[str, Any]) -> pd.DataFrame:
    """The per-track summary of :func:`trackdeg.store.read.report_data` output."""
    ranked: pd.DataFrame = data["hotspots"]
    rows = []
    for t in data["tracks"]:
        mine = ranked[(ranked["line_id"] == t["line_id"]) & (ranked["track"] == t["track"])]
        profile = t["profile_stiffness_MN_per_m"]
        rows.append(
            {
                "run_id": data["run_id"],
                "line_id": t["line_id"],
                "track": t["track"],
                "length_m": t["length_m"],
                "n_sleepers": t["n_sleepers"],
                "n_hotspots": len(mine),
                "worst_score_J_per_year": float(mine["score_J_per_year"].max()) if len(mine) else 0.0,
                "share_degraded": t["share_degraded"],
                "stiffness_mean_MN_per_m": t["stiffness_mean_MN_per_m"],
                "stiffness_cov": t["stiffness_cov"],
                "stiffness_min_MN_per_m": min(profile) if profile else float("nan"),
            }
        )
    return pd.DataFrame(rows, columns=list(TRACK_REPORT_COLUMNS))


def line_table(tracks: pd.DataFrame) -> pd.DataFrame:
    """Per line, from :func:`track_table`: hotspot count, worst score, share degraded and the
    stiffness mean and CoV of all its sleepers (pooled over the tracks, weighted by sleepers)."""
    rows = []
    for line_id, group in tracks.groupby("line_id", sort=True):
        n = group["n_sleepers"].astype(float)
        total = float(n.sum())
        mean = float((n * group["stiffness_mean_MN_per_m"]).sum() / total) if total else float("nan")
        std_i = group["stiffness_cov"] * group["stiffness_mean_MN_per_m"]
        # pooled population variance: within-track variance plus spread of the track means
        var = float((n * (std_i**2 + (group["stiffness_mean_MN_per_m"] - mean) ** 2)).sum() / total) if total else 0.0
        length = float(group["length_m"].sum())
        rows.append(
            {
                "run_id": int(group["run_id"].iloc[0]),
                "line_id": line_id,
                "n_tracks": len(group),
                "length_m": length,
                "n_sleepers": int(total),
                "n_hotspots": int(group["n_hotspots"].sum()),
                "worst_score_J_per_year": float(group["worst_score_J_per_year"].max()),
                "share_degraded": float((group["share_degraded"] * group["length_m"]).sum() / length)
                if length
                else 0.0,
                "stiffness_mean_MN_per_m": mean,
                "stiffness_cov": var**0.5 / mean if mean else 0.0,
                "stiffness_min_MN_per_m": float(group["stiffness_min_MN_per_m"].min()),
            }
        )
    return pd.DataFrame(rows)


def _plain(text: str, limit: int = 60) -> str:
    """``text`` as literal matplotlib text: ``$`` escaped (no mathtext), non-printable
    characters as ``\\uXXXX``, cut to ``limit`` characters."""
    shown = "".join(ch if ch.isprintable() else f"\\u{ord(ch):04x}" for ch in str(text))
    if len(shown) > limit:
        shown = shown[: limit - 3] + "..."
    return shown.replace("$", r"\$")


#: Narrowest drawn hotspot band, as a share of the chart's chainage range [-]: a one-sleeper
#: hotspot (0.6 m) on a 4 km track would be a sub-pixel line.
MIN_BAND_SHARE = 0.004
#: Labels closer than this share of the chainage range go to the next label row [-].
LABEL_SPACING_SHARE = 0.035
#: Label rows above the stiffness curve before they repeat [-].
LABEL_ROWS = 4


def label_rows(positions: list[float], spacing: float, rows: int = LABEL_ROWS) -> list[int]:
    """The label row (0 = lowest) of each of ``positions`` (any order): greedy, each label in
    the lowest row whose last label lies at least ``spacing`` to its left, so labels in one
    row never overlap (rows cycle after ``rows``)."""
    order = sorted(range(len(positions)), key=lambda i: positions[i])
    last = [-math.inf] * rows
    out = [0] * len(positions)
    for i in order:
        x = positions[i]
        row = next((r for r in range(rows) if x - last[r] >= spacing), min(range(rows), key=lambda r: last[r]))
        out[i] = row
        last[row] = x
    return out


def _chart(track: dict[str, Any], ranked: pd.DataFrame, profiles: dict[int, Any], path: Path) -> None:
    """One PNG for an engineer: support stiffness with its rolling-median baseline and the
    detection threshold (top), the differential dissipation DD of each hotspot's worst class
    (bottom); hotspots as shaded bands (at least :data:`MIN_BAND_SHARE` of the range wide)
    labelled with their rank in non-overlapping rows (:func:`label_rows`); units on every axis.
    ``track["run_detection"]``: the run's detection settings (threshold, half window)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.patches import Patch

    from trackdeg.network.detection import DEFAULT_HALF_WINDOW, DEFAULT_THRESHOLD, rolling_median_baseline

    settings = track.get("run_detection") or {}
    threshold = float(settings.get("threshold", DEFAULT_THRESHOLD))
    half_window = int(settings.get("half_window", DEFAULT_HALF_WINDOW))
    x_k = np.asarray(track["profile_chainage_m"], dtype=float)
    k = np.asarray(track["profile_stiffness_MN_per_m"], dtype=float)
    fig, (ax_k, ax_d) = plt.subplots(2, 1, sharex=True, figsize=(12, 6.5), constrained_layout=True,
                                     gridspec_kw={"height_ratios": [3, 2]})
    try:
        step = int(track["profile_step"])
        ax_k.plot(x_k, k, lw=0.6, color="tab:blue",
                  label="support stiffness" + (f" (softest of every {step} sleepers)" if step > 1 else ""))
        if k.size:
            # the baseline of the detection, from the stored profile (exact where it is not decimated)
            base = rolling_median_baseline(k, max(1, half_window // max(step, 1)))
            ax_k.plot(x_k, base, lw=1.2, color="0.25", label=f"baseline (rolling median, ±{half_window} sleepers)")
            ax_k.plot(x_k, threshold * base, lw=1.0, ls="--", color="tab:red",
                      label=f"detection threshold (r = {threshold:g} × baseline)")
        ax_k.set_ylabel("support stiffness [MN/m]")
        ax_k.set_title(f"line {_plain(track['line_id'])}, track {_plain(track['track'])}: "
                       f"support stiffness and differential dissipation ({len(ranked)} hotspot(s))")
        span = float(x_k.max() - x_k.min()) if x_k.size > 1 else 1.0
        min_width = MIN_BAND_SHARE * span
        centres, ranks = [], []
        drew_dd = False
        for _, h in ranked.iterrows():
            start = float(h["chainage_m"])
            end = float(h["chainage_end_m"]) if pd.notna(h.get("chainage_end_m")) else start
            length = float(h["length_m"]) if pd.notna(h.get("length_m")) else abs(end - start)
            centre = 0.5 * (start + end)
            width = max(length, min_width)
            for ax in (ax_k, ax_d):
                ax.axvspan(centre - width / 2, centre + width / 2, color="tab:red", alpha=0.18, lw=0)
            centres.append(centre)
            ranks.append(int(h["rank"]))
            prof = profiles.get(int(h["hotspot_id"]))
            if prof is None:
                continue
            x = np.asarray(prof["chainage_m"], dtype=float)
            dd = np.asarray(prof["dd_J"], dtype=float)
            # DD_i lies between supports i and i+1 (N - 1 values); older stores hold one value
            # per support (the wrap-around pair E_0 - E_{N-1} last): drawn at the supports
            at = 0.5 * (x[:-1] + x[1:]) if len(dd) == len(x) - 1 else x
            ax_d.plot(at, dd, lw=0.9, color="tab:purple", label=None if drew_dd else "DD per axle, worst class")
            i = int(prof["mdd_index"])
            if 0 <= i < len(dd):
                ax_d.plot([at[i]], [dd[i]], "v", color="tab:red", ms=5, label=None if drew_dd else "MDD")
            drew_dd = True
        if k.size:
            rows = label_rows(centres, LABEL_SPACING_SHARE * span)
            top = float(np.nanmax(k))
            ax_k.set_ylim(top=top * (1.08 + 0.07 * LABEL_ROWS))
            for centre, rank, row in zip(centres, ranks, rows, strict=True):
                ax_k.annotate(f"#{rank}", (centre, top * (1.04 + 0.07 * row)), ha="center", va="bottom",
                              fontsize=7.5, color="darkred")
        ax_d.set_ylabel("DD per axle passage [J]")
        ax_d.set_xlabel("chainage [m]")
        ax_d.axhline(0.0, color="0.5", lw=0.5)
        band = Patch(color="tab:red", alpha=0.18, label="hotspot (#rank in the run)")
        handles, _ = ax_k.get_legend_handles_labels()
        ax_k.legend(handles=[*handles, band], loc="lower left", fontsize=7, ncol=2, framealpha=0.9)
        if drew_dd:
            ax_d.legend(loc="upper right", fontsize=7)
        with warnings.catch_warnings():
            # an id in a script the font lacks is drawn as boxes: no warning per glyph
            warnings.filterwarnings("ignore", message=r"Glyph .* missing from font", category=UserWarning)
            fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def write_report(url: str | URL | None, run: RunRef = None, out_dir: Path | str = "out", *, html: bool = False,
                 geometry: LineGeometry | None = None, band: float = DEFAULT_UNCHANGED_BAND,
                 thresholds: PriorityThresholds | None = None) -> list[Path]:
    """Write the report of ``run`` (default: the latest complete run) under
    ``out_dir/run-<id>/``; returns the files written (CSV files first). With ``html`` also
    ``report.html`` (:mod:`trackdeg.store.report_html`: the work list with ``thresholds``, the
    changes since the previous campaign within ``band``, the charts, the map, where the profile
    gave coordinates or ``geometry`` places the hotspots).

    All files are written into a staging folder in ``out_dir`` and renamed to ``run-<id>``
    when complete (an older report of that run is replaced); on any error the staging folder
    is removed and ``out_dir`` is as it was (also not created if it did not exist)."""
    data = report_data(url, run)
    data["info"] = run_info(url, data["run_id"])
    if html:
        data["html"] = html_inputs(url, data["run_id"], geometry=geometry, band=band, thresholds=thresholds)
    out = Path(out_dir)
    folder = out / f"run-{data['run_id']}"
    created = [p for p in (out, *out.parents) if not p.exists()]
    out.mkdir(parents=True, exist_ok=True)
    stage = out / f".{folder.name}.{uuid.uuid4().hex[:12]}.partial"
    try:
        stage.mkdir()
        names = _write_files(data, stage)
        _publish(stage, folder)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        for path in created:  # deepest first: only the folders this call made, if still empty
            try:
                path.rmdir()
            except OSError:
                break
        raise
    return [folder / name for name in names]


def _write_files(data: dict[str, Any], folder: Path) -> list[str]:
    """Every file of the report into ``folder``; their names (CSV files first)."""
    names = ["lines.csv", "tracks.csv", "hotspots.csv"]
    per_track = track_table(data)
    line_table(per_track).to_csv(folder / names[0], index=False)
    per_track.to_csv(folder / names[1], index=False)
    data["hotspots"].to_csv(folder / names[2], index=False)
    ranked: pd.DataFrame = data["hotspots"]
    charts = chart_names((t["line_id"], t["track"]) for t in data["tracks"])
    for t in data["tracks"]:
        mine = ranked[(ranked["line_id"] == t["line_id"]) & (ranked["track"] == t["track"])]
        name = charts[(t["line_id"], t["track"])]
        # the run's detection settings ride with the track (the chart draws its baseline and threshold)
        _chart({**t, "run_detection": data["info"].get("detection")}, mine, data["profiles"], folder / name)
        names.append(name)
    if "html" in data:
        (folder / "report.html").write_text(render_html(data, per_track, folder), encoding="utf-8")
        names.append("report.html")
    return names


def _publish(stage: Path, folder: Path) -> None:
    """Rename the complete ``stage`` to ``folder``; an existing ``folder`` (an older report of
    the run) is moved aside first and deleted once the new one is in place (put back if the
    rename fails)."""
    if not folder.exists() and not folder.is_symlink():
        stage.rename(folder)
        return
    old = folder.with_name(f".{folder.name}.{uuid.uuid4().hex[:12]}.old")
    folder.rename(old)
    try:
        stage.rename(folder)
    except BaseException:
        old.rename(folder)
        raise
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink(missing_ok=True)
