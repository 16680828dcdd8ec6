"""Scenario files: TOML → frozen, validated dataclasses (DESIGN.md §3).

Every field carries its unit, its meaning, its range (every number has one) and
its check in the dataclass metadata; the loader, the validator and the field
reference in docs/scenario.md all read that one place (``reference_markdown``
renders it). The empty file is the
default scenario. Truth lives here (``platform``, ``motors``, ``arm``,
``cameras``, ``target``); what the controller believes is built from it and
``[model]`` by ``ncsm.belief.make_belief`` and never shares an object with it.

Ranges: in a sweep, wherever a field's type holds a number (a scalar field, or one
component of a vector field) the file may write ``[lo, hi]`` instead (all but the
few fields marked *not sweepable*). The type says where a number goes, so
``position = [-0.35, 0.25, 0.9]`` is a fixed vector and
``position = [[-0.45, -0.20], 0.25, 0.9]`` ranges its x. The loaded template holds
each range's midpoint in its place and the range in ``Scenario.ranges`` as
(path, lo, hi), path naming the number (``camera[0].position[0]``), in the
order the file declares them: the draw order. ``draw_trial`` replaces each by a
uniform draw (integers: uniform over lo … hi), mirrors camera[0]'s draws onto
camera[1] when ``[sweep] symmetric_cameras`` (``mirrors_cameras``), and puts a drawn
latency on the ``run.dt`` grid.
"""

from __future__ import annotations

import codecs
import dataclasses
import functools
import inspect
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ncsm.errors import ScenarioError, echo, echo_name
from ncsm.geometry import look_at_rotation, target_frame, yaw_pitch_roll_rotation

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


Bounds = tuple[float, float] | tuple[tuple[float, float], ...]

SEED_MAX = 2**63 - 1  # seeds fit TOML's and SQLite's signed 64-bit integers
WORKSPACE_M = 1000.0  # |x|, |y| of world positions (B, the start): 1e-13 m float resolution there, ample for mm errors
MAX_FILE_BYTES = 1 << 20  # a scenario file is a few kB of TOML; more is not a scenario
MAX_CAMERAS = 8


def fld(
    default: Any, unit: str, doc: str, bounds: Bounds | None = None, *, check: str | None = None, sweepable: bool = True
) -> Any:
    """A dataclass field with the metadata the loader, validator and docs read.

    bounds: the closed range [lo, hi] of a number, or of every element of an array (elements of
    elements too); or one (lo, hi) per element for an array whose elements differ in meaning.
    Every numeric field has bounds. check: None, "ordered" (element 0 < element 1), "nondecreasing"
    (element 0 ≤ element 1), "nonzero" (vector of non-zero length). sweepable: whether a sweep may give
    the field's numbers as ranges (only meaningful for numbers).
    """
    kw = {"default_factory": lambda: default} if isinstance(default, (list, dict)) else {"default": default}
    return field(metadata={"unit": unit, "doc": doc, "bounds": bounds, "check": check, "sweepable": sweepable}, **kw)


@dataclass(frozen=True)
class Platform:
    """The true cart (paper §4, Fig. 1)."""

    wheel_radius: float = fld(0.075, "m", "radius r of the driven wheels", (0.01, 1.0))
    track: float = fld(0.40, "m", "distance b between the driven wheels", (0.05, 5.0))
    mass: float = fld(20.0, "kg", "total mass m of the cart, arm and wheels", (0.5, 2000.0))
    yaw_inertia: float = fld(0.8, "kg·m²", "moment of inertia J of the cart about the vertical axis through K", (1e-3, 1e3))
    wheel_inertia: float = fld(0.01, "kg·m²", "moment of inertia I1 of each wheel about its axle", (1e-5, 10.0))
    wheel_yaw_inertia: float = fld(
        0.005, "kg·m²", "moment of inertia I2 of each wheel about the vertical axis", (1e-5, 10.0)
    )
    wheel_damping: float = fld(0.02, "N·m·s/rad", "viscous rolling/bearing friction at each wheel", (0.0, 10.0))
    caster_x: float = fld(
        -0.45, "m", "x in K of the caster's ground contact (behind the axle): on uneven ground the cart stands on it "
        "and the two wheels", (-5.0, -0.01)
    )
    outline: Vec3 = fld(
        (-0.55, 0.15, 0.25),
        "m",
        "body outline: [x_rear, x_front, half_width] in K (plots; the start must have it in front of the target surface)",
        ((-5.0, 5.0), (-5.0, 5.0), (0.01, 5.0)),
        check="ordered",
    )


@dataclass(frozen=True)
class Motors:
    """The true DC motors and their drive electronics (one per wheel, same type on the arm)."""

    resistance: float = fld(1.0, "Ω", "armature resistance R", (0.01, 100.0))
    inductance: float = fld(0.5e-3, "H", "armature inductance L", (1e-6, 1.0))
    torque_constant: float = fld(
        0.05, "N·m/A", "motor constant Km (torque per amp = back-EMF per rad/s)", (1e-3, 10.0)
    )
    rotor_inertia: float = fld(1e-5, "kg·m²", "rotor inertia, reflected through the gear as N²·J_rotor", (0.0, 0.01))
    gear_ratio: float = fld(20.0, "1", "wheel gear ratio N (motor turns per wheel turn)", (1.0, 1000.0))
    voltage_limit: float = fld(24.0, "V", "supply voltage; commands saturate at ±this", (1.0, 1000.0))
    servo_rate_hz: float = fld(
        1000.0, "Hz", "rate of the drives' wheel-rate and joint loops (voltage held between updates)", (10.0, 1e5),
        sweepable=False,  # 1 / (servo_rate_hz · dt) must be whole: a drawn rate almost never is
    )
    rate_kp: float = fld(2.0, "V·s/rad", "wheel-rate PI loop: proportional gain", (0.0, 100.0))
    rate_ki: float = fld(40.0, "V/rad", "wheel-rate PI loop: integral gain", (0.0, 1e4))


@dataclass(frozen=True)
class Arm:
    """The true 1-DOF arm swinging in the cart's mid-plane (θ3 = 0 horizontal forward, + raises the tip)."""

    pivot: Vec3 = fld((0.30, 0.0, 0.30), "m", "joint axis point in K (axis along y_K)", (-5.0, 5.0))
    length: float = fld(0.50, "m", "pivot-to-tip distance", (0.05, 5.0))
    limits_deg: Vec2 = fld((-20.0, 50.0), "deg", "joint range [min, max] of θ3", (-90.0, 90.0), check="ordered")
    cues: tuple[Vec3, ...] = fld(
        ((0.36, 0.0, 0.02), (0.43, 0.0, -0.02), (0.49, 0.0, 0.02)),
        "m",
        "visual cue centres in the link frame: [along the link, lateral (y_K), perpendicular in the plane]",
        (-5.0, 5.0),
    )
    mass: float = fld(1.0, "kg", "link mass (uniform rod)", (0.01, 100.0))
    gear_ratio: float = fld(100.0, "1", "arm gear ratio (same motor type as [motors])", (1.0, 1e4))
    kp: float = fld(1000.0, "V/rad", "joint position loop: proportional gain", (0.0, 1e5))
    ki: float = fld(5000.0, "V/(rad·s)", "joint position loop: integral gain", (0.0, 1e6))
    kd: float = fld(20.0, "V·s/rad", "joint position loop: derivative gain (on the rate error)", (0.0, 1e4))


