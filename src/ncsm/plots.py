"""Figures from a SimResult (read-only): top view (paper Fig. 3), camera space (Fig. 2), histories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ncsm.csm import distance_to_trace, project, trace
from ncsm.geometry import cart_to_world
from ncsm.kinematics import tip_point
from ncsm.sim import SimResult


def _cart_outline_K(outline: tuple[float, float, float], track: float) -> tuple[np.ndarray, np.ndarray]:
    """Body corners and the four ground contacts (two drive wheels on the axle, two casters) in K."""
    x_rear, x_front, hw = outline
    body = np.array([[x_rear, -hw, 0], [x_front, -hw, 0], [x_front, hw, 0], [x_rear, hw, 0], [x_rear, -hw, 0]])
    caster_x = x_rear + 0.08
    contacts = np.array([[0, track / 2, 0], [0, -track / 2, 0], [caster_x, 0.6 * hw, 0], [caster_x, -0.6 * hw, 0]])
    return body, contacts


def top_view(result: SimResult, path: str | Path, n_snapshots: int = 6) -> None:
    """Top view of the maneuver like the paper's Figure 3."""
    sc = result.scenario
    body_K, contacts_K = _cart_outline_K(sc.platform.outline, sc.platform.track)
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.plot(result.pose[:, 0], result.pose[:, 1], "-", color="0.5", lw=1, label="path of K (axle midpoint)")
    # Snapshots evenly along the path (the cart stands still for much of the maneuver), plus the end.
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(result.pose[:, :2], axis=0).T))])
    idx = np.searchsorted(s, np.linspace(0.0, s[-1], n_snapshots)[:-1])
    idx = np.unique(np.append(np.minimum(idx, len(result.t) - 1), len(result.t) - 1))
    cmap = plt.get_cmap("viridis")
    for j, i in enumerate(idx):
        c = cmap(j / max(1, len(idx) - 1))
        pose = result.pose[i]
        body = cart_to_world(pose, body_K)
        contacts = cart_to_world(pose, contacts_K)
        pivot = cart_to_world(pose, np.array(sc.arm.pivot))
        tip = cart_to_world(pose, tip_point(result.theta3[i], sc.arm.pivot, sc.arm.length))
        ax.plot(body[:, 0], body[:, 1], "-", color=c, lw=1.2)
        ax.plot(contacts[:, 0], contacts[:, 1], "o", color=c, ms=3)
        ax.plot([pivot[0], tip[0]], [pivot[1], tip[1]], "-", color=c, lw=2.5)
        ax.annotate(f"{result.t[i]:.1f} s", body[2, :2], fontsize=7, color=c)
    B = sc.target.B
    n = np.array(sc.target.normal, dtype=float)
    n = n / np.linalg.norm(n)
    wall = np.cross([0, 0, 1.0], n)[:2] * 0.6
    ax.plot([B[0] - wall[0], B[0] + wall[0]], [B[1] - wall[1], B[1] + wall[1]], "k-", lw=3, label="target surface")
    ax.plot(B[0], B[1], "o", color="crimson", ms=12, label=f"target B (z = {B[2]:.2f} m)")
    ax.set_aspect("equal")
    ax.set_xlabel("x_W (m)")
    ax.set_ylabel("y_W (m)")
    ax.set_title(f"Top view — status: {result.status}, t = {result.time_s:.1f} s")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def camera_space(result: SimResult, path: str | Path) -> None:
    """Per camera, like the paper's Figure 2: the tip's trace (final C), B's image over time and the cue
    samples (top), and a zoom on the final δ between B and the trace (bottom)."""
    cams = result.scenario.cameras
    d = result.diagnostics
    C, b_final = d.get("C"), d.get("b_final")
    fig, axes = plt.subplots(2, len(cams), figsize=(6.2 * len(cams), 10), squeeze=False,
                             gridspec_kw={"height_ratios": [1.6, 1]})
    t = np.array([s.t_taken for s in result.samples])
    arm = result.belief.arm
    for c, cam in enumerate(cams):
        ax, zoom = axes[0, c], axes[1, c]
        W, H = cam.resolution
        principal = result.belief.cameras[c].principal_px
        pts = [np.array([[0.0, 0.0], [W - 1.0, H - 1.0]])]
        if len(t):
            cues = np.stack([s.cues_uv[c] for s in result.samples]).reshape(-1, 2)  # (n·M, 2)
            tgt = np.stack([s.target_uv[c] for s in result.samples])
            ax.plot(cues[:, 0], cues[:, 1], ".", ms=1.2, color="tab:blue", alpha=0.5, label="cue samples")
            sc_ = ax.scatter(tgt[:, 0], tgt[:, 1], c=t, s=5, cmap="plasma", label="B's image (colour = time)")
            fig.colorbar(sc_, ax=ax, label="t (s)", shrink=0.8)
        if C is not None:
            _, uv = trace(C[c], arm.pivot, arm.length, arm.limits, num=400)
            uv = uv + principal
            ax.plot(uv[:, 0], uv[:, 1], "-", color="black", lw=1.5, label="tip trace over the joint range (final C)")
        if C is not None and b_final is not None:
            b = b_final[c]
            delta, th = distance_to_trace(C[c], arm.pivot, arm.length, arm.limits, b - principal)
            foot = project(C[c], arm.tip(th)) + principal
            ax.plot(*b, "o", color="crimson", ms=8, mfc="none", label="B, final (averaged frames)")
            zoom.plot(uv[:, 0], uv[:, 1], "-k", lw=1.2, label="tip trace")
            zoom.plot(*b, "o", color="crimson", ms=9, mfc="none", label="B")
            zoom.plot(*foot, "x", color="k", ms=8, label="closest trace point")
            zoom.plot([b[0], foot[0]], [b[1], foot[1]], "-", color="crimson", lw=1)
            zoom.set_xlim(b[0] - 0.3, b[0] + 0.3)
            zoom.set_ylim(b[1] + 0.3, b[1] - 0.3)
            zoom.set_aspect("equal")
            zoom.set_title(f"final δ = {float(delta):+.4f} px (zoom ±0.3 px)", fontsize=10)
            zoom.legend(loc="lower left", fontsize=7)
        else:
            zoom.set_axis_off()
        zoom.set_xlabel("u (px)")
        zoom.set_ylabel("v (px)")
        # Frame the interesting part of the image: the data, with a margin, inside the sensor.
        data = np.vstack([a for a in ax.collections[0].get_offsets()] if ax.collections else pts[0])
        lines = [ln.get_xydata() for ln in ax.get_lines()]
        allpts = np.vstack([data, *lines]) if lines else data
        allpts = allpts[np.all(np.isfinite(allpts), axis=1)]
        lo, hi = allpts.min(axis=0) - 60, allpts.max(axis=0) + 60
        ax.set_xlim(max(lo[0], -0.5), min(hi[0], W - 0.5))
        ax.set_ylim(min(hi[1], H - 0.5), max(lo[1], -0.5))
        ax.set_aspect("equal")
        ax.set_title(f"camera {cam.name} ({W}×{H} px; the part in use)")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def history(result: SimResult, path: str | Path) -> None:
    """Wheel rates, θ3 and θ3_r, the drive voltages and (for the CSM maneuver) |δ| per camera over time,
    with phase boundaries."""
    log = result.diagnostics.get("log")
    n = 4 if log is not None and len(log["t"]) else 3
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.4 * n + 0.6), sharex=True)
    t = result.t
    if n == 4:
        ax = axes[-1]
        delta = np.abs(np.asarray(log["delta"]))
        for c, cam in enumerate(result.scenario.cameras):
            ax.semilogy(log["t"], np.maximum(delta[:, c], 1e-4), ".-", ms=3, lw=0.8, label=f"|δ| camera {cam.name}")
        ax.axhline(result.scenario.control.tolerance_px, color="k", ls="--", lw=0.8, label="tolerance")
        ax.set_ylabel("|δ| (px)")
    ax = axes[0]
    ax.plot(t, result.wheel_rates[:, 0], label="θ̇1 left")
    ax.plot(t, result.wheel_rates[:, 1], label="θ̇2 right")
    ax.plot(t, result.wheel_rate_cmd[:, 0], "--", color="tab:blue", lw=0.8, label="command left")
    ax.plot(t, result.wheel_rate_cmd[:, 1], "--", color="tab:orange", lw=0.8, label="command right")
    ax.set_ylabel("wheel rate (rad/s)")
    ax = axes[1]
    ax.plot(t, np.degrees(result.theta3), label="θ3")
    ax.plot(t, np.degrees(result.theta3_ref), "--", label="θ3_r")
    ax.set_ylabel("arm angle (deg)")
    ax = axes[2]
    for j, lab in enumerate(("V left", "V right", "V arm")):
        ax.plot(t, result.voltages[:, j], lw=0.8, label=lab)
    ax.set_ylabel("voltage (V)")
    axes[-1].set_xlabel("t (s)")
    for ax in axes:
        named = set()
        for t0, name in result.phases:
            ax.axvline(t0, color="0.6", lw=0.6, ls=":")
            if ax is axes[0] and name not in named:  # label each phase once (settle/step repeat)
                named.add(name)
                ax.annotate(name, (t0, 1.0), xycoords=("data", "axes fraction"), fontsize=7, va="bottom", rotation=30)
        ax.legend(loc="best", fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
