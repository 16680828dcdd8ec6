"""Figures from a SimResult (read-only): top view (paper Fig. 3), camera space (Fig. 2), histories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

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
    idx = np.unique(np.linspace(0, len(result.t) - 1, n_snapshots).round().astype(int))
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
    """Per camera: the cue samples and B's image over time, in pixels (paper Fig. 2's camera space)."""
    cams = result.scenario.cameras
    fig, axes = plt.subplots(1, len(cams), figsize=(6 * len(cams), 4.8), squeeze=False)
    t = np.array([s.t_taken for s in result.samples])
    for c, (ax, cam) in enumerate(zip(axes[0], cams, strict=True)):
        W, H = cam.resolution
        if len(t):
            cues = np.stack([s.cues_uv[c] for s in result.samples])  # (n, M, 2)
            tgt = np.stack([s.target_uv[c] for s in result.samples])
            ax.plot(cues[:, :, 0].ravel(), cues[:, :, 1].ravel(), ".", ms=1.5, color="tab:blue", label="cue samples")
            sc_ = ax.scatter(tgt[:, 0], tgt[:, 1], c=t, s=4, cmap="plasma", label="B's image (colour = time)")
            fig.colorbar(sc_, ax=ax, label="t (s)")
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.set_aspect("equal")
        ax.set_title(f"camera {cam.name} ({W}×{H} px)")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def history(result: SimResult, path: str | Path) -> None:
    """Wheel rates, θ3 and θ3_r and the drive voltages over time, with phase boundaries."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    t = result.t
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
    ax.set_xlabel("t (s)")
    for ax in axes:
        for t0, name in result.phases:
            ax.axvline(t0, color="0.6", lw=0.6, ls=":")
            if ax is axes[0]:
                ax.annotate(name, (t0, 1.0), xycoords=("data", "axes fraction"), fontsize=7, va="bottom")
        ax.legend(loc="best", fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
