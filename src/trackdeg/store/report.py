"""The per-track report of one run: a CSV summary and one PNG chart per track.

Files written into ``out_dir/run-<id>/``:

- ``tracks.csv``: one row per line and track: length, sleepers, hotspot count, worst score
  [J/yr], share of the length degraded, support stiffness mean / CoV / min [MN/m];
- ``lines.csv``: the same per line (stiffness statistics pooled over the line's sleepers,
  share degraded weighted by length);
- ``hotspots.csv``: the run's rows of the ``hotspot_ranking`` view;
- ``<line>_<track>.png``: support stiffness along chainage (the stored, possibly decimated
  profile) above the differential dissipation DD_i = E_{i+1} - E_i (Eq. (45) in [1]) of each
  hotspot's worst traffic class, drawn at the mid chainage of supports i and i+1 and marked at
  its MDD, with the hotspots shaded and labelled with their rank.

matplotlib runs on the Agg backend (no display needed).

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy.engine import URL

from trackdeg.store.read import RunRef, report_data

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


def _safe(name: str) -> str:
    """``name`` usable in a file name (letters, digits, ``-``, ``_``, ``.``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-") or "x"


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


def _chart(track: dict[str, Any], ranked: pd.DataFrame, profiles: dict[int, Any], path: Path) -> None:
    """One PNG: stiffness (top) and DD (bottom) along chainage, hotspots shaded."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, (ax_k, ax_d) = plt.subplots(2, 1, sharex=True, figsize=(11, 6), constrained_layout=True)
    try:
        step = track["profile_step"]
        label = "support stiffness" + (f" (softest of every {step} sleepers)" if step > 1 else "")
        ax_k.plot(track["profile_chainage_m"], track["profile_stiffness_MN_per_m"], lw=0.7, label=label)
        ax_k.set_ylabel("stiffness [MN/m]")
        ax_k.set_title(f"line {track['line_id']}, track {track['track']}: support stiffness and dissipation")
        for _, h in ranked.iterrows():
            prof = profiles.get(int(h["hotspot_id"]))
            if prof is None:
                continue
            x = np.asarray(prof["chainage_m"], dtype=float)
            dd = np.asarray(prof["dd_J"], dtype=float)
            # DD_i lies between supports i and i+1 (N - 1 values); older stores hold one value
            # per support (the wrap-around pair E_0 - E_{N-1} last): drawn at the supports
            at = 0.5 * (x[:-1] + x[1:]) if len(dd) == len(x) - 1 else x
            ax_d.plot(at, dd, lw=1.0, marker=".", ms=3)
            i = int(prof["mdd_index"])
            if 0 <= i < len(dd):
                ax_d.plot([at[i]], [dd[i]], "rv", ms=5)
            n2 = int(h["n_degraded"])
            n1 = int(h["n1"])
            lo, hi = sorted((x[n1], x[n1 + n2 - 1]))
            for ax in (ax_k, ax_d):
                ax.axvspan(lo - 0.3, hi + 0.3, color="tab:red", alpha=0.15, lw=0)
            ax_k.annotate(
                f"#{int(h['rank'])}",
                (lo, float(h["baseline_stiffness_MN_per_m"])),
                textcoords="offset points",
                xytext=(0, 6),
                fontsize=7,
                color="tab:red",
            )
        ax_d.set_ylabel("DD per axle, worst class [J]")
        ax_d.set_xlabel("chainage [m]")
        ax_d.axhline(0.0, color="0.5", lw=0.5)
        ax_k.legend(loc="lower right", fontsize=7)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def write_report(url: str | URL | None, run: RunRef = None, out_dir: Path | str = "out") -> list[Path]:
    """Write the report of ``run`` (default: the latest complete run) under
    ``out_dir/run-<id>/``; returns the files written (CSV files first)."""
    data = report_data(url, run)
    folder = Path(out_dir) / f"run-{data['run_id']}"
    folder.mkdir(parents=True, exist_ok=True)
    written = [folder / "lines.csv", folder / "tracks.csv", folder / "hotspots.csv"]
    per_track = track_table(data)
    line_table(per_track).to_csv(written[0], index=False)
    per_track.to_csv(written[1], index=False)
    data["hotspots"].to_csv(written[2], index=False)
    ranked: pd.DataFrame = data["hotspots"]
    for t in data["tracks"]:
        mine = ranked[(ranked["line_id"] == t["line_id"]) & (ranked["track"] == t["track"])]
        path = folder / f"{_safe(t['line_id'])}_{_safe(t['track'])}.png"
        _chart(t, mine, data["profiles"], path)
        written.append(path)
    return written