@dataclass(frozen=True)
class Camera:
    """One true on-board camera (pinhole, paper eq. 1–2, plus radial distortion)."""

    name: str = fld("cam", "", "label used in plots and records")
    position: Vec3 = fld((-0.35, 0.25, 0.90), "m", "optical centre in K", (-10.0, 10.0))
    look_at: Vec3 | None = fld(
        (1.60, 0.0, 0.40), "m", "point in K on the optical axis (image x kept horizontal)", (-100.0, 100.0)
    )
    rotation_deg: Vec3 | None = fld(
        None, "deg", "instead of look_at: [yaw, pitch_down, roll] from a camera looking along +x_K", (-360.0, 360.0)
    )
    focal_px: float = fld(1000.0, "px", "focal length f", (50.0, 5e4))
    resolution: tuple[int, int] = fld((1280, 960), "px", "image [width, height]", (16, 4096))
    principal_px: Vec2 = fld((639.5, 479.5), "px", "principal point [u, v] (pixel-centre coordinates)", (-1e4, 1e4))
    distortion: Vec2 = fld((0.0, 0.0), "1", "radial distortion [k1, k2] on normalised coordinates", (-1.0, 1.0))

    @property
    def R_KC(self) -> np.ndarray:
        """Camera axes in K (columns x right, y down, z optical axis)."""
        if self.rotation_deg is not None:
            return yaw_pitch_roll_rotation(*np.radians(self.rotation_deg))
        assert self.look_at is not None
        return look_at_rotation(self.position, self.look_at)


def _default_cameras() -> tuple[Camera, ...]:
    return (
        Camera(name="left", position=(-0.35, 0.25, 0.90)),
        Camera(name="right", position=(-0.35, -0.25, 0.90)),
    )


@dataclass(frozen=True)
class Vision:
    """Timing and quality of the visual samples."""

    rate_hz: float = fld(30.0, "Hz", "frame rate: samples are taken at t = k / rate_hz", (0.1, 1000.0))
    latency_s: float = fld(
        0.1, "s", "image-processing time: a sample taken at t_i is delivered at t_i + latency_s", (0.0, 10.0)
    )
    noise_px: float = fld(0.1, "px", "standard deviation of each detected centroid coordinate", (0.0, 100.0))
    dropout: float = fld(0.0, "1", "probability that one feature is missed in one frame", (0.0, 1.0))
    mode: Literal["ideal", "rendered"] = fld(
        "ideal", "", "'ideal': exact projection + noise_px; 'rendered': draw 8-bit frames and detect the blobs (OpenCV)"
    )
    cue_radius: float = fld(0.008, "m", "radius of each (spherical) visual cue on the arm", (1e-3, 0.1))
    target_radius: float = fld(
        0.026, "m", "outer radius of the target marker (a ring on the surface, centred on B; sized by the rule of "
        "docs/vision.md §7)", (1e-3, 0.5)
    )
    arm_occludes: bool = fld(
        False, "", "ideal mode: B is missing in a camera where a cue's image disc overlaps the marker's by more than "
        "1 px, as in rendered frames (which always occlude); false: the paper's idealisation, B always in view"
    )
    blur_px: float = fld(0.8, "px", "rendered mode: standard deviation of the Gaussian optical blur", (0.0, 20.0))
    pixel_noise: float = fld(
        2.0, "grey levels", "rendered mode: standard deviation of the sensor noise (8-bit)", (0.0, 255.0)
    )
    scene: Literal["uniform", "realistic"] = fld(
        "uniform",
        "",
        "rendered mode: 'uniform' grey behind the features, or 'realistic': textured floor and wall with edges, "
        "distractors, seeded light, vignetting, drifting exposure (docs/vision.md)",
    )


@dataclass(frozen=True)
class Faults:
    """What goes wrong on a real robot (truth side: the controller is never told). All off by default."""

    camera_bump_deg: float = fld(
        0.0, "deg", "one camera's true pose turns by this about its own image x axis (+: the view tilts up) at "
        "camera_bump_at_s; its nominal pose does not", (-30.0, 30.0)
    )
    camera_bump_at_s: float = fld(10.0, "s", "when the camera is bumped", (0.0, 1e4))
    camera_bump_camera: int = fld(0, "", "which camera is bumped (index into [[camera]])", (0, 15))
    outlier_rate: float = fld(
        0.0, "1", "probability that a detected cue is reported at a spurious blob near it instead", (0.0, 1.0)
    )
    outlier_radius_px: float = fld(15.0, "px", "spurious blobs lie uniformly within this of the true cue", (0.0, 1e3))
    frame_drop: float = fld(0.0, "1", "fraction of frames that never arrive, dropped in bursts", (0.0, 0.99))
    frame_drop_burst: float = fld(5.0, "frames", "mean length of a burst of dropped frames", (1.0, 1e4))
    occlusion_s: Vec2 = fld(
        (0.0, 0.0), "s", "[t0, t1]: B is hidden from every camera for t0 ≤ t < t1 (equal: never)", (0.0, 1e4),
        check="nondecreasing",
    )
    encoder_counts: int = fld(
        0, "counts/rev", "resolution of every joint encoder (wheels and θ3): readings are the nearest whole count; 0: exact",
        (0, 10_000_000)
    )
    latency_jitter_s: float = fld(
        0.0, "s", "each sample is delivered after latency_s + U(0, this) (on the dt grid), still in order",
        (0.0, 10.0)
    )

    @property
    def any(self) -> bool:
        """Whether any fault is switched on."""
        return (self.camera_bump_deg != 0.0 or self.outlier_rate > 0.0 or self.frame_drop > 0.0
                or self.occlusion_s[1] > self.occlusion_s[0] or self.encoder_counts > 0 or self.latency_jitter_s > 0.0)


