"""The figures of the studies (matplotlib, Agg backend, imported lazily): one function per
study, ``plot_<study>(tables, folder) -> [PNG paths]``, drawn from the tables of
:mod:`trackdeg.studies.figs_3_to_5`, :mod:`trackdeg.studies.figs_6_to_8` and
:mod:`trackdeg.studies.chart`.

Every point drawn from a solve whose error estimate exceeds the tolerance (``converged``
False in its table) is marked with a cross (:data:`NOT_CONVERGED_MARKER`, artist gid
:data:`NOT_CONVERGED_GID`) on top of its curve, each panel's key counts them and the title says
how many of the figure's points are flagged; a derived point (a ratio of two solves) is flagged
when either solve is.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from trackdeg.core.solution import SolverSettings
from trackdeg.studies.analysis import nearest
from trackdeg.studies.cases import Tables, count_not_converged
from trackdeg.studies.figs_3_to_5 import DAMPING_FACTOR_KB_MN
from trackdeg.studies.figs_6_to_8 import CLAIM_TOLERANCE, PARAMETERS
from trackdeg.units import N_PER_M_PER_MN_PER_M, NS_PER_M_PER_KNS_PER_M

#: Resolution of the saved figures [dots per inch]; keeps each PNG well under 200 kB.
DPI = 72
#: The matplotlib marker of a point that is not converged.
NOT_CONVERGED_MARKER = "x"
#: The gid of the artists that mark points that are not converged (tests find them by it).
NOT_CONVERGED_GID = "not-converged"


class Flags:
    """Marks the points of a figure whose solve is not converged, and counts the solves.

    :meth:`count` registers the rows of a table the figure is drawn from (the title's count);
    :meth:`mark` / :meth:`frame` draw a cross over each flagged point of one curve (in the
    curve's colour); :meth:`key` draws a panel's legend with the number of its crosses;
    :meth:`title` appends "N of M solves not converged" to a title (nothing when none is).
    """

    def __init__(self, *tables: Any) -> None:
        self.solves = 0
        self.flagged = 0
        self._per_axes: dict[Any, int] = {}
        for frame in tables:
            self.count(frame)

    def count(self, frame: Any) -> None:
        """Register the solves (rows) of ``frame`` and how many are not converged."""
        self.solves += len(frame)
        if "converged" in frame:
            self.flagged += count_not_converged(frame)

    def mark(self, ax: Any, x: Any, y: Any, converged: Any, color: Any = None, *, z: Any = None,
             one_solve: bool = False) -> int:
        """Cross out the points (x, y[, z]) whose ``converged`` is False; how many [-]. With
        ``one_solve`` the points are one solve's (a variant's E_i): the panel's key counts 1."""
        bad = ~np.asarray(converged, dtype=bool)
        n = int(bad.sum())
        if n:
            style = {"marker": NOT_CONVERGED_MARKER, "ls": "none", "ms": 6, "mew": 1.3, "zorder": 5,
                     "color": "k" if color is None else color, "label": "_nolegend_", "gid": NOT_CONVERGED_GID}
            points = [np.asarray(x)[bad], np.asarray(y)[bad]] + ([] if z is None else [np.asarray(z)[bad]])
            ax.plot(*points, **style)
            self._per_axes[ax] = self._per_axes.get(ax, 0) + (1 if one_solve else n)
        return n

    def frame(self, ax: Any, frame: Any, x: str, y: str, color: Any = None) -> int:
        """:meth:`mark` for the rows of a table (none flagged without a ``converged`` column)."""
        return self.mark(ax, frame[x], frame[y], frame["converged"], color) if "converged" in frame else 0

    def key(self, ax: Any, always: bool = True, **legend: Any) -> None:
        """The panel's legend (if ``always`` or the panel has crosses), with an entry for the crosses."""
        n = self._per_axes.get(ax, 0)
        if n:
            ax.plot([], [], NOT_CONVERGED_MARKER, color="k", label=f"not converged ({n})")
        if n or always:
            ax.legend(**legend)

    def title(self, text: str) -> str:
        """``text`` and, if any solve is flagged, how many of the figure's solves are."""
        if not self.flagged:
            return text
        return (f"{text}\nx: {self.flagged} of {self.solves} solves not converged "
                f"(error estimate above the {SolverSettings().tolerance * 100:g} % tolerance)")


def pyplot() -> Any:
    """:mod:`matplotlib.pyplot` with the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, folder: Path, name: str, dpi: int = DPI) -> Path:
    """Save ``fig`` as ``folder/name.png`` at ``dpi`` [dots per inch] and close it; the path."""
    plt = pyplot()
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_convergence(t: Tables, folder: Path) -> list[Path]:
    """Fig. 3 of [1]: E_i [J] along the supports for each N1/N3 and nh variant; ``convergence.png``."""
    plt = pyplot()
    e, flags = t["energy"], Flags(t["variants"])
    v = t["variants"]
    verdict = dict(zip(v["variant"], v["converged"].astype(bool), strict=True)) if "converged" in v else {}
    ch = t["chosen"].set_index("setting")["value"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True, sharey=True)
    for a, fam in zip(ax, ("lengths", "harmonics"), strict=True):
        # the harmonics panel also shows the studies' setting: the automatic, checked nh
        shown = e[e["family"].isin((fam, "automatic") if fam == "harmonics" else (fam,))]
        for var, g in shown.groupby("variant", sort=False):
            study = g["family"].iloc[0] == "automatic"
            chosen = "(calibrated)" in var or "(automatic)" in var
            style = "o-" if study else ("s--" if chosen else ".-")
            ok = verdict.get(var, True)  # a variant is one solve: its E_i share its verdict
            line, = a.plot(g["offset"], g["energy_J"], style, ms=4 if study or chosen else 3, lw=2 if study else 1,
                           label=var if ok else f"{var}: not converged")
            flags.mark(a, g["offset"], g["energy_J"], np.full(len(g), ok), line.get_color(), one_solve=True)
        a.axhline(e["uniform_energy_J"].iloc[0], color="k", ls="--", lw=1, label="uniform track")
        a.axvline(0, color="grey", lw=0.5)
        a.set(xlabel="support index - N1 (0 = degraded support)", title=f"increasing {fam}")
        flags.key(a, fontsize=7)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("E_i per passage [J]")
    fig.suptitle(flags.title(f"Fig. 3: 300 km/h, r = 0.25; calibrated N1/N3 = {int(ch['calibrated_n1'])}/"
                             f"{int(ch['calibrated_n3'])}, automatic nh = {int(ch['auto_nh'])}"))
    return [save_figure(fig, folder, "convergence")]


def plot_damping(t: Tables, folder: Path) -> list[Path]:
    """Fig. 4 of [1]: the four measures [J] over speed per k_b, and MDD per damping factor;
    ``damping_benchmark.png``."""
    plt = pyplot()
    m, d, rs = t["measures"], t["damping"], t["resonance"].set_index("kb_MN")
    flags = Flags(m, d, *([t["uniform"]] if "uniform" in t else []))
    fig, ax = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    panels = (("uniform_energy_J", "(a) uniform track E"), ("rms_J", "(b) RMS"), ("rms_dd_J", "(c) RMS(DD)"),
              ("mdd_J", "(d) MDD"), ("dd_degraded_J", "(e) |DD| after degraded support"))
    for a, (col, title) in zip(ax.flat, panels, strict=False):
        for kb, g in m.groupby("kb_MN"):
            if col == "uniform_energy_J" and "uniform" in t:  # Fig. 4(a): the uniform track's own solves
                g = t["uniform"][t["uniform"]["kb_MN"] == kb]
            line, = a.plot(g["speed_kmh"], g[col], label=f"k_b = {kb:g} MN/m")
            flags.frame(a, g, "speed_kmh", col, line.get_color())
            if col == "uniform_energy_J":
                a.axvline(rs.loc[kb, "system_v1_kmh"], color=line.get_color(), ls=":", lw=1)
        a.set(title=title, xlabel="speed [km/h]", ylabel="[J]")
        a.grid(alpha=0.3)
        if a is ax[0, 0]:
            flags.key(a, fontsize=7, title="dotted: v = l_s f1(wheel/track)", title_fontsize=7)
        else:
            flags.key(a, False, fontsize=7)
    a = ax[1, 2]
    for f, g in d.groupby("factor"):
        line, = a.plot(g["speed_kmh"], g["mdd_J"], label=f"c_b x{f:g}")
        flags.frame(a, g, "speed_kmh", "mdd_J", line.get_color())
    a.set(title=f"(f) MDD, k_b = {DAMPING_FACTOR_KB_MN:g} MN/m", xlabel="speed [km/h]", ylabel="[J]")
    flags.key(a, fontsize=7)
    a.grid(alpha=0.3)
    fig.suptitle(flags.title("Fig. 4: one degraded support r = 0.75, constant ballast damping c_b = 55 kN s/m"))
    return [save_figure(fig, folder, "damping_benchmark")]


def plot_ratio(t: Tables, folder: Path) -> list[Path]:
    """Fig. 5 of [1]: the four measures [J] over speed per r, with the resonance speeds; ``stiffness_ratio.png``."""
    plt = pyplot()
    m, rs, flags = t["measures"], t["resonance"].iloc[0], Flags(t["measures"])
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.8), constrained_layout=True)
    panels = (("rms_J", "(a) RMS"), ("rms_dd_J", "(b) RMS(DD)"), ("mdd_J", "(c) MDD"),
              ("dd_degraded_J", "(d) |DD| after degraded support"))
    for a, (col, title) in zip(ax, panels, strict=True):
        for ratio, g in m.groupby("r"):
            line, = a.plot(g["speed_kmh"], g[col], label=f"r = {ratio:g}")
            flags.frame(a, g, "speed_kmh", col, line.get_color())
        if col == "rms_J":
            g = m[m["r"] == 0.25]
            a.plot(g["speed_kmh"], g["uniform_energy_J"], "k--", lw=1, label="uniform E")
            flags.frame(a, g, "speed_kmh", "uniform_energy_J", "k")  # E_u comes from the same solves
        a.axvline(rs["system_v1_kmh"], color="grey", ls=":", lw=1)
        a.axvline(rs["track_v1_kmh"], color="grey", ls="-.", lw=1)
        a.set(title=title, xlabel="speed [km/h]", ylabel="[J]")
        a.grid(alpha=0.3)
        flags.key(a, a is ax[0], fontsize=7)
    fig.suptitle(flags.title(f"Fig. 5: stiffness ratio; dotted v = l_s f1 wheel/track ({rs['system_f1_Hz']:.0f} Hz), "
                             f"dash-dot v = l_s f1 track alone ({rs['track_f1_Hz']:.0f} Hz)"))
    return [save_figure(fig, folder, "stiffness_ratio")]


def plot_count(t: Tables, folder: Path) -> list[Path]:
    """Fig. 6 of [1]: RMS and MDD [J] over the number of degraded supports, MDD(n)/MDD(1) and MDD(n)/MDD(3) over
    speed [-]; ``degraded_count.png``."""
    plt = pyplot()
    m, s, flags = t["measures"], t["saturation"], Flags(t["measures"])
    speeds = sorted(m["speed_kmh"].unique())
    show = sorted({nearest(speeds, v) for v in (40, 80, 140, 200, 250, 300)})
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8), constrained_layout=True)
    for v in show:
        g = m[np.isclose(m["speed_kmh"], v)].sort_values("n_degraded")
        for a, col in ((ax[0], "rms_J"), (ax[1], "mdd_J")):
            line, = a.plot(g["n_degraded"], g[col], "o-", ms=3, label=f"{v:g} km/h")
            flags.frame(a, g, "n_degraded", col, line.get_color())
    ax[0].set(title="(a) RMS", xlabel="adjacent degraded supports", ylabel="[J]")
    ax[1].set(title="(b) MDD", xlabel="adjacent degraded supports", ylabel="[J]")
    flags.key(ax[0], False, fontsize=7)
    flags.key(ax[1], fontsize=7)
    counts = sorted(m["n_degraded"].unique())
    ok = _converged_by_speed(m, s["speed_kmh"], counts)  # a ratio is flagged when either solve is
    for n in counts:
        line, = ax[2].plot(s["speed_kmh"], s[f"mdd_{n}_over_1"], label=f"{n} degraded")
        flags.mark(ax[2], s["speed_kmh"], s[f"mdd_{n}_over_1"], ok[n] & ok[counts[0]], line.get_color())
    ax[2].set(title="(c) MDD(n) / MDD(1) over speed", xlabel="speed [km/h]", ylabel="[-]")
    flags.key(ax[2], fontsize=7)
    if 3 in counts:
        for n in counts:
            if n > 3:
                y = s[f"mdd_{n}_over_1"] / s["mdd_3_over_1"]
                line, = ax[3].plot(s["speed_kmh"], y, label=f"{n} degraded")
                flags.mark(ax[3], s["speed_kmh"], y, ok[n] & ok[3], line.get_color())
        ax[3].axhspan(1 - CLAIM_TOLERANCE, 1 + CLAIM_TOLERANCE, color="grey", alpha=0.2,
                      label=f"+/-{CLAIM_TOLERANCE:.0%} of MDD(3)")
        ax[3].set(title="(d) MDD(n) / MDD(3): the paper's saturation claim", xlabel="speed [km/h]", ylabel="[-]")
        flags.key(ax[3], fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(flags.title("Fig. 6: number of adjacent degraded supports, r = 0.25"))
    return [save_figure(fig, folder, "degraded_count")]


def plot_subgrade(t: Tables, folder: Path) -> list[Path]:
    """Fig. 7 of [1]: RMS and MDD [J] over speed per k_b and r, and per damping-ratio factor; ``subgrade.png``."""
    plt = pyplot()
    m, d, flags = t["measures"], t["damping_ratio"], Flags(t["measures"], t["damping_ratio"])
    ratios = sorted(m["r"].unique())
    fig, ax = plt.subplots(2, len(ratios) + 1, figsize=(4 * (len(ratios) + 1), 7), constrained_layout=True)
    ymax = {"rms_J": m["rms_J"].max() * 1.05, "mdd_J": m["mdd_J"].max() * 1.05}
    for j, ratio in enumerate(ratios):
        for i, col in enumerate(("rms_J", "mdd_J")):
            a = ax[i, j]
            for kb, g in m[m["r"] == ratio].groupby("kb_MN"):
                line, = a.plot(g["speed_kmh"], g[col], label=f"k_b = {kb:g}")
                flags.frame(a, g, "speed_kmh", col, line.get_color())
            a.set(title=f"{'RMS' if i == 0 else 'MDD'}, r = {ratio:g}", xlabel="speed [km/h]", ylabel="[J]",
                  ylim=(0, ymax[col]))
            a.grid(alpha=0.3)
            if a is ax[0, 0]:
                flags.key(a, fontsize=7, title="MN/m", title_fontsize=7)
            else:
                flags.key(a, False, fontsize=7)
    for i, col in enumerate(("rms_J", "mdd_J")):
        a = ax[i, -1]
        for f, g in d.groupby("factor"):
            line, = a.plot(g["speed_kmh"], g[col], label=f"c_b/k_b x{f:g}")
            flags.frame(a, g, "speed_kmh", col, line.get_color())
        a.set(title=f"(d) damping ratio, {'RMS' if i == 0 else 'MDD'}, r = 0.25", xlabel="speed [km/h]")
        flags.key(a, fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle(flags.title("Fig. 7: ballast/subgrade stiffness (constant damping ratio)"))
    return [save_figure(fig, folder, "subgrade")]


def plot_parameters(t: Tables, folder: Path) -> list[Path]:
    """Fig. 8 of [1]: RMS and MDD [J] over speed per parameter of Table 1 and level; ``parameters.png``."""
    plt = pyplot()
    m, flags = t["measures"], Flags(t["measures"])
    fig, ax = plt.subplots(2, len(PARAMETERS), figsize=(3.2 * len(PARAMETERS), 6.5), constrained_layout=True)
    styles = {"lower": ":", "nominal": "-", "upper": "--"}
    for j, name in enumerate(PARAMETERS):
        g = m[m["parameter"] == name]
        for i, col in enumerate(("rms_J", "mdd_J")):
            a = ax[i, j]
            for (lv, val), gg in g.groupby(["level", "value"], sort=False):
                line, = a.plot(gg["speed_kmh"], gg[col], styles[lv], label=f"{lv} {_fmt_value(name, val)}")
                flags.frame(a, gg, "speed_kmh", col, line.get_color())
            a.set(title=f"{name.replace('_', ' ')}: {'RMS' if i == 0 else 'MDD'}", xlabel="speed [km/h]")
            a.grid(alpha=0.3)
            flags.key(a, i == 0, fontsize=7)
    ax[0, 0].set_ylabel("[J]")
    ax[1, 0].set_ylabel("[J]")
    fig.suptitle(flags.title("Fig. 8: Table 1 parameters at lower / nominal / upper value, r = 0.25"))
    return [save_figure(fig, folder, "parameters")]


def _converged_by_speed(measures: Any, speeds: Any, counts: list[int]) -> dict[int, np.ndarray]:
    """Per number of degraded supports: whether its solve at each of ``speeds`` converged [-]
    (True where the table has no ``converged`` column or no such row)."""
    out = {}
    for n in counts:
        g = measures[measures["n_degraded"] == n]
        out[n] = np.array([bool(g.loc[np.isclose(g["speed_kmh"], v), "converged"].all())
                           if "converged" in g else True for v in speeds])
    return out


def _fmt_value(name: str, value: str) -> str:
    """A Table 1 value (SI, as text) in the unit of the legend."""
    if name == "rail_profile":  # "54E1" would parse as the float 540
        return str(value)
    try:
        x = float(value)
    except ValueError:
        return value
    if name in ("pad_stiffness",):
        return f"{x / N_PER_M_PER_MN_PER_M:g} MN/m"
    if name == "pad_damping":
        return f"{x / NS_PER_M_PER_KNS_PER_M:g} kNs/m"
    if name == "sleeper_spacing":
        return f"{x:g} m"
    return f"{x:g} kg"


def plot_design_chart(t: Tables, folder: Path) -> list[Path]:
    """Figs. 9-10 of [1]: MDD surfaces over k_b x log k_p per speed, and MDD/RMS contours at the largest r
    with the optimum k_p and the points that are not converged marked; ``design_surfaces.png``,
    ``design_contours.png``."""
    plt = pyplot()
    grid, opt, flags = t["grid"], t["optimum"], Flags(t["grid"])  # Fig. 9: every r
    speeds = sorted(grid["speed_kmh"].unique())
    ratios = sorted(grid["r"].unique())
    paths = []
    # Fig. 9: MDD surfaces, one panel per speed, one surface per r.
    fig = plt.figure(figsize=(14, 4.5), constrained_layout=True)
    for j, v in enumerate(speeds):
        a = fig.add_subplot(1, len(speeds), j + 1, projection="3d")
        for k, ratio in enumerate(ratios):
            g = grid[np.isclose(grid["speed_kmh"], v) & np.isclose(grid["r"], ratio)]
            p = g.pivot_table(index="kp_MN", columns="kb_MN", values="mdd_J")
            X, Y = np.meshgrid(p.columns.to_numpy(), np.log10(p.index.to_numpy()))
            a.plot_surface(X, Y, p.to_numpy(), alpha=0.6, linewidth=0, color=f"C{k}")
            if "converged" in g:
                flags.mark(a, g["kb_MN"], np.log10(g["kp_MN"]), g["converged"], f"C{k}", z=g["mdd_J"])
        a.set(title=f"MDD, {v:g} km/h, r = {', '.join(f'{x:g}' for x in ratios)}", xlabel="k_b [MN/m]",
              ylabel="log10 k_p [MN/m]", zlabel="MDD [J]")
    fig.suptitle(flags.title("Fig. 9: MDD over ballast and pad stiffness"))
    paths.append(save_figure(fig, folder, "design_surfaces", dpi=60))
    # Fig. 10: contours of MDD and RMS at the largest r, optimum per k_b marked.
    rmax = ratios[-1]
    flags = Flags(grid[np.isclose(grid["r"], rmax)])  # Fig. 10 draws the largest r only
    fig, ax = plt.subplots(2, len(speeds), figsize=(4.6 * len(speeds), 7.5), constrained_layout=True)
    for j, v in enumerate(speeds):
        g = grid[np.isclose(grid["speed_kmh"], v) & np.isclose(grid["r"], rmax)]
        o = opt[np.isclose(opt["speed_kmh"], v) & np.isclose(opt["r"], rmax)].sort_values("kb_MN")
        for i, (col, ocol) in enumerate((("mdd_J", "kp_opt_mdd_MN"), ("rms_J", "kp_opt_rms_MN"))):
            a = ax[i, j]
            p = g.pivot_table(index="kp_MN", columns="kb_MN", values=col)
            cs = a.contourf(p.columns, p.index, p.to_numpy(), levels=14, cmap="viridis")
            a.contour(p.columns, p.index, p.to_numpy(), levels=14, colors="k", linewidths=0.3)
            fig.colorbar(cs, ax=a, label=f"{col[:-2].upper()} [J]")
            a.plot(o["kb_MN"], o[ocol], "r*-", ms=8, label="optimum k_p")
            verdict = f"{col[:-2]}_opt_converged"  # an optimum from a flagged point is crossed out too
            if verdict in o:
                flags.mark(a, o["kb_MN"], o[ocol], o[verdict], "k")
            flags.frame(a, g, "kb_MN", "kp_MN", "w")  # the points whose error estimate is above the tolerance
            a.set(yscale="log", xlabel="k_b [MN/m]", ylabel="k_p [MN/m]",
                  title=f"{col[:-2].upper()}, {v:g} km/h, r = {rmax:g}")
            flags.key(a, fontsize=7)
    fig.suptitle(flags.title(f"Fig. 10: MDD and RMS at r = {rmax:g}, optimum pad stiffness per k_b"))
    paths.append(save_figure(fig, folder, "design_contours", dpi=60))
    return paths
