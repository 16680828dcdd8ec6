"""MJCF (MuJoCo's XML model) of the true robot and its world, generated from a scenario.

Frames: the cart body's frame *is* K (origin on the ground under the driven-axle
midpoint, x forward, y left, z up), so the free joint carries K's pose in W. The
arm body's frame is the link frame L of ``ncsm.kinematics`` (origin at the pivot;
x along the link, y = y_K, z perpendicular in the mid-plane, up at θ3 = 0) and its
hinge axis is −y_K, so positive θ3 raises the tip and the cues sit at their
``arm.cues`` coordinates. Units: SI, angles in radians (``compiler angle``).

Mass layout (``mass_layout``): the total mass m and the yaw inertia J about K's
vertical (arm horizontal, θ3 = 0) match ``[platform]``; each wheel spins with I1
and yaws with I2 about its own centre; the rotors are the joints' ``armature``
N² J_rotor. Unlike the built-in plant's, the centre of mass is not on the axle:
it lies ``CASTER_LOAD_FRACTION`` of the way from the axle to the casters, which
carry that share of the weight (docs/mujoco.md §2).

Scene: a ground plane; the cart: a chassis box between the wheels, two driven
wheels of radius r at y = ±b/2 on the axle through K's origin (drawn as
cylinders, touching the ground as spheres: one contact point under each wheel
centre), two frictionless spherical casters behind, a frictionless anti-tip skid
in front ``SKID_CLEARANCE`` above the ground, a camera mast; the arm, a rod about
y_K through ``arm.pivot`` with hinge range ``limits_deg``, carrying white
emissive spheres of radius ``vision.cue_radius`` at the cues; a wall whose face
passes through B with outward normal ``target.normal``, carrying the target
marker centred on B: a black disc of radius ``vision.target_radius`` with a
white emissive disc of ``MARKER_CENTRE_FRACTION`` of that radius on it (a dark
ring around a bright centre); one camera per ``[[camera]]``, an ideal pinhole
with the scenario's focal length and principal point. Contacts: wheels (sliding
friction ``[plant] friction``), casters and skid (frictionless), chassis, wall; the
arm's axis against the wall (a capsule of ``TIP_CONTACT_RADIUS`` ending at the tip:
the wall stops a tip pushed into it). The arm's rod, cues, marker and mast are
otherwise visual only (no contact, no mass).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.errors import ScenarioError
from ncsm.geometry import UP, target_frame
from ncsm.plant.arm import STANDARD_GRAVITY
from ncsm.plant.terrain import Terrain, height_grid
from ncsm.scenario import Camera, Scenario

if TYPE_CHECKING:
    from ncsm.vision.scene import Scene

Array = NDArray[np.float64]

# Names the plant looks up in the compiled model.
CART = "cart"
WHEEL_JOINTS = ("wheel_left", "wheel_right")  # wheel 1 (left, +y_K), wheel 2 (right)
ARM_JOINT = "arm"
MOTORS = ("motor_left", "motor_right", "motor_arm")  # gear N·Km: ctrl is the armature current (A)
SUPPORTS = ("caster_left", "caster_right", "skid")

# What [platform] does not fix: the split of the mass and the shapes.
WHEEL_WIDTH = 0.03  # m
WHEEL_GAP = 0.01  # m between a wheel's inner face and the chassis
WHEEL_MASS_FRACTION = 0.05  # each wheel's mass / the total mass m
CASTER_RADIUS = 0.03  # m, casters and skid
CASTER_INSET = 0.08  # m from the rear edge of ``platform.outline`` to the casters' centres
CASTER_LOAD_FRACTION = 0.1  # share of the weight on the casters: puts the centre of mass behind the axle
SKID_CLEARANCE = 0.005  # m, gap under the front skid: it touches only when the cart pitches forward
SKID_TERRAIN_CLEARANCE = 4.0  # the skid's extra gap on uneven ground, in units of terrain_amplitude_m
CHASSIS_Z = (0.05, 0.20)  # m, bottom and top of the chassis box above the ground
ARM_RADIUS = 0.004  # m, drawn radius of the arm rod
TIP_CONTACT_RADIUS = 1e-4  # m, the arm's collision capsule about its axis, pivot to tip: it meets only the wall
ARM_CONTACT_BIT = 2  # contype of the arm's capsule; the wall's conaffinity has it (nothing else does)
TIP_CONTACT = "arm_contact"  # the capsule's geom name; also its touch sensor's and that sensor's site
MAST_RADIUS = 0.015  # m
MAST_DROP = 0.05  # m, the crossbar's height below the lowest camera
HOUSING_HALF_SIZE = 0.02  # m, camera housings: cubes behind the optical centres
WALL_HALF_SIZE = (2.5, 2.0, 0.05)  # m, half extents along t1 (horizontal), t2, n (thickness)
MARKER_CENTRE_FRACTION = 0.5  # radius of the marker's white centre / vision.target_radius
MARKER_RELIEF = 5e-4  # m, the marker's layers and the drawn wall step back from B's plane by this much each
TEXTURE_SETBACK = 1e-3  # m, realistic scene: the drawn wall box behind its textured face (no depth fighting)
PIXEL_PITCH = 1e-6  # m, nominal sensor pixel (MuJoCo's intrinsics need a sensor size; only focal_px matters)
HFIELD_POINTS_PER_WAVELENGTH = 40  # uneven ground: height-field samples per ``terrain_wavelength_m`` (2.5 cm at 1 m)
HFIELD_MAX_POINTS = 801  # per side; a larger area gets a coarser grid
HFIELD_MARGIN_M = 3.0  # m the height field extends beyond the start and B
HFIELD_BASE_M = 0.1  # m of solid below the field's lowest point (MuJoCo's hfield base)
CONTACT_TIME_CONSTANT = 0.002  # s, stiffness of the wheel, support and joint-limit constraints (MuJoCo solref)
IMPRATIO = 10.0  # MuJoCo's friction-to-normal impedance ratio: > 1 makes friction harder (less creep)
HEADLIGHT_DIFFUSE = 0.25  # realistic scene: the headlight's diffuse part (its ambient is the scene's)
WALL_TEXTURE, FLOOR_TEXTURE = "wall.png", "floor.png"  # realistic scene: names of scene_assets' files
FLOOR_TILE_M = 4.0  # m, period of the realistic scene's floor texture
OFFSCREEN_SAMPLES = 4  # multisample anti-aliasing of the offscreen frames
HIDDEN_GROUP = 3  # MuJoCo geom group not drawn by default (the wall's contact box)
LINK_GROUP = 2  # MuJoCo geom group of the drawn arm link, so that frames can be rendered without it

# Colours (RGBA) as the cameras see them; cues and the marker centre are emissive white.
GROUND_RGBA = (0.30, 0.30, 0.30, 1.0)
WALL_RGBA = (0.70, 0.70, 0.68, 1.0)
BODY_RGBA = (0.20, 0.25, 0.45, 1.0)
DARK_RGBA = (0.08, 0.08, 0.08, 1.0)
GREY_RGBA = (0.45, 0.45, 0.45, 1.0)
BLACK_RGBA = (0.0, 0.0, 0.0, 1.0)
WHITE_RGBA = (1.0, 1.0, 1.0, 1.0)


def camera_name(index: int) -> str:
    """Name of the MuJoCo camera of ``scenario.cameras[index]`` (scenario names need not be unique)."""
    return f"camera{index}"


@dataclass(frozen=True)
class MassLayout:
    """How the MuJoCo model splits [platform]'s m and J. Positions in K (m), masses kg, inertias kg·m².

    body_inertia is the chassis' isotropic central inertia; com the whole
    robot's centre of mass at θ3 = 0; supports (3, 3) the centres of the left and
    right casters and of the front skid.
    """

    wheel_mass: float
    body_mass: float
    body_com: Array
    body_inertia: float
    com: Array
    supports: Array


def chassis_half_width(scenario: Scenario) -> float:
    """Half width (m) of the chassis box: inside the wheels and inside ``platform.outline``."""
    p = scenario.platform
    return min(p.outline[2], 0.5 * p.track - 0.5 * WHEEL_WIDTH - WHEEL_GAP)


def mass_layout(scenario: Scenario) -> MassLayout:
    """Split m and J over chassis, wheels and arm; raise ScenarioError (naming the field) if they cannot match."""
    p, a = scenario.platform, scenario.arm
    half_w = chassis_half_width(scenario)
    x_c = p.outline[0] + CASTER_INSET
    if x_c >= 0.0 or p.outline[1] <= CASTER_RADIUS or half_w <= CASTER_RADIUS:
        raise ScenarioError(
            f"platform.outline: the MuJoCo model needs the rear edge more than {CASTER_INSET} m behind the axle, the front "
            f"edge more than {CASTER_RADIUS} m ahead of it and a chassis wider than its casters; got {list(p.outline)} "
            f"with track {p.track}"
        )
    if 2.0 * p.wheel_yaw_inertia < p.wheel_inertia:
        raise ScenarioError(
            f"platform.wheel_yaw_inertia: a rigid wheel needs I2 >= I1/2 = {0.5 * p.wheel_inertia}, got {p.wheel_yaw_inertia}"
        )
    wheel_mass = WHEEL_MASS_FRACTION * p.mass
    body_mass = p.mass - 2.0 * wheel_mass - a.mass
    if body_mass <= 0.0:
        raise ScenarioError(f"platform.mass: {p.mass} kg leaves nothing for the chassis after wheels and arm ({a.mass} kg)")
    arm_com = np.array(a.pivot) + np.array([0.5 * a.length, 0.0, 0.0])
    com_x = CASTER_LOAD_FRACTION * x_c
    body_com = np.array([(p.mass * com_x - a.mass * arm_com[0]) / body_mass, -a.mass * arm_com[1] / body_mass,
                         0.5 * (CHASSIS_Z[0] + CHASSIS_Z[1])])
    com_z = (body_mass * body_com[2] + 2.0 * wheel_mass * p.wheel_radius + a.mass * arm_com[2]) / p.mass
    arm_yaw = a.mass * (arm_com[0] ** 2 + arm_com[1] ** 2 + a.length**2 / 12.0)
    others = body_mass * (body_com[0] ** 2 + body_com[1] ** 2) + 2.0 * wheel_mass * (0.5 * p.track) ** 2 + arm_yaw
    body_inertia = float(p.yaw_inertia - others)
    if body_inertia <= 0.0:
        raise ScenarioError(
            f"platform.yaw_inertia: {p.yaw_inertia} kg·m² is less than the MuJoCo model's wheels, arm and offset chassis "
            f"already have about K ({others:.4g} kg·m²)"
        )
    y_c = half_w - CASTER_RADIUS
    # On uneven ground the skid stands higher: the ground under it rises ≈ A (k d)²/2 above the wheels' (≈ 2 cm
    # under a skid 0.3 m ahead on 1 cm over 1 m), and a skid that scrapes lifts the wheels off.
    skid = SKID_CLEARANCE + SKID_TERRAIN_CLEARANCE * scenario.plant.terrain_amplitude_m
    supports = np.array([[x_c, y_c, CASTER_RADIUS], [x_c, -y_c, CASTER_RADIUS],
                         [p.outline[1] - CASTER_RADIUS, 0.0, CASTER_RADIUS + skid]])
    return MassLayout(wheel_mass=wheel_mass, body_mass=body_mass, body_com=body_com, body_inertia=body_inertia,
                      com=np.array([com_x, 0.0, com_z]), supports=supports)


def mujoco_camera_axes(R_KC: Array) -> Array:
    """(2, 3) MuJoCo ``xyaxes`` (its x and y axes in K) of a camera with our axes R_KC (columns x, y, z in K).

    Ours: z along the optical axis, x right, y down. MuJoCo's camera looks along
    its −z with +y up: ours rotated by 180° about x.
    """
    R = np.asarray(R_KC, dtype=float)
    return np.stack([R[:, 0], -R[:, 1]])


def principal_offset(cam: Camera) -> tuple[float, float]:
    """MuJoCo ``principalpixel`` (px) that puts the principal point at ``cam.principal_px``.

    MuJoCo's image centre is (W/2, H/2) in pixel-edge coordinates, (W/2 − 0.5,
    H/2 − 0.5) in ours (integers at pixel centres); its offset (p_x, p_y) puts the
    principal point at (centre_u − p_x, centre_v − p_y) in ours (measured by
    tests/test_plant_mujoco_render.py).
    """
    W, H = cam.resolution
    return 0.5 * W - 0.5 - cam.principal_px[0], 0.5 * H - 0.5 - cam.principal_px[1]


def check_renderable(cam: Camera, index: int) -> None:
    """Raise ScenarioError if MuJoCo's pinhole cannot draw the camera as the scenario defines it."""
    if any(k != 0.0 for k in cam.distortion):
        raise ScenarioError(
            f"camera[{index}].distortion: MuJoCo renders an ideal pinhole; radial distortion {list(cam.distortion)} "
            "cannot be drawn (set [0, 0] or use plant.engine = 'builtin')"
        )


