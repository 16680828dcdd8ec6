"""The report's PNGs, drawn from a sweep's trials table (read-only): errors, time to engage, convergence map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from ncsm.experiments.stats import ERROR_COLUMNS, PAPER_TOLERANCE_MM, counted

STATUS_COLOURS = {"engaged": "tab:green", "timeout": "tab:orange", "lost-target": "tab:red", "aborted": "tab:purple",
                  "unconverged": "tab:brown", "infeasible": "0.75"}
OTHER_COLOUR = "0.45"
ERROR_TITLES = {
    "normal": "normal (n, out of the surface)",
    "tangent_h": "horizontal tangent (t1)",
    "tangent_v": "vertical tangent (t2)",
    "norm": "distance |A − B|",
}


def _no_data(ax: plt.Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def error_histograms(table: dict[str, np.ndarray], path: Path) -> None:
    """Histograms of the signed engagement errors (and of |A − B|) over the engaged trials, mm."""
    engaged = table["engaged"].astype(bool)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (label, column) in zip(axes.flat, ERROR_COLUMNS, strict=True):
        e = table[column][engaged]
        ax.set_title(ERROR_TITLES[label])
        if e.size == 0:
            _no_data(ax, "no engaged trial")
            continue
        ax.hist(e, bins=max(5, min(40, int(np.sqrt(e.size)) * 2)), color="tab:blue", alpha=0.8)
        sign = "" if label == "norm" else "+"
        spread = f", std {np.std(e, ddof=1):.3f} mm" if e.size > 1 else ""
        ax.axvline(float(np.mean(e)), color="k", lw=1.2, label=f"mean {np.mean(e):{sign}.3f} mm{spread}")
        if label in PAPER_TOLERANCE_MM:
            tol = PAPER_TOLERANCE_MM[label]
            ax.axvspan(-tol, tol, color="tab:green", alpha=0.10, label=f"paper Table 1 tolerance ±{tol} mm")
            half = 1.25 * float(np.max(np.abs(e)))
            ax.set_xlim(-half, half)  # centred on zero, scaled to the data (the band may extend past it)
            ax.set_xlabel("tip A − target B (mm)")
        else:
            ax.set_xlim(0.0, 1.1 * float(np.max(e)))
            ax.set_xlabel("|A − B| (mm)")
        ax.set_ylabel("trials")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Engagement error at the end of the maneuver, {int(engaged.sum())} engaged trials (truth)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def time_to_engage(table: dict[str, np.ndarray], path: Path) -> None:
    """Histogram of the time to engage, and the fraction of the feasible trials engaged by time t."""
    engaged = table["engaged"].astype(bool)
    t = np.sort(table["time_s"][engaged])
    n = int(counted(table).sum())
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.set_title("Time to engage (engaged trials)")
    ax2.set_title("Fraction of the feasible trials engaged by time t")
    if t.size == 0:
        _no_data(ax1, "no engaged trial")
        _no_data(ax2, "no engaged trial")
    else:
        ax1.hist(t, bins=max(5, min(40, int(np.sqrt(t.size)) * 2)), color="tab:blue", alpha=0.8)
        ax1.axvline(float(np.median(t)), color="k", lw=1.2, label=f"median {np.median(t):.1f} s")
        ax1.set_xlabel("simulated time from start to engagement (s)")
        ax1.set_ylabel("trials")
        ax1.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax1.legend(fontsize=8)
        ax2.step(np.concatenate([[0.0], t]), np.arange(t.size + 1) / n, where="post", color="tab:green")
        ax2.axhline(t.size / n, color="0.5", ls="--", lw=1, label=f"final success rate {100 * t.size / n:.1f} %")
        ax2.set_xlim(0.0, float(np.max(table["time_s"])) * 1.02)  # to the time limit if any trial timed out
        ax2.set_ylim(0.0, 1.02)
        ax2.set_xlabel("simulated time t (s)")
        ax2.set_ylabel(f"fraction of the {n} feasible trials engaged")
        ax2.legend(fontsize=8, loc="lower right")
        ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_surface(ax: plt.Axes, t1_extent: tuple[float, float]) -> None:
    lo, hi = t1_extent
    ax.plot([0.0, 0.0], [lo, hi], color="0.2", lw=3, solid_capstyle="butt")
    ax.plot(0.0, 0.0, marker="*", ms=14, color="gold", mec="k", zorder=5, ls="none", label="target B")
    ax.annotate("target surface", (0.0, hi), xytext=(5, -5), textcoords="offset points", va="top", fontsize=8)


def convergence_map(table: dict[str, np.ndarray], path: Path) -> None:
    """Start poses in the target's frame (top view), coloured by outcome; engaged ones by final error."""
    n_m, t1_m = table["start_n_m"], table["start_t1_m"]
    dn, dt1 = table["start_dir_n"], table["start_dir_t1"]
    status = table["status"]
    engaged = table["engaged"].astype(bool)
    n_max = max(1.0, float(np.max(n_m))) * 1.08
    t1_max = max(0.5, float(np.max(np.abs(t1_m)))) * 1.15
    arrow = 0.3  # m: drawn length of the heading arrows
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 5.2), sharex=True, sharey=True)
    for ax in (ax1, ax2):
        _draw_surface(ax, (-t1_max, t1_max))
    for s in sorted(set(status.tolist()), key=lambda s: (s != "engaged", s)):
        m = status == s
        colour = STATUS_COLOURS.get(s, OTHER_COLOUR)
        ax1.quiver(n_m[m], t1_m[m], dn[m] * arrow, dt1[m] * arrow, color=colour, angles="xy", scale_units="xy",
                   scale=1, width=0.0025, alpha=0.6)
        # Failures are rare in a good sweep: draw them larger, outlined, on top of the engaged cloud.
        size, edge, z = (14, "none", 3) if s == "engaged" else (46, "black", 4)
        ax1.scatter(n_m[m], t1_m[m], s=size, color=colour, edgecolors=edge, label=f"{s}: {int(m.sum())}", zorder=z)
    ax1.set_title(f"Outcome by start pose ({status.size} trials; arrows: initial heading)")
    ax1.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.07, 0.0))
    if engaged.any():
        sc = ax2.scatter(n_m[engaged], t1_m[engaged], c=table["error_norm_mm"][engaged], s=18, cmap="viridis", zorder=3)
        fig.colorbar(sc, ax=ax2, label="final |A − B| (mm)", shrink=0.9)
    else:
        _no_data(ax2, "no engaged trial")
    if not engaged.all():
        ax2.scatter(n_m[~engaged], t1_m[~engaged], s=60, marker="x", color="red", label="not engaged", zorder=4)
    ax2.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.07, 0.0))
    ax2.set_title("Final error of the engaged trials by start pose")
    for ax in (ax1, ax2):
        ax.set_aspect("equal")
        ax.set_xlim(-0.3, n_max)
        ax.set_ylim(-t1_max, t1_max)
        ax.set_xlabel("start position out from the surface, along n (m)")
        ax.grid(alpha=0.3)
    ax1.set_ylabel("start position along the surface, along t1 (m)")
    fig.suptitle("Convergence map: where the cart started, seen from above in the target's frame (B at the origin)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
