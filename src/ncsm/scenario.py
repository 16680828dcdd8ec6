"""Scenario files: TOML → frozen, validated dataclasses (DESIGN.md §3).

Every field carries its unit, its meaning and its check in the dataclass
metadata; the loader, the validator and the README's field reference all read
that one place (``reference_markdown`` renders it). The empty file is the
default scenario. Truth lives here (``platform``, ``motors``, ``arm``,
``cameras``, ``target``); what the controller believes is built from it and
``[model]`` by ``ncsm.belief.make_belief`` and never shares an object with it.

Ranges: in a sweep, the fields marked *sweepable* may be ``[lo, hi]``. The
loaded scenario then holds the range midpoint in the field and the range in
``Scenario.ranges``; ``draw_trial`` replaces each by a uniform draw.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ncsm.errors import ScenarioError
from ncsm.geometry import look_at_rotation, target_frame, yaw_pitch_roll_rotation

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


def fld(default: Any, unit: str, doc: str, check: str | None = None, sweepable: bool = False) -> Any:
    """A dataclass field with the metadata the loader, validator and docs read.

    check: None, "positive", "nonnegative", "probability", "ordered" (lo < hi),
    "nonzero" (vector of non-zero length).
    """
    kw = {"default_factory": lambda: default} if isinstance(default, (list, dict)) else {"default": default}
    return field(metadata={"unit": unit, "doc": doc, "check": check, "sweepable": sweepable}, **kw)


@dataclass(frozen=True)
class Platform:
    """The true cart (paper §4, Fig. 1)."""

    wheel_radius: float = fld(0.075, "m", "radius r of the driven wheels", "positive")
    track: float = fld(0.40, "m", "distance b between the driven wheels", "positive")
    mass: float = fld(20.0, "kg", "total mass m of the cart, arm and wheels", "positive")
    yaw_inertia: float = fld(0.8, "kg·m²", "moment of inertia J of the cart about the vertical axis through K", "positive")
    wheel_inertia: float = fld(0.01, "kg·m²", "moment of inertia I1 of each wheel about its axle", "positive")
    wheel_yaw_inertia: float = fld(0.005, "kg·m²", "moment of inertia I2 of each wheel about the vertical axis", "positive")
    wheel_damping: float = fld(0.02, "N·m·s/rad", "viscous rolling/bearing friction at each wheel", "nonnegative")
    outline: Vec3 = fld((-0.55, 0.15, 0.25), "m", "body outline for plots: [x_rear, x_front, half_width] in K")


@dataclass(frozen=True)
class Motors:
    """The true DC motors and their drive electronics (one per wheel, same type on the arm)."""

    resistance: float = fld(1.0, "Ω", "armature resistance R", "positive")
    inductance: float = fld(0.5e-3, "H", "armature inductance L", "positive")
    torque_constant: float = fld(0.05, "N·m/A", "motor constant Km (torque per amp = back-EMF per rad/s)", "positive")
    rotor_inertia: float = fld(1e-5, "kg·m²", "rotor inertia, reflected through the gear as N²·J_rotor", "nonnegative")
    gear_ratio: float = fld(20.0, "1", "wheel gear ratio N (motor turns per wheel turn)", "positive")
    voltage_limit: float = fld(24.0, "V", "supply voltage; commands saturate at ±this", "positive")
    servo_rate_hz: float = fld(
        1000.0, "Hz", "rate of the drives' wheel-rate and joint loops (voltage held between updates)", "positive"
    )
    rate_kp: float = fld(2.0, "V·s/rad", "wheel-rate PI loop: proportional gain", "nonnegative")
    rate_ki: float = fld(40.0, "V/rad", "wheel-rate PI loop: integral gain", "nonnegative")


@dataclass(frozen=True)
class Arm:
    """The true 1-DOF arm swinging in the cart's mid-plane (θ3 = 0 horizontal forward, + raises the tip)."""

    pivot: Vec3 = fld((0.30, 0.0, 0.30), "m", "joint axis point in K (axis along y_K)")
    length: float = fld(0.50, "m", "pivot-to-tip distance", "positive")
    limits_deg: Vec2 = fld((-20.0, 50.0), "deg", "joint range [min, max] of θ3", "ordered")
    cues: tuple[Vec3, ...] = fld(
        ((0.36, 0.0, 0.02), (0.43, 0.0, -0.02), (0.49, 0.0, 0.02)),
        "m",
        "visual cue centres in the link frame: [along the link, lateral (y_K), perpendicular in the plane]",
    )
    mass: float = fld(1.0, "kg", "link mass (uniform rod)", "positive")
    gear_ratio: float = fld(100.0, "1", "arm gear ratio (same motor type as [motors])", "positive")
    kp: float = fld(1000.0, "V/rad", "joint position loop: proportional gain", "nonnegative")
    ki: float = fld(5000.0, "V/(rad·s)", "joint position loop: integral gain", "nonnegative")
    kd: float = fld(20.0, "V·s/rad", "joint position loop: derivative gain (on the rate error)", "nonnegative")