# ------------------------------------------------------------ XML writing


def _text(value: object) -> str:
    """An attribute value: strings as they are, numbers and sequences of numbers at 12 significant digits."""
    if isinstance(value, str):
        return value
    return " ".join(f"{float(x):.12g}" for x in np.ravel(np.asarray(value, dtype=float)))


def _add(parent: ET.Element, tag: str, **attrs: object) -> ET.Element:
    """Append <tag .../> to ``parent``; a trailing underscore in a name is dropped (``class_`` → ``class``)."""
    return ET.SubElement(parent, tag, {k.rstrip("_"): _text(v) for k, v in attrs.items()})


def _wall(world: ET.Element, scenario: Scenario) -> None:
    """The wall (a box whose face through B has normal n) and the marker discs on it.

    The wall's contact box is not drawn (``HIDDEN_GROUP``): the tip meets it at B's plane. What the cameras
    see steps back from that plane, so that the marker's white centre, the feature that makes B's image, has
    its face on B's plane: the dark ring MARKER_RELIEF behind it, the drawn wall 2·MARKER_RELIEF behind (each
    layer in front of the next, no depth fighting). A marker standing proud of the wall put the measured B
    in front of the true one (the tip stopped ≈ 1 mm short). Realistic scene: a visual plane there carries
    the wall's texture (``scene_assets``) and the drawn box stands TEXTURE_SETBACK behind that plane.
    """
    n, t1, t2 = target_frame(scenario.target.normal)
    B = scenario.target.B
    axes = np.concatenate([t1, t2])  # box x = t1, y = t2, so its z = t1 × t2 = n
    half = np.array(WALL_HALF_SIZE)
    radius = scenario.vision.target_radius
    _add(world, "geom", name="wall", type="box", size=half, pos=B - n * half[2], xyaxes=axes, rgba=WALL_RGBA,
         conaffinity=1 | ARM_CONTACT_BIT, group=HIDDEN_GROUP)
    face = B - n * (2.0 * MARKER_RELIEF)
    setback = TEXTURE_SETBACK if scenario.vision.scene == "realistic" else 0.0
    _add(world, "geom", name="wall_look", class_="visual", type="box", size=half,
         pos=face - n * (half[2] + setback), xyaxes=axes, rgba=WALL_RGBA)
    if scenario.vision.scene == "realistic":
        _add(world, "geom", name="wall_face", class_="visual", type="plane", size=[half[0], half[1], 1.0], pos=face,
             xyaxes=axes, material="wall")
    _add(world, "geom", name="marker_ring", class_="visual", type="cylinder", size=[radius, 0.5 * MARKER_RELIEF],
         pos=B - n * (1.5 * MARKER_RELIEF), xyaxes=axes, rgba=BLACK_RGBA)
    _add(world, "geom", name="marker_centre", class_="visual", type="cylinder",
         size=[MARKER_CENTRE_FRACTION * radius, 0.5 * MARKER_RELIEF], pos=B - n * (0.5 * MARKER_RELIEF), xyaxes=axes,
         material="glow")