@dataclass(frozen=True)
class PlantConfig:
    """Which physics simulates the truth."""

    engine: Literal["builtin", "mujoco"] = fld(
        "builtin", "", "'builtin': ncsm's exact-discretisation plant; 'mujoco': the MuJoCo model generated from the scenario"
    )
    friction: float = fld(
        1.0, "1", "mujoco: wheel–ground sliding friction coefficient (so slip is physical)", (0.01, 10.0)
    )
    slip_mu: float = fld(
        0.0, "1", "builtin: wheel–ground traction coefficient μ; a wheel slides when it would need more than μ·m·g/2 "
        "to roll (docs/dynamics.md §2.5); 0: no traction limit", (0.0, 10.0)
    )
    slip_burst_fraction: float = fld(
        0.0, "1", "builtin: share of the time each wheel spends on soft ground (slip bursts drawn from the seed, "
        "independently per wheel)", (0.0, 0.9)
    )
    slip_burst_s: float = fld(1.0, "s", "builtin: mean duration of a burst (exponential)", (0.001, 1e4))
    slip_burst_ratio: float = fld(
        0.1, "1", "builtin: during a burst the ground is soft: driving against its drag, the wheel slips by this "
        "share of its rim speed (steady state)", (0.01, 0.9)
    )
    slip_burst_drag: float = fld(
        0.5, "s/m", "builtin: soft ground's rolling resistance per unit load and hub speed (0.5: 0.1 × the load at "
        "0.2 m/s)", (0.001, 100.0)
    )

    terrain_amplitude_m: float = fld(
        0.0, "m", "uneven ground, a smooth random height field drawn from the seed with the RMS height of a "
        "sinusoid of this amplitude (docs/dynamics.md §2.6; MuJoCo: the same field as its height field, "
        "docs/mujoco.md); 0: flat", (0.0, 0.2)
    )
    terrain_wavelength_m: float = fld(
        1.0, "m", "the height field's wavelengths lie within an octave around this", (0.1, 100.0)
    )

    @property
    def slips(self) -> bool:
        """Whether the built-in plant models traction (else the wheels roll without slip)."""
        return self.slip_mu > 0.0 or self.slip_burst_fraction > 0.0


@dataclass(frozen=True)
class Target:
    """The target point B on a surface in the world."""

    position: Vec3 = fld(
        (0.0, 0.0, 0.42),
        "m",
        "B in W (the workspace: |x|, |y| up to 1 km; z is B's height above the ground)",
        ((-WORKSPACE_M, WORKSPACE_M), (-WORKSPACE_M, WORKSPACE_M), (0.0, 10.0)),
    )
    normal: Vec3 = fld(
        (-1.0, 0.0, 0.0),
        "1",
        "outward surface normal at B in W (toward the robot); must not be vertical",
        (-1000.0, 1000.0),
        check="nonzero",
    )
    height: float | None = fld(
        None, "m", "if set, overrides position's z (B's height above the ground)", (0.0, 10.0)
    )

    @property
    def B(self) -> np.ndarray:
        """B in W, with ``height`` applied."""
        p = np.array(self.position, dtype=float)
        if self.height is not None:
            p[2] = self.height
        return p

    @property
    def frame(self) -> np.ndarray:
        """Rows (n, t1, t2) of the target frame (DESIGN.md §2)."""
        return target_frame(self.normal)


@dataclass(frozen=True)
class Start:
    """Where the cart starts: an absolute ``pose`` or a pose relative to the target.

    Either way, the corners of ``[platform] outline`` must start in front of the target surface
    (the vertical plane through B across the horizontal part of ``[target] normal``); in a sweep,
    for every start the ranges allow.
    """

    pose: Vec3 | None = fld(
        None,
        "m, m, deg",
        "absolute start [x, y, phi_deg] in W; overrides the relative fields",
        ((-WORKSPACE_M, WORKSPACE_M), (-WORKSPACE_M, WORKSPACE_M), (-360.0, 360.0)),
    )
    distance: float = fld(3.5, "m", "from B's ground point to K's origin", (0.1, 100.0))
    bearing_deg: float = fld(
        10.0, "deg", "where the cart stands, measured from the target normal about z", (-180.0, 180.0)
    )
    heading_deg: float = fld(
        5.0, "deg", "cart heading relative to the line from the cart to B", (-180.0, 180.0)
    )


@dataclass(frozen=True)
class Model:
    """What the controller believes: errors applied to the truth to make the nominal model."""

    arm_length_error: float = fld(0.01, "1", "nominal arm length = true × (1 + this)", (-0.5, 0.5))
    pivot_error: Vec3 = fld((0.005, 0.0, 0.0), "m", "nominal pivot = true + this", (-0.5, 0.5))
    wheel_radius_error: float = fld(0.0, "1", "nominal wheel radius = true × (1 + this)", (-0.5, 0.5))
    track_error: float = fld(0.0, "1", "nominal track = true × (1 + this)", (-0.5, 0.5))
    focal_error: float = fld(0.05, "1", "nominal f = true × (1 ± this), sign drawn from the seed", (0.0, 0.5))
    camera_position_error: float = fld(
        0.01, "m", "each nominal camera displaced by components uniform in ±this", (0.0, 1.0)
    )
    camera_rotation_error_deg: float = fld(
        1.0, "deg", "each nominal camera rotated about each axis by uniform ±this", (0.0, 30.0)
    )