@dataclass(frozen=True)
class Camera:
    """One true on-board camera (pinhole, paper eq. 1–2, plus radial distortion)."""

    name: str = fld("cam", "", "label used in plots and records")
    position: Vec3 = fld((-0.35, 0.25, 0.90), "m", "optical centre in K")
    look_at: Vec3 | None = fld((1.60, 0.0, 0.40), "m", "point in K on the optical axis (image x kept horizontal)")
    rotation_deg: Vec3 | None = fld(None, "deg", "instead of look_at: [yaw, pitch_down, roll] from a camera looking along +x_K")
    focal_px: float = fld(1000.0, "px", "focal length f", "positive")
    resolution: tuple[int, int] = fld((1280, 960), "px", "image [width, height]", "positive")
    principal_px: Vec2 = fld((639.5, 479.5), "px", "principal point [u, v] (pixel-centre coordinates)")
    distortion: Vec2 = fld((0.0, 0.0), "1", "radial distortion [k1, k2] on normalised coordinates")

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

    rate_hz: float = fld(30.0, "Hz", "frame rate: samples are taken at t = k / rate_hz", "positive")
    latency_s: float = fld(
        0.1, "s", "image-processing time: a sample taken at t_i is delivered at t_i + latency_s", "nonnegative"
    )
    noise_px: float = fld(0.1, "px", "standard deviation of each detected centroid coordinate", "nonnegative")
    dropout: float = fld(0.0, "1", "probability that one feature is missed in one frame", "probability")
    mode: Literal["ideal", "rendered"] = fld(
        "ideal", "", "'ideal': exact projection + noise_px; 'rendered': draw 8-bit frames and detect the blobs (OpenCV)"
    )
    cue_radius: float = fld(0.008, "m", "radius of each (spherical) visual cue on the arm", "positive")
    target_radius: float = fld(0.012, "m", "outer radius of the target marker (a ring on the surface, centred on B)", "positive")
    blur_px: float = fld(0.8, "px", "rendered mode: standard deviation of the Gaussian optical blur", "nonnegative")
    pixel_noise: float = fld(2.0, "grey levels", "rendered mode: standard deviation of the sensor noise (8-bit)", "nonnegative")


@dataclass(frozen=True)
class PlantConfig:
    """Which physics simulates the truth."""

    engine: Literal["builtin", "mujoco"] = fld(
        "builtin", "", "'builtin': ncsm's exact-discretisation plant; 'mujoco': the MuJoCo model generated from the scenario"
    )
    friction: float = fld(1.0, "1", "mujoco: wheel–ground sliding friction coefficient (so slip is physical)", "positive")


@dataclass(frozen=True)
class Target:
    """The target point B on a surface in the world."""

    position: Vec3 = fld((0.0, 0.0, 0.42), "m", "B in W")
    normal: Vec3 = fld(
        (-1.0, 0.0, 0.0), "1", "outward surface normal at B in W (toward the robot); must not be vertical", "nonzero"
    )
    height: float | None = fld(None, "m", "if set, overrides position's z (B's height above the ground)", sweepable=True)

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
    """Where the cart starts: an absolute ``pose`` or a pose relative to the target."""

    pose: Vec3 | None = fld(None, "m, m, deg", "absolute start [x, y, phi_deg] in W; overrides the relative fields")
    distance: float = fld(3.5, "m", "from B's ground point to K's origin", "positive", sweepable=True)
    bearing_deg: float = fld(10.0, "deg", "where the cart stands, measured from the target normal about z", sweepable=True)
    heading_deg: float = fld(5.0, "deg", "cart heading relative to the line from the cart to B", sweepable=True)