def _mast_and_cameras(cart: ET.Element, scenario: Scenario) -> None:
    """The cameras, and as decoration a mast, a crossbar below the cameras and a housing behind each lens."""
    pos = np.array([c.position for c in scenario.cameras], dtype=float)
    x, top = float(pos[:, 0].mean()), float(pos[:, 2].min()) - MAST_DROP
    _add(cart, "geom", class_="visual", type="cylinder", fromto=[x, 0.0, CHASSIS_Z[1], x, 0.0, top], size=MAST_RADIUS,
         rgba=GREY_RGBA)
    y0, y1 = pos[:, 1].min() - HOUSING_HALF_SIZE, pos[:, 1].max() + HOUSING_HALF_SIZE
    _add(cart, "geom", class_="visual", type="cylinder", fromto=[x, y0, top, x, y1, top], size=MAST_RADIUS, rgba=GREY_RGBA)
    for i, cam in enumerate(scenario.cameras):
        check_renderable(cam, i)
        W, H = cam.resolution
        axes = mujoco_camera_axes(cam.R_KC)
        _add(cart, "camera", name=camera_name(i), pos=cam.position, xyaxes=axes, resolution=[W, H],
             focalpixel=[cam.focal_px, cam.focal_px], principalpixel=principal_offset(cam),
             sensorsize=[W * PIXEL_PITCH, H * PIXEL_PITCH])
        behind = np.asarray(cam.position, dtype=float) - cam.R_KC[:, 2] * (1.5 * HOUSING_HALF_SIZE)
        _add(cart, "geom", class_="visual", type="box", size=[HOUSING_HALF_SIZE] * 3, pos=behind, xyaxes=axes,
             rgba=DARK_RGBA)