@dataclass(frozen=True)
class Control:
    """Controller selection, rates, gains and tolerances (the maneuver of paper §3–4)."""

    base: Literal["servo-trace", "servo-horizontal", "arc", "csm", "open-loop"] = fld(
        "servo-trace",
        "",
        "base strategy: the paper's three; 'csm' (pure CSM: servo-trace through a wheel radius and track learned "
        "from the images, never the nominal ones); or 'open-loop' (a scripted drive that does not aim)",
    )
    arm: Literal["csm"] = fld("csm", "", "arm strategy: pure CSM (estimate C, solve θ3, upgrade the plan on-line)")
    method: Literal["csm", "calibrated", "ibvs"] = fld(
        "csm",
        "",
        "how the maneuver aims: 'csm' (camera-space models estimated from the arm's samples); the baselines "
        "'calibrated' (trusts the nominal cameras and arm: triangulated B, nominal inverse kinematics) and 'ibvs' "
        "(image-based visual servoing of tip and B, interaction matrix from the nominal model)",
    )
    ibvs_gain: Vec3 = fld(
        (0.5, 2.0, 1.0),
        "1/s, 1/s, 1/(s·px)",
        "ibvs: adaptive gain λ(‖e‖) [λ(0), λ(∞), |λ'(0)|] (ViSP's form): high far from the goal, low near it",
        (0.0, 100.0),
    )
    ibvs_fine_px: float = fld(
        1.0, "px", "ibvs: below this |e| in every camera the continuous servo becomes look-then-move", (0.001, 1000.0)
    )
    rate_hz: float = fld(100.0, "Hz", "control update rate (commands are held between updates)", (1.0, 1000.0))
    speed: float = fld(0.3, "m/s", "cruise speed of the cart", (0.01, 10.0))
    yaw_rate: float = fld(0.5, "rad/s", "largest commanded yaw rate of the cart", (0.01, 20.0))
    reduction: Literal["normal", "pinv"] = fld(
        "normal", "", "servo-trace: reduce the 4×2 Jacobian by projection on the trace normals (2×2) or by its pseudo-inverse"
    )
    focal: Literal["estimate", "nominal"] = fld(
        "estimate", "", "flattening's focal length: estimated from the sweep's perspective, or the nominal f0 as is"
    )
    gain: float = fld(
        0.8, "1/s", "base servo gain: error decays as exp(−gain·t) until the speed limits bind", (0.01, 20.0)
    )
    sweep_s: float = fld(
        4.0, "s", "duration of the pre-planned arm sweep (the 'sufficiently rich' motion)", (0.5, 600.0)
    )
    arm_rate: float = fld(0.5, "rad/s", "peak arm rate of the engagement trajectory", (0.01, 10.0))
    fine_px: float = fld(
        4.0, "px", "below this camera-space error the base switches to look-then-move steps", (0.01, 1000.0)
    )
    tolerance_px: float = fld(
        0.03, "px", "base motion ends when the camera-space error is below this in every camera, whatever the noise, "
        "if it also maps to less than converged_mm",
        (1e-4, 100.0),
    )
    converged_mm: Vec2 = fld(
        (0.05, 0.05),
        "mm",
        "[normal, tangent]: an error below tolerance_px ends the base motion only if it maps (refined Jacobian) to "
        "less than this: a pixel is worth more millimetres along the cameras' depth",
        (1e-4, 100.0),
    )
    stop_tolerance_mm: Vec2 = fld(
        (0.5, 0.25),
        "mm",
        "[normal, tangent]: the base also stops when its error is below what its frames resolve or stopped "
        "improving, if that error maps (refined Jacobian) to less than this; else it ends 'unconverged'. A look "
        "whose error + resolution maps over it averages on first (max_vouch_frames)",
        (1e-3, 100.0),
    )
    identify_rad: Vec2 = fld(
        (0.4, 2.0),
        "rad",
        "base = 'csm': [turn, forward] wheel turns of the identification moves (a turn in place toward B, then "
        "straight on), from which r and b are first learned",
        (0.01, 100.0),
    )
    refine: Literal["secant", "none"] = fld(
        "secant", "", "base image Jacobian: refined from what each look-then-move step did (Broyden), or nominal"
    )
    average_frames: int = fld(
        10, "", "fewest frames of B averaged while standing, for a look-then-move step", (1, 10_000)
    )
    precision_px: float = fld(
        0.012,
        "px",
        "near the goal, average until the standard error of B's image (from the frames' own scatter) is below this",
        (1e-4, 100.0),
    )
    max_average_frames: int = fld(90, "", "most frames averaged for one look", (1, 10_000))
    max_vouch_frames: int = fld(
        360, "", "most frames one look near the goal may average when max_average_frames leave its error + "
        "resolution over stop_tolerance_mm (fewer frames cannot vouch for the base)", (1, 100_000)
    )
    probe_px: float = fld(
        1.0,
        "px",
        "below this error the arm probes the terminal region once (samples near θ3*) before the last steps",
        (1e-3, 1000.0),
    )
    probe_deg: Vec2 = fld(
        (6.0, 1.5),
        "deg",
        "probe sweep from θ3* + side·first to θ3* + side·second (side away from θ3 = 0, so the tip stays off the surface)",
        (0.01, 90.0),
    )
    max_fine_steps: int = fld(12, "", "look-then-move steps allowed before the base gives up ('unconverged')", (1, 1000))
    terminal_width_deg: float = fld(
        8.0, "deg", "width of the joint-space weighting around the terminal θ3", (0.1, 180.0)
    )
    engage_width_deg: float = fld(
        3.0, "deg", "width of that weighting while the arm engages (the probe's samples near θ3* then decide the "
        "goal; a wider bell compromises on the arm's layout: docs/maneuver.md)", (0.1, 180.0)
    )
    engage_tolerance_deg: float = fld(
        0.002, "deg", "engaged when θ3 and its latest re-solved goal agree within this", (1e-6, 10.0)
    )
    cue_gate_px: float = fld(
        3.0, "px", "a cue detection farther than this from where its last two sightings put it (linear in θ3) is "
        "rejected as a spurious blob (control/gating.py)", (0.1, 1000.0)
    )
    cue_gate_frames: int = fld(
        5, "", "frames a cue stays rejected before its track restarts; every cue of a camera displaced alike for "
        "this many frames means the camera moved: its samples are forgotten and the arm sweeps again", (1, 1000)
    )
    cue_clearance_px: float = fld(
        40.0, "px", "B missing with a cue's image this near where B's should be is behind the resting arm: the "
        "approaching cart drives on past it, a standing one moves the arm's rest until every cue is this far (the "
        "default: a cue's disc and the 26 mm marker's at the end of the approach, with ≈ 10 px to spare); 0: the "
        "cart only waits (docs/maneuver.md)", (0.0, 1000.0)
    )
    lost_frames: int = fld(
        150, "", "consecutive frames without B in some camera before 'lost-target' (the cart waits for B meanwhile)",
        (1, 100_000)
    )


@dataclass(frozen=True)
class Run:
    """Integration and run settings."""

    dt: float = fld(
        0.001, "s", "physics step (the motor electrical dynamics are discretised exactly)", (1e-5, 0.01),
        sweepable=False,  # the grid of the servo period and the latency
    )
    duration_s: float = fld(60.0, "s", "simulated time limit", (1e-3, 3600.0))
    seed: int = fld(
        0, "", "seed of every random draw of the run (model errors, noise, dropout)", (0, SEED_MAX),
        sweepable=False,  # a sweep draws each trial's seed from its base seed
    )


@dataclass(frozen=True)
class SweepOptions:
    """How ``ncsm sweep`` draws the ranges (no effect on a run).

    With exactly two cameras and ``symmetric_cameras``, ranges go on camera[0] only and camera[1] is its mirror
    image in the cart's x–z plane for each of them: the same draw, with position y, look_at y, yaw and roll
    negated (every other number copied). A range on camera[1] is then refused.
    """

    symmetric_cameras: bool = fld(
        True, "", "with two cameras, camera[1] takes the mirror image (y → −y) of every draw of camera[0]"
    )


TABLES: dict[str, type] = {
    "platform": Platform,
    "motors": Motors,
    "arm": Arm,
    "camera": Camera,
    "vision": Vision,
    "plant": PlantConfig,
    "faults": Faults,
    "target": Target,
    "start": Start,
    "model": Model,
    "control": Control,
    "run": Run,
    "sweep": SweepOptions,
}