@dataclass(frozen=True)
class Model:
    """What the controller believes: errors applied to the truth to make the nominal model."""

    arm_length_error: float = fld(0.01, "1", "nominal arm length = true × (1 + this)")
    pivot_error: Vec3 = fld((0.005, 0.0, 0.0), "m", "nominal pivot = true + this")
    wheel_radius_error: float = fld(0.0, "1", "nominal wheel radius = true × (1 + this)")
    track_error: float = fld(0.0, "1", "nominal track = true × (1 + this)")
    focal_error: float = fld(0.05, "1", "nominal f = true × (1 ± this), sign drawn from the seed", "nonnegative")
    camera_position_error: float = fld(0.01, "m", "each nominal camera displaced by components uniform in ±this", "nonnegative")
    camera_rotation_error_deg: float = fld(
        1.0, "deg", "each nominal camera rotated about each axis by uniform ±this", "nonnegative"
    )


@dataclass(frozen=True)
class Control:
    """Controller selection, rates, gains and tolerances (the maneuver of paper §3–4)."""

    base: Literal["servo-trace", "servo-horizontal", "arc", "open-loop"] = fld(
        "servo-trace", "", "base strategy: the paper's three, or 'open-loop' (a scripted drive that does not aim)"
    )
    arm: Literal["csm"] = fld("csm", "", "arm strategy: pure CSM (estimate C, solve θ3, upgrade the plan on-line)")
    rate_hz: float = fld(100.0, "Hz", "control update rate (commands are held between updates)", "positive")
    speed: float = fld(0.3, "m/s", "cruise speed of the cart", "positive")
    yaw_rate: float = fld(0.5, "rad/s", "largest commanded yaw rate of the cart", "positive")
    reduction: Literal["normal", "pinv"] = fld(
        "normal", "", "servo-trace: reduce the 4×2 Jacobian by projection on the trace normals (2×2) or by its pseudo-inverse"
    )
    focal: Literal["estimate", "nominal"] = fld(
        "estimate", "", "flattening's focal length: estimated from the sweep's perspective, or the nominal f0 as is"
    )
    gain: float = fld(0.8, "1/s", "base servo gain: error decays as exp(−gain·t) until the speed limits bind", "positive")
    sweep_s: float = fld(4.0, "s", "duration of the pre-planned arm sweep (the 'sufficiently rich' motion)", "positive")
    arm_rate: float = fld(0.5, "rad/s", "peak arm rate of the engagement trajectory", "positive")
    fine_px: float = fld(4.0, "px", "below this camera-space error the base switches to look-then-move steps", "positive")
    tolerance_px: float = fld(
        0.03, "px", "base motion ends when the camera-space error is below this in every camera", "positive"
    )
    average_frames: int = fld(10, "", "fewest frames of B averaged while standing, for a look-then-move step", "positive")
    precision_px: float = fld(
        0.012,
        "px",
        "near the goal, average until the standard error of B's image (from the frames' own scatter) is below this",
        "positive",
    )
    max_average_frames: int = fld(90, "", "most frames averaged for one look", "positive")
    probe_px: float = fld(
        1.0, "px", "below this error the arm probes the terminal region once (samples near θ3*) before the last steps", "positive"
    )
    probe_deg: Vec2 = fld(
        (6.0, 1.5),
        "deg",
        "probe sweep from θ3* + side·first to θ3* + side·second (side away from θ3 = 0, so the tip stays off the surface)",
        "positive",
    )
    max_fine_steps: int = fld(12, "", "look-then-move steps allowed before the base gives up ('aborted')", "positive")
    terminal_width_deg: float = fld(8.0, "deg", "width of the joint-space weighting around the terminal θ3", "positive")
    engage_tolerance_deg: float = fld(0.002, "deg", "engaged when θ3 and its latest re-solved goal agree within this", "positive")
    lost_frames: int = fld(30, "", "consecutive frames without B in some camera before 'lost-target'", "positive")