def _cart(world: ET.Element, scenario: Scenario) -> None:
    """The cart body (free joint) with chassis, supports, wheels, arm, mast and cameras."""
    p, m, a = scenario.platform, scenario.motors, scenario.arm
    lay = mass_layout(scenario)
    r = p.wheel_radius
    x0, x1 = p.outline[0], p.outline[1]
    z0, z1 = CHASSIS_Z
    stiff = [CONTACT_TIME_CONSTANT, 1.0]
    cart = _add(world, "body", name=CART)
    _add(cart, "freejoint", name=CART)
    _add(cart, "inertial", pos=lay.body_com, mass=lay.body_mass, diaginertia=[lay.body_inertia] * 3)
    _add(cart, "geom", name="chassis", type="box", size=[0.5 * (x1 - x0), chassis_half_width(scenario), 0.5 * (z1 - z0)],
         pos=[0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)], rgba=BODY_RGBA)
    _add(cart, "geom", class_="visual", type="box", fromto=[x1, 0.0, z1, *a.pivot], size=[MAST_RADIUS] * 2, rgba=GREY_RGBA)
    for name, centre in zip(SUPPORTS, lay.supports, strict=True):
        _add(cart, "geom", name=name, type="sphere", size=CASTER_RADIUS, pos=centre, priority=1, condim=1, solref=stiff,
             rgba=DARK_RGBA)
    for name, side in zip(WHEEL_JOINTS, (1.0, -1.0), strict=True):
        wheel = _add(cart, "body", name=name, pos=[0.0, side * 0.5 * p.track, r])
        _add(wheel, "joint", name=name, type="hinge", axis=[0, 1, 0], damping=p.wheel_damping,
             armature=m.gear_ratio**2 * m.rotor_inertia)
        _add(wheel, "inertial", pos=[0, 0, 0], mass=lay.wheel_mass,
             diaginertia=[p.wheel_yaw_inertia, p.wheel_inertia, p.wheel_yaw_inertia])
        _add(wheel, "geom", name=name, type="sphere", size=r, priority=1, condim=3, friction=[scenario.plant.friction, 0, 0],
             solref=stiff, group=3)
        _add(wheel, "geom", class_="visual", type="cylinder", size=[r, 0.5 * WHEEL_WIDTH], zaxis=[0, 1, 0], rgba=DARK_RGBA)
        _add(wheel, "geom", class_="visual", type="box", size=[0.6 * r, 0.5 * WHEEL_WIDTH + 1e-3, 0.08 * r], rgba=GREY_RGBA)
    link = _add(cart, "body", name=ARM_JOINT, pos=a.pivot)
    _add(link, "joint", name=ARM_JOINT, type="hinge", axis=[0, -1, 0], range=np.radians(a.limits_deg), solreflimit=stiff,
         armature=a.gear_ratio**2 * m.rotor_inertia)
    rod = a.mass * a.length**2 / 12.0
    _add(link, "inertial", pos=[0.5 * a.length, 0, 0], mass=a.mass, diaginertia=[0.5 * a.mass * ARM_RADIUS**2, rod, rod])
    _add(link, "geom", name="link", class_="visual", type="cylinder", fromto=[0, 0, 0, a.length, 0, 0], size=ARM_RADIUS,
         group=LINK_GROUP, rgba=GREY_RGBA)
    # The arm as an obstacle for the wall only: a thin capsule along its axis whose end is the tip A, so a tip
    # pressed on the surface stops there (TIP_CONTACT_RADIUS short of it) and the contact force is MuJoCo's.
    _add(link, "geom", name=TIP_CONTACT, type="capsule", fromto=[0, 0, 0, a.length, 0, 0], size=TIP_CONTACT_RADIUS,
         contype=ARM_CONTACT_BIT, conaffinity=0, group=3, rgba=[0, 0, 0, 0], priority=1,
         solref=[CONTACT_TIME_CONSTANT, 1.0])
    # A touch sensor over it (its site twice as thick): the plant reads one number per step to know whether
    # the wall touches the arm, and looks at the contacts only then.
    _add(link, "site", name=TIP_CONTACT, type="capsule", fromto=[0, 0, 0, a.length, 0, 0], size=2 * TIP_CONTACT_RADIUS,
         group=4, rgba=[0, 0, 0, 0])
    for i, cue in enumerate(a.cues):
        _add(link, "geom", name=f"cue{i}", class_="visual", type="sphere", size=scenario.vision.cue_radius, pos=cue,
             material="glow")
    _mast_and_cameras(cart, scenario)