@dataclass(frozen=True)
class Scenario:
    """A fully resolved scenario. ``ranges`` is empty except in a sweep template."""

    platform: Platform = field(default_factory=Platform)
    motors: Motors = field(default_factory=Motors)
    arm: Arm = field(default_factory=Arm)
    cameras: tuple[Camera, ...] = field(default_factory=_default_cameras)
    vision: Vision = field(default_factory=Vision)
    plant: PlantConfig = field(default_factory=PlantConfig)
    faults: Faults = field(default_factory=Faults)
    target: Target = field(default_factory=Target)
    start: Start = field(default_factory=Start)
    model: Model = field(default_factory=Model)
    control: Control = field(default_factory=Control)
    run: Run = field(default_factory=Run)
    sweep: SweepOptions = field(default_factory=SweepOptions)
    ranges: tuple[tuple[str, float, float], ...] = ()

    @property
    def start_pose(self) -> np.ndarray:
        """Cart start pose (x, y, phi) in W, phi in rad."""
        s = self.start
        if s.pose is not None:
            return np.array([s.pose[0], s.pose[1], math.radians(s.pose[2])])
        B = self.target.B
        n = np.array(self.target.normal, dtype=float)
        bearing = math.atan2(n[1], n[0]) + math.radians(s.bearing_deg)
        p = B[:2] + s.distance * np.array([math.cos(bearing), math.sin(bearing)])
        to_B = math.atan2(B[1] - p[1], B[0] - p[0])
        return np.array([p[0], p[1], to_B + math.radians(s.heading_deg)])

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML/JSON-able data (tables as in the file; declared ranges as [lo, hi])."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "cameras":
                out["camera"] = [_table_dict(c) for c in v]
            elif f.name != "ranges":
                out[f.name] = _table_dict(v)
        for path, lo, hi in self.ranges:
            table, index, key, components = parse_range_path(path)
            holder = out[table] if index is None else out[table][index]
            if not components:
                holder[key] = [lo, hi]
                continue
            element = holder[key]
            for i in components[:-1]:
                element = element[i]
            element[components[-1]] = [lo, hi]
        return out


def _table_dict(obj: Any) -> dict[str, Any]:
    d = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue  # TOML has no null; absent means default (None)
        d[f.name] = _plain(v)
    return d


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


# ---------------------------------------------------------------- loading