@dataclass(frozen=True)
class Run:
    """Integration and run settings."""

    dt: float = fld(0.001, "s", "physics step (the motor electrical dynamics are discretised exactly)", "positive")
    duration_s: float = fld(60.0, "s", "simulated time limit", "positive")
    seed: int = fld(0, "", "seed of every random draw of the run (model errors, noise, dropout)", "nonnegative")


TABLES: dict[str, type] = {
    "platform": Platform,
    "motors": Motors,
    "arm": Arm,
    "camera": Camera,
    "vision": Vision,
    "plant": PlantConfig,
    "target": Target,
    "start": Start,
    "model": Model,
    "control": Control,
    "run": Run,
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
    target: Target = field(default_factory=Target)
    start: Start = field(default_factory=Start)
    model: Model = field(default_factory=Model)
    control: Control = field(default_factory=Control)
    run: Run = field(default_factory=Run)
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
            table, key = path.split(".")
            out[table][key] = [lo, hi]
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
    """Read and validate a scenario file. Raises ScenarioError with the field path."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: file not found") from None
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read ({e.strerror})") from None
    return parse_scenario(text, source=str(p), allow_ranges=allow_ranges)


def parse_scenario(text: str, source: str = "<string>", allow_ranges: bool = False) -> Scenario:
    """Parse TOML text into a validated Scenario."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: TOML syntax error: {e}") from None
    return scenario_from_dict(data, allow_ranges=allow_ranges)


def scenario_from_dict(data: dict[str, Any], allow_ranges: bool = False) -> Scenario:
    """Build a validated Scenario from nested plain data (as read from TOML or a record)."""
    ranges: list[tuple[str, float, float]] = []
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in TABLES:
            raise ScenarioError(f"[{key}]: unknown table (known: {', '.join(TABLES)})")
        cls = TABLES[key]
        if key == "camera":
            if not isinstance(value, list):
                raise ScenarioError("[camera]: must be an array of tables, written [[camera]]")
            cams = tuple(_build(cls, v, f"camera[{i}]", allow_ranges, ranges) for i, v in enumerate(value))
            if len(cams) < 2:
                raise ScenarioError(f"[[camera]]: at least two cameras are required, got {len(cams)}")
            kwargs["cameras"] = cams
        else:
            if not isinstance(value, dict):
                raise ScenarioError(f"[{key}]: must be a table")
            kwargs[key] = _build(cls, value, key, allow_ranges, ranges)
    sc = Scenario(**kwargs, ranges=tuple(ranges))
    _validate_cross(sc)
    return sc


def _build(cls: type, table: dict[str, Any], path: str, allow_ranges: bool, ranges: list) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"[{path}]: must be a table")
    known = {f.name: f for f in fields(cls)}
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for key, raw in table.items():
        if key not in known:
            raise ScenarioError(f"{path}.{key}: unknown key (known: {', '.join(known)})")
        f = known[key]
        fpath = f"{path}.{key}"
        if f.metadata["sweepable"] and isinstance(raw, list):
            if not allow_ranges:
                raise ScenarioError(f"{fpath}: a range [lo, hi] is only allowed in `ncsm sweep`; give a number")
            lo, hi = _convert(raw, tuple[float, float], fpath)
            if not lo <= hi:
                raise ScenarioError(f"{fpath}: range [{lo}, {hi}] has min > max")
            for end in (lo, hi):  # both ends must be valid values, not just the midpoint
                _check(end, f.metadata["check"], fpath)
            ranges.append((fpath, lo, hi))
            value = 0.5 * (lo + hi)
        else:
            value = _convert(raw, hints[key], fpath)
        _check(value, f.metadata["check"], fpath)
        values[key] = value
    return cls(**values)