@dataclass(frozen=True)
class GroundGrid:
    """Uneven ground sampled for MuJoCo's height field: the grid's centre (x, y) and half extents in W (m),
    and the heights (nrow, ncol) in m, row 0 at +y (MuJoCo's order), column 0 at −x."""

    centre: Array
    half: Array
    heights: Array


def ground_grid(scenario: Scenario, terrain: Terrain, start_xy: Array) -> GroundGrid:
    """The terrain over the box around the start (x, y) and B (``HFIELD_MARGIN_M`` beyond both), sampled every
    wavelength / ``HFIELD_POINTS_PER_WAVELENGTH`` (at most ``HFIELD_MAX_POINTS`` a side): MuJoCo
    interpolates it linearly between samples, so its contact height is the field's within ≈ A (k h)² / 8."""
    corners = np.array([start_xy[:2], scenario.target.B[:2]], dtype=float)
    lo, hi = corners.min(axis=0) - HFIELD_MARGIN_M, corners.max(axis=0) + HFIELD_MARGIN_M
    spacing = scenario.plant.terrain_wavelength_m / HFIELD_POINTS_PER_WAVELENGTH
    n = np.minimum(np.ceil((hi - lo) / spacing).astype(int) + 1, HFIELD_MAX_POINTS)
    xs, ys = np.linspace(lo[0], hi[0], n[0]), np.linspace(hi[1], lo[1], n[1])  # rows from +y down
    return GroundGrid(0.5 * (lo + hi), 0.5 * (hi - lo), height_grid(terrain.waves, xs, ys))


