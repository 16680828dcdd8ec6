"""What the cameras see behind the cues and the marker: the uniform grey, or a realistic room.

``[vision] scene``:

- ``"uniform"`` (default): everything that is not a feature is one mid-grey
  (``Exposure.background``); frames are exactly those of earlier versions.
- ``"realistic"``: a textured floor and a finite textured wall (its edges in
  view: the floor junction with a dark skirting board, the sides, the top; panel
  seams), distractor decals on both (bright discs, dark spots, rings of the wrong
  proportions, bars), ambient plus directional light with a light pool on the
  wall, a dark room beyond, lens vignetting and an exposure that drifts over the
  run. Cues are emissive (unlit); the marker is printed on the wall (lit as the
  wall at B).

Every random choice of a scene comes from its own stream, ``scene_rng(seed)``:
child 5 of the run's ``SeedSequence`` (0 and 1: ``ncsm.sim.seed_streams``, 2: the
sensor faults, 3: slip bursts, 4: terrain), so adding a scene shifts no other
draw; same seed, same scene.

Geometry: the wall is the MuJoCo model's (``ncsm.plant.mjcf.WALL_HALF_SIZE``):
its face passes through B with outward normal n; wall coordinates (a1, a2) m
along (t1, t2) of ``ncsm.geometry.target_frame`` from B, |a1| ≤ 2.5, from the
floor (a2 = −B_z) to a2 = 2.0. Floor coordinates (b1, b2) m from B's ground point
along n and t1 (fixed in W). Both are computed in K from B_K and the wall normal
in K, so rendering needs no cart pose. Textures are albedos (0–1) on 5 mm texels;
radiance = 255 · albedo · illumination, in grey levels at unit exposure.

The background is drawn at half resolution and interpolated bilinearly to full
(its texture is smooth at the pixel scale; edges are anti-aliased over a pixel),
which keeps a realistic frame at ≈ 10 ms per camera here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from ncsm.geometry import target_frame
from ncsm.plant.mjcf import FLOOR_TILE_M, WALL_HALF_SIZE
from ncsm.sensors.camera import CameraModel, undistort_normalized

Float32 = NDArray[np.float32]
SceneName = Literal["uniform", "realistic"]

TEXEL_M = 0.005  # texture pitch on wall and floor
MIP = 8  # the far floor's texels are MIP× coarser (prefiltered)
ROOM_RADIUS_M = 10.0  # floor radius around B's ground point; beyond it the dark room
SKIRTING_M = 0.10  # height of the dark skirting board at the bottom of the wall
KEEPOUT_M = 0.30  # no decal closer than this to B (the marker stays the only marker-like thing near B)
CUE_LEVEL = 225.0  # emissive cues, grey levels at unit exposure (not lit)
WALL_ALBEDO, FLOOR_ALBEDO, FAR_ALBEDO = 0.42, 0.26, 0.08
RING_ALBEDO, DOT_ALBEDO = 0.06, 0.92  # the printed marker (the dot about twice as bright as the wall)


@dataclass(frozen=True)
class Lighting:
    """Ambient + directional light, and a light pool on the wall (illumination multiplies albedo; unit-free)."""

    ambient: float
    directional: float
    elevation_rad: float  # of the light above the floor
    azimuth_rad: float  # about the wall normal: 0 = straight at the wall
    pool_center_m: tuple[float, float]  # (a1, a2) on the wall
    pool_radius_m: float
    pool_gain: float

    @property
    def wall(self) -> float:
        """Uniform part of the wall's illumination (ambient + directional · cos incidence)."""
        return self.ambient + self.directional * math.cos(self.elevation_rad) * math.cos(self.azimuth_rad)

    @property
    def floor(self) -> float:
        """The floor's illumination."""
        return self.ambient + self.directional * math.sin(self.elevation_rad)


@dataclass(frozen=True)
class ExposureDrift:
    """Camera gain over the run: gain(t) = level · (1 + amplitude · sin(2π t / period_s + phase))."""

    level: float
    amplitude: float
    period_s: float
    phase: float

    def gain(self, t: float) -> float:
        return self.level * (1.0 + self.amplitude * math.sin(2.0 * math.pi * t / self.period_s + self.phase))