def _convert(raw: Any, tp: Any, path: str) -> Any:
    """Convert TOML data to the annotated type, or raise ScenarioError naming ``path``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return _convert(raw, inner[0], path)
    if origin is Literal:
        if raw not in args:
            raise ScenarioError(f"{path}: must be one of {', '.join(map(repr, args))}, got {raw!r}")
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {type(raw).__name__} {raw!r}")
        if not math.isfinite(raw):
            raise ScenarioError(f"{path}: must be finite, got {raw!r}")
        return float(raw)
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ScenarioError(f"{path}: expected an integer, got {type(raw).__name__} {raw!r}")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise ScenarioError(f"{path}: expected a string, got {type(raw).__name__} {raw!r}")
        return raw
    if origin is tuple:
        if not isinstance(raw, list):
            raise ScenarioError(f"{path}: expected an array, got {type(raw).__name__} {raw!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            if not raw:
                raise ScenarioError(f"{path}: must not be empty")
            return tuple(_convert(x, args[0], f"{path}[{i}]") for i, x in enumerate(raw))
        if len(raw) != len(args):
            raise ScenarioError(f"{path}: expected {len(args)} elements, got {len(raw)}")
        return tuple(_convert(x, a, f"{path}[{i}]") for i, (x, a) in enumerate(zip(raw, args, strict=True)))
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # a bug in this module, not bad input


def _check(value: Any, check: str | None, path: str) -> None:
    if check is None or value is None:
        return
    flat = np.ravel(np.asarray(value, dtype=float)) if check != "nonzero" else None
    if check == "positive" and np.any(flat <= 0):
        raise ScenarioError(f"{path}: must be > 0, got {_plain(value)}")
    if check == "nonnegative" and np.any(flat < 0):
        raise ScenarioError(f"{path}: must be >= 0, got {_plain(value)}")
    if check == "probability" and not (0.0 <= value <= 1.0):
        raise ScenarioError(f"{path}: must be in [0, 1], got {value}")
    if check == "ordered" and not value[0] < value[1]:
        raise ScenarioError(f"{path}: limits must be in increasing order [min, max], got {_plain(value)}")
    if check == "nonzero" and float(np.linalg.norm(value)) < 1e-12:
        raise ScenarioError(f"{path}: must have non-zero length")


def _validate_cross(sc: Scenario) -> None:
    """Checks that involve more than one field."""
    for i, cam in enumerate(sc.cameras):
        p = f"camera[{i}]"
        if cam.rotation_deg is None and cam.look_at is None:
            raise ScenarioError(f"{p}: give look_at or rotation_deg")
        if cam.rotation_deg is None and np.allclose(cam.look_at, cam.position):
            raise ScenarioError(f"{p}.look_at: equals position; the optical axis is undefined")
        if cam.rotation_deg is None:
            d = np.subtract(cam.look_at, cam.position)
            if np.linalg.norm(d[:2]) < 1e-9:
                raise ScenarioError(f"{p}.look_at: straight above or below position; the image roll is undefined")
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


def with_overrides(sc: Scenario, **tables: dict[str, Any]) -> Scenario:
    """A copy of ``sc`` with some fields of some tables replaced, validated like a file."""
    data = sc.to_dict()
    for table, vals in tables.items():
        data.setdefault(table, {}).update(vals)
    return scenario_from_dict(data)


def draw_trial(template: Scenario, rng: np.random.Generator) -> Scenario:
    """Resolve every declared range of ``template`` by a uniform draw from ``rng``."""
    sc = template
    for path, lo, hi in template.ranges:
        table, key = path.split(".")
        value = float(rng.uniform(lo, hi))
        sc = replace(sc, **{table: replace(getattr(sc, table), **{key: value})})
    return replace(sc, ranges=())


# ---------------------------------------------------------------- docs


def reference_markdown() -> str:
    """The README's scenario field reference, generated from the dataclass metadata."""
    lines = []
    for name, cls in TABLES.items():
        header = "[[camera]]" if name == "camera" else f"[{name}]"
        lines += [f"#### `{header}`", "", (cls.__doc__ or "").strip(), ""]
        lines += ["| field | unit | default | meaning |", "|---|---|---|---|"]
        for f in fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            d = "—" if default is None else f"`{_plain(default)}`".replace("|", "\\|")
            extra = " *(sweepable: `[lo, hi]`)*" if f.metadata["sweepable"] else ""
            lines.append(f"| `{f.name}` | {f.metadata['unit'] or '—'} | {d} | {f.metadata['doc']}{extra} |")
        lines.append("")
    return "\n".join(lines)