def _ground(world: ET.Element, asset: ET.Element, scenario: Scenario, terrain: Terrain | None,
            start_xy: Array, look: dict[str, object]) -> None:
    """The ground: a plane, or on uneven ground a height field of the terrain (``ground_grid``) over a plane
    at its base (beyond the field's edges the ground drops there: a cart never gets that far); ``look`` is
    its geoms' colour or material."""
    if terrain is None:
        _add(world, "geom", name="ground", type="plane", size=[0, 0, 1], **look)
        return
    grid = ground_grid(scenario, terrain, start_xy)
    z0, z1 = float(grid.heights.min()), float(grid.heights.max())
    rise = max(z1 - z0, 1e-9)
    nrow, ncol = grid.heights.shape
    _add(asset, "hfield", name="ground", nrow=nrow, ncol=ncol, size=[*grid.half, rise, HFIELD_BASE_M],
         elevation=((grid.heights - z0) / rise).ravel())
    _add(world, "geom", name="ground", type="hfield", hfield="ground", pos=[*grid.centre, z0], **look)
    _add(world, "geom", name="below", type="plane", size=[0, 0, 1], pos=[0, 0, z0 - HFIELD_BASE_M], **look)


def _scene(scenario: Scenario) -> Scene | None:
    """The realistic scene of the scenario's [vision] (seeded by its run), or None for the uniform one."""
    if scenario.vision.scene == "uniform":
        return None
    from ncsm.vision.scene import build_scene  # OpenCV only for a realistic scene

    return build_scene(float(scenario.target.B[2]), scenario.run.seed)