@dataclass(frozen=True)
class Scene:
    """A realistic scene: albedo textures, light, vignetting and exposure (see the module docstring)."""

    wall_albedo: Float32  # (rows along −a2, cols along a1), TEXEL_M texels, top row at a2 = WALL_HALF_SIZE[1]
    floor_albedo: Float32  # (rows along b1, cols along b2), periodic tile of FLOOR_TILE_M
    target_height_m: float  # B_z: the floor is at a2 = −B_z on the wall
    lighting: Lighting
    vignetting: float  # relative fall-off at the frame corner: response = 1 − vignetting · (r / r_corner)²
    exposure: ExposureDrift

    @property
    def ring_level(self) -> float:
        """The marker's dark annulus, grey levels at unit exposure (lit as the wall at B)."""
        return 255.0 * RING_ALBEDO * self.illumination_at_B

    @property
    def dot_level(self) -> float:
        return 255.0 * DOT_ALBEDO * self.illumination_at_B

    @property
    def illumination_at_B(self) -> float:
        return float(_wall_illumination(self.lighting, np.zeros(1), np.zeros(1))[0])


def scene_rng(seed: int) -> np.random.Generator:
    """The scene's own stream: child 5 of the run's SeedSequence (children 0–4 are the model, vision, faults,
    slip and terrain streams)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(5,)))


def build_scene(target_height_m: float, seed: int) -> Scene:
    """The realistic scene of a run: wall and floor textures with decals, light, vignetting, exposure drift."""
    rng = scene_rng(seed)
    lighting = Lighting(
        ambient=float(rng.uniform(0.50, 0.70)),
        directional=float(rng.uniform(0.15, 0.30)),
        elevation_rad=math.radians(rng.uniform(30.0, 60.0)),
        azimuth_rad=math.radians(rng.uniform(-60.0, 60.0)),
        pool_center_m=(float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-0.3, 1.5))),
        pool_radius_m=float(rng.uniform(0.8, 1.5)),
        pool_gain=float(rng.uniform(0.05, 0.20)),
    )
    exposure = ExposureDrift(level=float(rng.uniform(0.90, 1.0)), amplitude=float(rng.uniform(0.05, 0.12)),
                             period_s=float(rng.uniform(8.0, 20.0)), phase=float(rng.uniform(0.0, 2.0 * math.pi)))
    return Scene(
        wall_albedo=_wall_texture(rng, target_height_m),
        floor_albedo=_floor_texture(rng),
        target_height_m=float(target_height_m),
        lighting=lighting,
        vignetting=float(rng.uniform(0.15, 0.35)),
        exposure=exposure,
    )


def wall_radiance(scene: Scene) -> Float32:
    """Wall texture × its illumination, grey levels at unit exposure (same texels as ``wall_albedo``)."""
    rows, cols = scene.wall_albedo.shape
    a1 = -WALL_HALF_SIZE[0] + TEXEL_M * (np.arange(cols) + 0.5)
    a2 = WALL_HALF_SIZE[1] - TEXEL_M * (np.arange(rows) + 0.5)
    light = _wall_illumination(scene.lighting, a1[None, :], a2[:, None])
    return (255.0 * scene.wall_albedo * light).astype(np.float32)


def floor_radiance(scene: Scene) -> Float32:
    return (255.0 * scene.lighting.floor * scene.floor_albedo).astype(np.float32)


def _wall_illumination(light: Lighting, a1: NDArray, a2: NDArray) -> NDArray:
    c1, c2 = light.pool_center_m
    pool = light.pool_gain * np.exp(-((a1 - c1) ** 2 + (a2 - c2) ** 2) / (2.0 * light.pool_radius_m**2))
    return light.wall + pool


# ------------------------------------------------------------ textures


def _noise(rng: np.random.Generator, shape: tuple[int, int], scale_m: float) -> Float32:
    """Smooth value noise (unit std, zero mean) with features of ``scale_m`` on a TEXEL_M grid of ``shape``."""
    cells = max(scale_m / TEXEL_M, 1.0)
    coarse = rng.standard_normal((int(shape[0] / cells) + 3, int(shape[1] / cells) + 3)).astype(np.float32)
    big = cv2.resize(coarse, None, fx=cells, fy=cells, interpolation=cv2.INTER_CUBIC)
    out = big[: shape[0], : shape[1]]
    return (out - out.mean()) / max(float(out.std()), 1e-6)


def _paint_disc(tex: Float32, row: float, col: float, radius: float, value: float) -> None:
    cv2.circle(tex, (round(col * 16), round(row * 16)), max(round(radius * 16), 1), float(value), -1, cv2.LINE_AA, 4)


def _paint_decals(rng: np.random.Generator, tex: Float32, count: int, origin_rc: tuple[float, float] | None) -> None:
    """Distractors: bright discs, dark spots, rings of the wrong proportions, dark and bright bars (in texels).

    None lands within KEEPOUT_M of ``origin_rc`` (B's texel), if given, and none overlaps another (two
    overlapping decals can make a second marker: a bright disc on a dark spot).
    """
    rows, cols = tex.shape
    keep = KEEPOUT_M / TEXEL_M
    placed: list[tuple[float, float, float]] = []  # (row, col, reach) of each decal: they do not overlap
    while len(placed) < count:
        r, c = rng.uniform(0, rows), rng.uniform(0, cols)
        kind = len(placed) % 5
        size = rng.uniform(0.01, 0.05) / TEXEL_M
        reach = size * (10.0 if kind >= 3 else 1.0)  # a bar is up to 10 sizes long
        if origin_rc is not None and math.hypot(r - origin_rc[0], c - origin_rc[1]) < keep + 2.0 * reach:
            continue
        if any(math.hypot(r - pr, c - pc) < 1.5 * (reach + preach) for pr, pc, preach in placed):
            continue
        if kind == 0:  # a bright disc (a lamp, a sticker): round and bright like a cue, of its own size
            _paint_disc(tex, r, c, size, 0.95)
        elif kind == 1:  # a dark spot: dark like the ring, without a bright centre
            _paint_disc(tex, r, c, size, 0.06)
        elif kind == 2:  # a ring with a bright centre, but a small hole (inner/outer 0.25, the marker's is 0.5)
            _paint_disc(tex, r, c, size, RING_ALBEDO)
            _paint_disc(tex, r, c, 0.25 * size, DOT_ALBEDO)
        else:  # bars: elongated, dark or bright
            length = rng.uniform(4.0, 10.0) * size
            angle = rng.uniform(0.0, 180.0)
            box = cv2.boxPoints(((c, r), (length, 0.4 * size), angle))
            cv2.fillConvexPoly(tex, np.round(box * 16).astype(np.int32), float(0.08 if kind == 3 else 0.92),
                               cv2.LINE_AA, 4)
        placed.append((r, c, reach))


def _wall_texture(rng: np.random.Generator, target_height_m: float) -> Float32:
    """Wall albedo: plaster grain at three scales, panel seams, a skirting board, decals; B at the centre."""
    cols, rows = round(2 * WALL_HALF_SIZE[0] / TEXEL_M), round(2 * WALL_HALF_SIZE[1] / TEXEL_M)
    shape = (rows, cols)
    tex = WALL_ALBEDO + 0.04 * _noise(rng, shape, 0.4) + 0.02 * _noise(rng, shape, 0.06) + 0.01 * _noise(rng, shape, 0.01)
    offset = rng.uniform(0.0, 1.2)
    for a1 in np.arange(-WALL_HALF_SIZE[0] + offset, WALL_HALF_SIZE[0], 1.2):  # panel seams, 5–10 mm dark lines
        if abs(a1) > 2.0 * KEEPOUT_M:
            col = (a1 + WALL_HALF_SIZE[0]) / TEXEL_M
            tex[:, max(int(col - 0.6), 0) : int(col + 0.6) + 1] *= 0.85
    floor_row = (WALL_HALF_SIZE[1] + target_height_m) / TEXEL_M
    skirting_row = max(int(floor_row - SKIRTING_M / TEXEL_M), 0)
    tex[skirting_row:] = 0.18 + 0.01 * _noise(rng, (rows - skirting_row, cols), 0.05)
    _paint_decals(rng, tex, int(rng.integers(5, 9)), (rows / 2.0, cols / 2.0))
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


def _floor_texture(rng: np.random.Generator) -> Float32:
    """Floor albedo: a periodic tile of mottled tiles with dark grout every 0.5 m, and decals."""
    n = round(FLOOR_TILE_M / TEXEL_M)
    shape = (n, n)
    tex = FLOOR_ALBEDO + 0.04 * _noise(rng, shape, 0.5) + 0.02 * _noise(rng, shape, 0.03)
    step = round(0.5 / TEXEL_M)
    tex[::step] *= 0.7  # grout, one texel wide
    tex[:, ::step] *= 0.7
    _paint_decals(rng, tex, int(rng.integers(4, 8)), None)
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


# ------------------------------------------------------------ rendering


class SceneRenderer:
    """One camera's view of a scene: the background radiance image and the sensor response (H, W) float32.

    The geometry (ray–plane hits, texture coordinates, signed distances to the
    wall's edges in half-res pixels) is computed on a grid of every GRID-th
    half-res pixel and interpolated bilinearly (all smooth where it matters);
    the textures are then sampled at half resolution, and the result
    interpolated to full resolution.
    """

    GRID = 4  # half-res pixels per geometry sample

    def __init__(self, cam: CameraModel, scene: Scene) -> None:
        self._cam = cam
        self._scene = scene
        W, H = cam.resolution
        self._half = ((W + 1) // 2, (H + 1) // 2)
        g = self.GRID
        cw, ch = -(-self._half[0] // g), -(-self._half[1] // g)
        # Geometry sample i sits at half-res pixel g·i + (g − 1)/2 (cv2.resize's alignment), i.e. full-res 2(…) + 0.5.
        u = 2.0 * (g * np.arange(cw) + 0.5 * (g - 1)) + 0.5
        v = 2.0 * (g * np.arange(ch) + 0.5 * (g - 1)) + 0.5
        uv = np.stack(np.broadcast_arrays(u[None, :], v[:, None]), axis=-1)
        m = undistort_normalized(cam, uv)
        self._d = np.concatenate([m, np.ones((ch, cw, 1))], axis=-1) @ cam.R_KC.T  # (ch, cw, 3) rays in K
        self._pixel_m = 2.0 / cam.focal_px  # a half-res pixel's footprint per metre of depth (obliquity ignored)
        self._wall = wall_radiance(scene)
        self._floor = floor_radiance(scene)
        # Prefiltered (a camera integrates over its pixel): far floor from a MIP× coarser copy, near from the texels.
        self._floor_far = cv2.resize(self._floor, None, fx=1.0 / MIP, fy=1.0 / MIP, interpolation=cv2.INTER_AREA)
        self._wall = cv2.GaussianBlur(self._wall, (0, 0), 1.0)
        self._far = np.float32(255.0 * FAR_ALBEDO * scene.lighting.ambient)
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        r2 = (uu - cam.principal_px[0]) ** 2 + (vv - cam.principal_px[1]) ** 2
        self._vignette = (1.0 - scene.vignetting * r2 / r2.max()).astype(np.float32)
        self._last_key: bytes = b""  # B_K and normal_K of the last background drawn
        self._last: Float32 = np.zeros((0, 0), np.float32)

    def response(self, t: float) -> Float32:
        """Per-pixel gain (H, W) at time t (s): the exposure drift times the vignetting."""
        return self._vignette * np.float32(self._scene.exposure.gain(t))

    def background(self, B_K: NDArray, normal_K: NDArray) -> Float32:
        """Radiance (H, W) float32, grey levels at unit exposure, of wall, floor and room seen by the camera.

        B_K (3,) and normal_K (3,) the target and the wall's outward normal in K (the cart stands on z_K = 0).
        The result is read-only: while the cart stands (the same B_K and normal_K to the bit) it is the last
        one again, not drawn anew.
        """
        key = np.concatenate([np.asarray(B_K, dtype=float).ravel(), np.asarray(normal_K, dtype=float).ravel()]).tobytes()
        if key != self._last_key:
            self._last_key, self._last = key, self._draw(B_K, normal_K)
            self._last.setflags(write=False)
        return self._last

    def _draw(self, B_K: NDArray, normal_K: NDArray) -> Float32:
        """``background`` drawn."""
        n, t1, t2 = target_frame(normal_K)
        o = self._cam.p_KO
        B = np.asarray(B_K, dtype=float)
        d = self._d
        L1, L2 = WALL_HALF_SIZE[0], WALL_HALF_SIZE[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            tw = ((B - o) @ n) / (d @ n)  # depth along each ray to the wall plane (< 0: behind)
            tw = np.where(tw > 0.0, np.minimum(tw, 1e3), 1e3)
            hit = o - B + tw[..., None] * d
            a1, a2 = hit @ t1, hit @ t2
            fp = tw * self._pixel_m
            tf = np.where(d[..., 2] < 0.0, np.minimum(-o[2] / d[..., 2], 1e3), 1e3)  # to the floor z_K = 0
        foot = o[:2] + tf[..., None] * d[..., :2] - B[:2]  # floor hit − B's ground point (horizontal, K)
        nh = n[:2] / np.linalg.norm(n[:2])
        b1, b2 = foot @ nh, foot @ t1[:2]
        # Signed distances (half-res px) inside the wall's side, top and floor edges; < 0 also behind the camera.
        front = np.where(tw < 1e3, 1.0, -1.0)
        sides = front * (L1 - np.abs(a1)) / fp
        top = front * (L2 - a2) / fp
        bottom = front * (a2 + self._scene.target_height_m) / fp
        # Texels per half-res pixel on the floor, along its steepest direction: depth × pixel / sin(grazing angle).
        grazing = np.abs(d[..., 2]) / np.linalg.norm(d, axis=-1)
        mip = np.clip(np.log2(np.maximum(tf * self._pixel_m / np.maximum(grazing, 1e-3) / TEXEL_M, 1.0)) / np.log2(MIP),
                      0.0, 1.0)
        geometry = np.stack([(a1 + L1) / TEXEL_M - 0.5, (L2 - a2) / TEXEL_M - 0.5, b2 / TEXEL_M, b1 / TEXEL_M,
                             ROOM_RADIUS_M - np.hypot(b1, b2), sides, top, bottom, mip], axis=-1).astype(np.float32)
        w, h = self._half
        g = self.GRID
        fine = [cv2.resize(np.ascontiguousarray(geometry[..., i]), (geometry.shape[1] * g, geometry.shape[0] * g),
                           interpolation=cv2.INTER_LINEAR)[:h, :w] for i in range(geometry.shape[-1])]
        wx, wy, fx, fy, room, sides, top, bottom, mip = fine
        cover = np.clip(np.minimum(np.minimum(sides, top), bottom) + 0.5, 0.0, 1.0)
        # Each texture is sampled only within the bounding box of where it shows (0 elsewhere, where it is
        # weighted 0): the wall where cover > 0, the floor where cover < 1, its coarse copy where also mip > 0.
        wall = np.zeros_like(cover)
        ground = np.zeros_like(cover)
        for y, x in _bounds(cover > 0.0):
            wall[y, x] = cv2.remap(self._wall, wx[y, x], wy[y, x], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        for y, x in _bounds(cover < 1.0):
            floor = cv2.remap(self._floor, fx[y, x], fy[y, x], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)  # a tile
            blend = mip[y, x]
            for fy_, fx_ in _bounds(blend > 0.0):
                far = cv2.remap(self._floor_far, (fx[y, x][fy_, fx_] + 0.5) / MIP - 0.5,
                                (fy[y, x][fy_, fx_] + 0.5) / MIP - 0.5, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
                floor[fy_, fx_] += blend[fy_, fx_] * (far - floor[fy_, fx_])
            near = np.clip(room[y, x], 0.0, 1.0)  # the floor fades into the room over its last metre
            ground[y, x] = self._far + near * (floor - self._far)
        half = ground + cover * (wall - ground)
        W, H = self._cam.resolution
        return cv2.resize(half, (W, H), interpolation=cv2.INTER_LINEAR)


def _bounds(mask: NDArray[np.bool_]) -> list[tuple[slice, slice]]:
    """The (rows, columns) slices of the bounding box of ``mask``'s true pixels: one, or none if there are none."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return []
    return [(slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))]