def load_scenario(path: str | Path, allow_ranges: bool = False) -> Scenario:
    """Read and validate a scenario file (UTF-8 TOML, at most MAX_FILE_BYTES). Raises ScenarioError with the field path."""
    p = Path(path)
    name = echo_name(p)
    try:
        with p.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)  # bounded: /dev/zero or a huge file is refused, not read whole
    except FileNotFoundError:
        raise ScenarioError(f"{name}: file not found") from None
    except OSError as e:
        raise ScenarioError(f"{name}: cannot read ({e.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f"{name}: larger than {MAX_FILE_BYTES >> 20} MiB; a scenario file is a few kB of TOML")
    return parse_scenario(decode_text(data, name), source=name, allow_ranges=allow_ranges)


def decode_text(data: bytes, name: str) -> str:
    """The UTF-8 text of a file's bytes (a UTF-8 byte-order mark is dropped). Raises ScenarioError naming ``name``."""
    for bom, encoding in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                          (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise ScenarioError(f"{name}: {encoding} text; save it as UTF-8")
    nul = data.find(b"\0")
    if nul >= 0:
        raise ScenarioError(f"{name}: a NUL byte at offset {nul}: not a text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{name}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


def parse_scenario(text: str, source: str = "<string>", allow_ranges: bool = False) -> Scenario:
    """Parse TOML text into a validated Scenario."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: TOML syntax error: {e}") from None
    except ValueError as e:  # an integer of thousands of digits
        raise ScenarioError(f"{source}: unreadable value ({e})") from None
    except RecursionError:
        raise ScenarioError(f"{source}: arrays or tables nested too deep") from None
    return scenario_from_dict(data, allow_ranges=allow_ranges)


def scenario_from_dict(data: dict[str, Any], allow_ranges: bool = False) -> Scenario:
    """Build a validated Scenario from nested plain data (as read from TOML or a record)."""
    ranges: list[tuple[str, float, float]] = []
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in TABLES:
            raise ScenarioError(f"[{echo_name(key)}]: unknown table (known: {', '.join(TABLES)})")
        cls = TABLES[key]
        if key == "camera":
            if not isinstance(value, list):
                raise ScenarioError("[camera]: must be an array of tables, written [[camera]]")
            if not 2 <= len(value) <= MAX_CAMERAS:
                raise ScenarioError(f"[[camera]]: between 2 and {MAX_CAMERAS} cameras are required, got {len(value)}")
            kwargs["cameras"] = tuple(_build(cls, v, f"camera[{i}]", allow_ranges, ranges) for i, v in enumerate(value))
        else:
            if not isinstance(value, dict):
                raise ScenarioError(f"[{key}]: must be a table")
            kwargs[key] = _build(cls, value, key, allow_ranges, ranges)
    sc = Scenario(**kwargs, ranges=tuple(ranges))
    if not sc.ranges:
        _validate_cross(sc)
        return sc
    sc = _template(sc)
    _validate_cross(sc)
    for end, name in ((1, "lower"), (2, "upper")):  # the checks across fields that the midpoint alone can miss
        at_end = sc
        for r in sc.ranges:
            at_end = _mirror_draw(_set_number(at_end, r[0], r[end]), r[0], r[end])
        try:
            _validate_cross(replace(at_end, ranges=()))
        except ScenarioError as e:
            raise ScenarioError(f"{e} (with every range at its {name} end)") from None
    return sc


RANGE_PATH = re.compile(r"([a-z_]+)(?:\[(\d+)\])?\.([a-z_0-9]+)((?:\[\d+\])*)")
NEGATED_IN_MIRROR = {("position", (1,)), ("look_at", (1,)), ("rotation_deg", (0,)), ("rotation_deg", (2,))}
ON_DT_GRID = ("vision.latency_s",)  # drawn values are rounded to a whole number of physics steps


def parse_range_path(path: str) -> tuple[str, int | None, str, tuple[int, ...]]:
    """(table, camera index or None, key, component indices) of a range's path, e.g. ``camera[0].position[1]``
    → ("camera", 0, "position", (1,)); ``start.distance`` → ("start", None, "distance", ())."""
    m = RANGE_PATH.fullmatch(path)
    if m is None:
        raise ValueError(f"not a range path: {path!r}")  # ranges are made by the loader: a bug, not bad input
    table, index, key, components = m.groups()
    return table, None if index is None else int(index), key, tuple(int(i) for i in re.findall(r"\d+", components))


def _set_number(sc: Scenario, path: str, x: Any) -> Scenario:
    """``sc`` with the number at a range's ``path`` set to ``x`` (not validated)."""
    table, index, key, components = parse_range_path(path)
    if table == "camera":
        cams = list(sc.cameras)
        cams[index] = replace(cams[index], **{key: _with_component(getattr(cams[index], key), components, x)})
        return replace(sc, cameras=tuple(cams))
    obj = getattr(sc, table)
    return replace(sc, **{table: replace(obj, **{key: _with_component(getattr(obj, key), components, x)})})


def mirrors_cameras(sc: Scenario) -> bool:
    """Whether camera[1] takes the mirror image of camera[0]'s draws (``[sweep] symmetric_cameras``)."""
    return len(sc.cameras) == 2 and sc.sweep.symmetric_cameras


def _mirror_draw(sc: Scenario, path: str, x: Any) -> Scenario:
    """After camera[0]'s number at ``path`` was set to ``x``: camera[1]'s, mirrored in the x–z plane of K."""
    table, index, key, components = parse_range_path(path)
    if table != "camera" or index != 0 or not mirrors_cameras(sc):
        return sc
    return _set_number(sc, f"camera[1].{path.partition('.')[2]}", -x if (key, components) in NEGATED_IN_MIRROR else x)


def _template(sc: Scenario) -> Scenario:
    """A loaded sweep template made consistent with its ranges: camera[1] mirrors camera[0] (if it should) and
    a latency range lies on the dt grid. Raises ScenarioError for a range these rules forbid."""
    if mirrors_cameras(sc):
        for path, _, _ in sc.ranges:
            if path.startswith("camera[1]."):
                raise ScenarioError(
                    f"{path}: camera[1] mirrors camera[0]'s ranges (y → −y); range camera[0], or set "
                    "[sweep] symmetric_cameras = false to draw the cameras independently"
                )
        first, second = sc.cameras
        for key in sorted({parse_range_path(p)[2] for p, _, _ in sc.ranges if p.startswith("camera[0].")}):
            if key == "look_at" and second.rotation_deg is not None:
                raise ScenarioError(
                    "camera[1].rotation_deg: set, so camera[1] cannot mirror camera[0]'s look_at ranges; remove it, "
                    "or set [sweep] symmetric_cameras = false"
                )
            if getattr(second, key) is None:  # e.g. rotation_deg ranged on camera[0] only: mirror it whole
                value = tuple(-v if (key, (i,)) in NEGATED_IN_MIRROR else v for i, v in enumerate(getattr(first, key)))
                sc = replace(sc, cameras=(first, replace(second, **{key: value})))
        for path, _, _ in sc.ranges:
            sc = _mirror_draw(sc, path, _number_at(sc, path))
    for path, lo, hi in sc.ranges:
        if path in ON_DT_GRID:
            for end in (lo, hi):
                if abs(end / sc.run.dt - round(end / sc.run.dt)) > 1e-6:
                    raise ScenarioError(f"{path}: both ends of a range must be whole multiples of run.dt = {sc.run.dt} s, "
                                        f"got {end}")
            sc = _set_number(sc, path, _on_dt_grid(_number_at(sc, path), sc.run.dt))
    return sc


def _number_at(sc: Scenario, path: str) -> Any:
    """The number at a range's ``path`` in ``sc``."""
    table, index, key, components = parse_range_path(path)
    value = getattr(sc.cameras[index] if table == "camera" else getattr(sc, table), key)
    for i in components:
        value = value[i]
    return value


def _on_dt_grid(x: float, dt: float) -> float:
    """``x`` rounded to a whole number of physics steps ``dt``."""
    return round(x / dt) * dt


def _build(cls: type, table: dict[str, Any], path: str, allow_ranges: bool, ranges: list) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"[{path}]: must be a table")
    known = {f.name: f for f in fields(cls)}
    hints = _type_hints(cls)
    values: dict[str, Any] = {}
    for key, raw in table.items():
        if key not in known:
            raise ScenarioError(f"{path}.{echo_name(key)}: unknown key (known: {', '.join(known)})")
        f = known[key]
        fpath = f"{path}.{key}"
        found: list[tuple[str, tuple[int, ...], Any, Any]] = []
        if f.metadata["sweepable"]:
            value = _convert_ranged(raw, hints[key], fpath, (), allow_ranges, found)
        else:
            if isinstance(raw, list) and _number_type(hints[key]) is not None:
                raise ScenarioError(f"{fpath}: not sweepable (a number; see docs/scenario.md), got {echo(raw)}")
            value = _convert(raw, hints[key], fpath)
        _check(value, f.metadata, fpath)
        for rpath, components, lo, hi in found:  # both ends must be valid values, not just the midpoint
            for end in (lo, hi):
                _check(_with_component(value, components, end), f.metadata, fpath)
            ranges.append((rpath, lo, hi))
        values[key] = value
    return cls(**values)


def _number_type(tp: Any) -> type | None:
    """float or int if ``tp`` (or the non-None part of an optional) is that number type, else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    return tp if tp in (float, int) else None


def _convert_ranged(raw: Any, tp: Any, path: str, components: tuple[int, ...], allow_ranges: bool,
                    found: list[tuple[str, tuple[int, ...], Any, Any]]) -> Any:
    """``_convert``, except that wherever ``tp`` has a number, ``raw`` may hold a range [lo, hi]: its midpoint
    goes in the value and (path, components, lo, hi) into ``found`` (components: the indices from the field's
    value down to the number). The type decides, so a vector of numbers is never read as a range."""
    number = _number_type(tp)
    if number is not None and isinstance(raw, list):
        if not allow_ranges:
            raise ScenarioError(f"{path}: a range [lo, hi] is only allowed in `ncsm sweep`; give a number")
        if len(raw) != 2:
            raise ScenarioError(f"{path}: a range is [lo, hi], got {len(raw)} elements {echo(raw)}")
        lo, hi = (_convert(x, number, f"{path}[{i}]") for i, x in enumerate(raw))
        if not lo <= hi:
            raise ScenarioError(f"{path}: range [{lo}, {hi}] has min > max")
        found.append((path, components, lo, hi))
        return lo + (hi - lo) // 2 if number is int else 0.5 * (lo + hi)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    args = typing.get_args(tp)
    if typing.get_origin(tp) is not tuple or not isinstance(raw, list) or not raw:
        return _convert(raw, tp, path)
    if len(args) == 2 and args[1] is Ellipsis:
        element_types = [args[0]] * len(raw)
    elif len(raw) == len(args):
        element_types = list(args)
    else:
        return _convert(raw, tp, path)  # the length error, as for a fixed value
    return tuple(_convert_ranged(x, a, f"{path}[{i}]", (*components, i), allow_ranges, found)
                 for i, (x, a) in enumerate(zip(raw, element_types, strict=True)))


def _with_component(value: Any, components: tuple[int, ...], x: Any) -> Any:
    """``value`` (a number or nested tuples) with the number at ``components`` replaced by ``x``."""
    if not components:
        return x
    i, rest = components[0], components[1:]
    return (*value[:i], _with_component(value[i], rest, x), *value[i + 1:])


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """The evaluated field annotations of a table class (evaluating them is most of a load's time: once each)."""
    return typing.get_type_hints(cls)


def _convert(raw: Any, tp: Any, path: str) -> Any:
    """Convert TOML data to the annotated type, or raise ScenarioError naming ``path``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return _convert(raw, inner[0], path)
    if origin is Literal:
        if not isinstance(raw, str) or raw not in args:
            raise ScenarioError(f"{path}: must be one of {', '.join(map(repr, args))}, got {echo(raw)}")
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {type(raw).__name__} {echo(raw)}")
        try:
            value = float(raw)
        except OverflowError:  # an integer beyond the float range
            raise ScenarioError(f"{path}: must be finite, got an integer of {len(str(raw))} digits") from None
        if not math.isfinite(value):
            raise ScenarioError(f"{path}: must be finite, got {echo(raw)}")
        return value + 0.0  # -0.0 becomes 0.0: a bound ±x of -0.0 would otherwise be an interval with high < low
    if tp is bool:
        if not isinstance(raw, bool):
            raise ScenarioError(f"{path}: expected true or false, got {type(raw).__name__} {echo(raw)}")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ScenarioError(f"{path}: expected an integer, got {type(raw).__name__} {echo(raw)}")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise ScenarioError(f"{path}: expected a string, got {type(raw).__name__} {echo(raw)}")
        return raw
    if origin is tuple:
        if not isinstance(raw, list):
            raise ScenarioError(f"{path}: expected an array, got {type(raw).__name__} {echo(raw)}")
        if len(args) == 2 and args[1] is Ellipsis:
            if not raw:
                raise ScenarioError(f"{path}: must not be empty")
            return tuple(_convert(x, args[0], f"{path}[{i}]") for i, x in enumerate(raw))
        if len(raw) != len(args):
            raise ScenarioError(f"{path}: expected {len(args)} elements, got {len(raw)}")
        return tuple(_convert(x, a, f"{path}[{i}]") for i, (x, a) in enumerate(zip(raw, args, strict=True)))
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # a bug in this module, not bad input


def _check(value: Any, meta: typing.Mapping[str, Any], path: str) -> None:
    """The field's bounds (element by element) and its structural check, on a converted value."""
    if value is None:
        return
    _check_bounds(value, meta["bounds"], meta["unit"], path)
    check = meta["check"]
    if check == "ordered" and not value[0] < value[1]:
        raise ScenarioError(f"{path}: must be in increasing order (element 0 < element 1), got {echo(_plain(value))}")
    if check == "nondecreasing" and not value[0] <= value[1]:
        raise ScenarioError(f"{path}: element 0 must not exceed element 1, got {echo(_plain(value))}")
    if check == "nonzero" and float(np.linalg.norm(value)) < 1e-12:
        raise ScenarioError(f"{path}: must have non-zero length")


def _check_bounds(value: Any, bounds: Bounds | None, unit: str, path: str) -> None:
    if bounds is None:
        return
    if isinstance(value, tuple):
        per_element = isinstance(bounds[0], tuple)
        if per_element:
            unit = ""  # the unit string then lists the elements' units
        for i, v in enumerate(value):
            _check_bounds(v, bounds[i] if per_element else bounds, unit, f"{path}[{i}]")
        return
    lo, hi = bounds
    if not lo <= value <= hi:  # ints compare exactly (seeds near 2**63 are not floats)
        shown_unit = f" {unit}" if unit and unit != "1" else ""
        raise ScenarioError(f"{path}: must be in [{_number(lo)}, {_number(hi)}]{shown_unit}, got {echo(value)}")


def _number(x: float) -> str:
    """A bound as written in messages and docs: 0.01, 1000, 1e6, 1e-5; integers exactly."""
    return str(x) if isinstance(x, int) else f"{x:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def _validate_cross(sc: Scenario) -> None:
    """Checks that involve more than one field."""
    for i, cam in enumerate(sc.cameras):
        p = f"camera[{i}]"
        if cam.rotation_deg is None and cam.look_at is None:
            raise ScenarioError(f"{p}: give look_at or rotation_deg")
        if cam.rotation_deg is None and np.allclose(cam.look_at, cam.position):
            raise ScenarioError(f"{p}.look_at: equals position; the optical axis is undefined")
        try:
            cam.R_KC  # noqa: B018  (the same test the camera model applies)
        except ValueError:
            raise ScenarioError(f"{p}.look_at: straight above or below position; the image roll is undefined") from None
    n = np.asarray(sc.target.normal, dtype=float)
    if np.linalg.norm(n[:2]) < 1e-9 * max(1.0, float(np.linalg.norm(n))):
        raise ScenarioError("target.normal: must not be vertical (the horizontal tangent is undefined)")
    ratio = 1.0 / (sc.motors.servo_rate_hz * sc.run.dt)
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            f"run.dt: the servo period 1/motors.servo_rate_hz must be a whole multiple of dt, got ratio {ratio:g}"
        )
    steps = sc.vision.latency_s / sc.run.dt
    if abs(steps - round(steps)) > 1e-6:
        raise ScenarioError(f"vision.latency_s: must be a whole multiple of run.dt = {sc.run.dt} s, got {sc.vision.latency_s}")
    if sc.run.dt >= 1.0 / sc.vision.rate_hz:
        raise ScenarioError(f"vision.rate_hz: the frame period must exceed run.dt = {sc.run.dt} s")
    if sc.run.dt >= 1.0 / sc.control.rate_hz + 1e-15:
        raise ScenarioError(f"run.dt: must be smaller than the control period 1/control.rate_hz = {1 / sc.control.rate_hz} s")
    f = sc.faults
    if f.camera_bump_deg != 0.0 and f.camera_bump_camera >= len(sc.cameras):
        raise ScenarioError(f"faults.camera_bump_camera: no camera {f.camera_bump_camera}; there are {len(sc.cameras)}")
    if f.camera_bump_deg != 0.0 and sc.vision.mode == "rendered" and sc.plant.engine == "mujoco":
        raise ScenarioError("faults.camera_bump_deg: not modelled for MuJoCo's rendered frames (its cameras are in "
                            "the model); use vision.mode = 'ideal' or plant.engine = 'builtin'")
    if sc.plant.slips and sc.plant.engine == "mujoco":
        which = "plant.slip_mu" if sc.plant.slip_mu > 0.0 else "plant.slip_burst_fraction"
        raise ScenarioError(f"{which}: the built-in plant's traction model; MuJoCo's wheels slip by plant.friction")
    if sc.plant.terrain_amplitude_m > 0.0 and sc.plant.slip_burst_fraction > 0.0:
        raise ScenarioError("plant.slip_burst_fraction: soft ground on uneven ground is not supported: its creep has no "
                            "static friction, so a standing cart creeps down the slopes (1 cm/s on 5 %), which the "
                            "controller does not notice (docs/dynamics.md §2.6); slip_mu alone combines with terrain")
    clearance = start_clearance_m(sc)
    if clearance <= 0.0:
        where = "start.pose" if sc.start.pose is not None else "start.distance"
        every = ", for some start its ranges allow" if any(p.startswith(("start.", "target.")) for p, _, _ in sc.ranges) else ""
        raise ScenarioError(
            f"{where}: the cart's outline (platform.outline) starts {-clearance:.3g} m beyond the target's surface{every}; "
            "start farther from B"
        )


def start_clearance_m(sc: Scenario) -> float:
    """Least distance (m) of the outline's corners in front of the target surface, over every start ``sc`` allows.

    The surface is the vertical plane through B across the horizontal part of the target normal; the
    corners are ``[platform] outline``'s. For a relative start with ranges (a sweep template), the
    minimum is over the whole box of distance × bearing × heading, computed exactly; for an absolute
    start, over the ranges of its x, y, φ and of B's x, y (a range on the normal is checked per draw);
    <= 0 means that some start has a corner on or beyond the surface.
    """
    x_rear, x_front, half_w = sc.platform.outline
    corners = np.array([[x, y] for x in (x_rear, x_front) for y in (-half_w, half_w)])
    n = np.asarray(sc.target.normal, dtype=float)[:2]
    n = n / np.linalg.norm(n)
    span = {path: (lo, hi) for path, lo, hi in sc.ranges}
    if sc.start.pose is not None:
        # A corner's normal coordinate is linear in the start's and B's x, y (least at an end of each range) and
        # a sinusoid in φ: cos φ·(cx n0 + cy n1) + sin φ·(cx n1 − cy n0), least in closed form over φ's range.
        ends = [span.get(f"start.pose[{i}]", (sc.start.pose[i],) * 2) for i in range(2)]
        ends += [span.get(f"target.position[{i}]", (sc.target.position[i],) * 2) for i in range(2)]
        phi0, phi1 = np.radians(span.get("start.pose[2]", (sc.start.pose[2],) * 2))
        offset = min((x - bx) * n[0] + (y - by) * n[1] for x in ends[0] for y in ends[1] for bx in ends[2] for by in ends[3])
        return offset + min(_min_sinusoid(cx * n[0] + cy * n[1], cx * n[1] - cy * n[0], phi0, phi1) for cx, cy in corners)
    d0, d1 = span.get("start.distance", (sc.start.distance,) * 2)
    b0, b1 = np.radians(span.get("start.bearing_deg", (sc.start.bearing_deg,) * 2))
    h0, h1 = np.radians(span.get("start.heading_deg", (sc.start.heading_deg,) * 2))
    return min(_least_clearance(d, b0, b1, h0, h1, cx, cy) for d in (d0, d1) for cx, cy in corners)


def _least_clearance(d: float, b0: float, b1: float, h0: float, h1: float, cx: float, cy: float) -> float:
    """min over bearing β in [b0, b1] and heading h in [h0, h1] of the normal coordinate of corner (cx, cy) in K.

    With the cart at distance d and bearing β from B, facing B turned by h, the corner lies at
    d·cos β + g(β + h) along n, with g(θ) = −cx·cos θ + cy·sin θ = ρ·cos(θ − α).
    Over h the minimum of g is −ρ where θ − α = π lies within [β + h0, β + h1], else at an end;
    each case is a sinusoid in β, minimised over an interval in closed form.
    """
    candidates = []
    for h in (h0, h1):  # g at an end of the heading range: (d + g-terms) · cos β + (…) · sin β
        a = d - cx * math.cos(h) + cy * math.sin(h)
        b = cx * math.sin(h) + cy * math.cos(h)
        candidates.append(_min_sinusoid(a, b, b0, b1))
    rho, alpha = math.hypot(cx, cy), math.atan2(cy, -cx)
    for k in range(-3, 4):  # β where θ = β + h can reach α + π (mod 2π): d·cos β − ρ there
        lo, hi = max(b0, alpha + math.pi - h1 + 2 * math.pi * k), min(b1, alpha + math.pi - h0 + 2 * math.pi * k)
        if lo <= hi:
            candidates.append(_min_sinusoid(d, 0.0, lo, hi) - rho)
    return min(candidates)


def _min_sinusoid(a: float, b: float, lo: float, hi: float) -> float:
    """min of a·cos β + b·sin β over β in [lo, hi] (an interval no longer than 2π)."""
    amplitude = math.hypot(a, b)
    trough = math.atan2(b, a) + math.pi  # where the sinusoid is −amplitude
    if math.ceil((lo - trough) / (2 * math.pi)) <= math.floor((hi - trough) / (2 * math.pi)):
        return -amplitude
    return min(a * math.cos(lo) + b * math.sin(lo), a * math.cos(hi) + b * math.sin(hi))


def with_overrides(sc: Scenario, **tables: dict[str, Any]) -> Scenario:
    """A copy of ``sc`` with some fields of some tables replaced, validated like a file."""
    data = sc.to_dict()
    for table, vals in tables.items():
        data.setdefault(table, {}).update(vals)
    return scenario_from_dict(data)


def draw_trial(template: Scenario, rng: np.random.Generator) -> Scenario:
    """Resolve every declared range of ``template`` by a draw from ``rng``, in declaration order, and check the
    result across fields (ScenarioError if the draw breaks a check).

    A float is uniform in [lo, hi], an integer uniform over lo … hi; ``ON_DT_GRID`` fields are then rounded to
    a whole number of ``run.dt``; camera[0]'s draws are mirrored onto camera[1] (``mirrors_cameras``) without a
    draw of their own. So a template's existing ranges draw the same values whatever ranges follow them.
    """
    sc = template
    for path, lo, hi in template.ranges:
        if isinstance(lo, int) and isinstance(hi, int):
            value: float | int = int(rng.integers(lo, hi, endpoint=True))
        else:
            value = float(rng.uniform(lo, hi))
        if path in ON_DT_GRID:
            value = _on_dt_grid(value, sc.run.dt)
        sc = _mirror_draw(_set_number(sc, path, value), path, value)
    sc = replace(sc, ranges=())
    _validate_cross(sc)
    return sc


# ---------------------------------------------------------------- docs


def reference_markdown() -> str:
    """The scenario field reference (docs/scenario.md), generated from the dataclass metadata."""
    lines = []
    for name, cls in TABLES.items():
        header = "[[camera]]" if name == "camera" else f"[{name}]"
        lines += [f"#### `{header}`", "", inspect.cleandoc(cls.__doc__ or ""), ""]
        lines += ["| field | unit | default | range | meaning |", "|---|---|---|---|---|"]
        for f in fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            d = "—" if default is None else f"`{_toml_text(_plain(default))}`".replace("|", "\\|")
            numeric = f.metadata["bounds"] is not None
            extra = " *(not sweepable)*" if numeric and not f.metadata["sweepable"] else ""
            lines.append(
                f"| `{f.name}` | {f.metadata['unit'] or '—'} | {d} | {_bounds_text(f.metadata['bounds'])} | "
                f"{f.metadata['doc']}{extra} |"
            )
        lines.append("")
    return "\n".join(lines)


def _toml_text(v: Any) -> Any:
    """A default as the reference shows it: booleans as TOML writes them, everything else as is."""
    return str(v).lower() if isinstance(v, bool) else v


def _bounds_text(bounds: Bounds | None) -> str:
    """``[lo, hi]`` (each element, for an array), or one range per element joined by ×; — for non-numbers."""
    if bounds is None:
        return "—"
    if isinstance(bounds[0], tuple):
        return " × ".join(f"[{_number(lo)}, {_number(hi)}]" for lo, hi in bounds)
    lo, hi = bounds
    return f"[{_number(lo)}, {'2⁶³ − 1' if hi == SEED_MAX else _number(hi)}]"