def scene_assets(scenario: Scenario) -> dict[str, bytes]:
    """The texture files ``build_mjcf`` refers to (PNG bytes by name; MuJoCo's ``assets``), empty for the uniform scene.

    The wall texture is the scene's wall albedo times its light pool relative to
    the wall's uniform light (MuJoCo's own lights add the ambient and directional
    parts), its top row at the wall's top edge, B at its centre; the floor is the
    scene's floor tile.
    """
    scene = _scene(scenario)
    if scene is None:
        return {}
    import cv2

    from ncsm.vision.scene import wall_radiance

    wall = wall_radiance(scene) / (255.0 * scene.lighting.wall)
    images = {WALL_TEXTURE: wall, FLOOR_TEXTURE: scene.floor_albedo}
    return {name: cv2.imencode(".png", np.clip(255.0 * a + 0.5, 0, 255).astype(np.uint8))[1].tobytes()
            for name, a in images.items()}


def build_mjcf(scenario: Scenario, timestep: float, terrain: Terrain | None = None,
               start_xy: ArrayLike | None = None) -> str:
    """The MJCF string of the scenario's true robot, ground (flat, or ``terrain`` as a height field around
    ``start_xy``, by default the scenario's start, and B), wall, target marker and cameras.

    ``timestep`` (s) is MuJoCo's integration step, at most half of
    ``CONTACT_TIME_CONSTANT`` (MuJoCo would otherwise soften the contacts).
    Raises ScenarioError naming the field if the scenario cannot be modelled.
    """
    if not 0.0 < timestep <= 0.5 * CONTACT_TIME_CONSTANT:
        raise ValueError(f"timestep = {timestep} s must be in (0, {0.5 * CONTACT_TIME_CONSTANT}] s")
    W = max(c.resolution[0] for c in scenario.cameras)
    H = max(c.resolution[1] for c in scenario.cameras)
    root = ET.Element("mujoco", model="ncsm")
    _add(root, "compiler", angle="radian", autolimits="true", inertiafromgeom="false")
    _add(root, "option", timestep=timestep, gravity=[0, 0, -STANDARD_GRAVITY], integrator="implicitfast", cone="elliptic",
         impratio=IMPRATIO)
    visual = _add(root, "visual")
    _add(visual, "global", offwidth=W, offheight=H)
    _add(visual, "quality", shadowsize=0, offsamples=OFFSCREEN_SAMPLES)
    scene = _scene(scenario)
    if scene is None:
        _add(visual, "headlight", ambient=[0.35] * 3, diffuse=[0.45] * 3, specular=[0] * 3)
    else:
        _add(visual, "headlight", ambient=[scene.lighting.ambient] * 3, diffuse=[HEADLIGHT_DIFFUSE] * 3, specular=[0] * 3)
    _add(visual, "map", znear=0.005, zfar=60)
    _add(root, "statistic", extent=1, center=[0, 0, 0.5])  # sets the clip planes' scale (znear × extent)
    asset = _add(root, "asset")
    _add(asset, "material", name="matte", specular=0, shininess=0, reflectance=0)
    _add(asset, "material", name="glow", rgba=WHITE_RGBA, emission=1, specular=0, shininess=0)
    if scene is not None:
        _add(asset, "texture", name="wall", type="2d", file=WALL_TEXTURE)
        _add(asset, "texture", name="floor", type="2d", file=FLOOR_TEXTURE)
        _add(asset, "material", name="wall", texture="wall", texrepeat=[1, 1], specular=0, shininess=0, reflectance=0)
        _add(asset, "material", name="floor", texture="floor", texrepeat=[1.0 / FLOOR_TILE_M] * 2, texuniform="true",
             specular=0, shininess=0, reflectance=0)
    default = _add(root, "default")
    _add(default, "geom", material="matte")
    _add(_add(default, "default", class_="visual"), "geom", contype=0, conaffinity=0, group=1)
    world = _add(root, "worldbody")
    start = scenario.start_pose[:2] if start_xy is None else np.asarray(start_xy, dtype=float)
    if scene is None:
        _add(world, "light", name="sun", directional="true", castshadow="false", pos=[0, 0, 10], dir=[0.3, 0.2, -1],
             diffuse=[0.4] * 3, specular=[0] * 3)
        _ground(world, asset, scenario, terrain, start, {"rgba": GROUND_RGBA})
    else:
        light = scene.lighting
        n, t1, _ = target_frame(scenario.target.normal)
        ce = np.cos(light.elevation_rad)
        toward = -(ce * np.cos(light.azimuth_rad) * n + ce * np.sin(light.azimuth_rad) * t1) - np.sin(light.elevation_rad) * UP
        _add(world, "light", name="sun", directional="true", castshadow="false", pos=[0, 0, 10], dir=toward,
             diffuse=[light.directional] * 3, specular=[0] * 3)
        _ground(world, asset, scenario, terrain, start, {"material": "floor"})
    _wall(world, scenario)
    _cart(world, scenario)
    actuators = _add(root, "actuator")
    motors = scenario.motors
    gears = (motors.gear_ratio, motors.gear_ratio, scenario.arm.gear_ratio)
    for name, joint, gear in zip(MOTORS, (*WHEEL_JOINTS, ARM_JOINT), gears, strict=True):
        _add(actuators, "motor", name=name, joint=joint, gear=gear * motors.torque_constant)
    _add(_add(root, "sensor"), "touch", name=TIP_CONTACT, site=TIP_CONTACT)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
