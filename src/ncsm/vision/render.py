"""The built-in renderer: exact, anti-aliased 8-bit frames of the cues and the target marker.

What one camera sees (all geometry in the cart frame K, metres):

- **cues**: uniformly bright spheres (a retro-reflective or diffusely lit ball
  shows no shading), each of radius ``sphere_radius``;
- **target marker**: a flat disc on the wall centred on B, normal ``ring_normal_K``:
  a dark annulus from ``RING_INNER_RATIO`` × ``ring_radius`` to ``ring_radius``
  whose hole is bright (the "bright centre dot");
- everything else is mid-grey background (the wall). The arm's link is not drawn.

Each feature is drawn as its *exact* perspective image, through the camera's
radial distortion, by ray tests: a ray hits a sphere when it lies inside the
silhouette cone, the marker when its intersection with the wall plane is within
the radius of B. Pixel (u, v) covers [u − ½, u + ½] × [v − ½, v + ½]; its value
is the fraction of it inside the image (area anti-aliasing), from the rays at
the corners of its cells where they agree and from ``supersample``² rays per
pixel on a regular grid on the features' edges. Features are composited far to
near (the marker first, then spheres by decreasing distance), so a cue occludes
the marker and a nearer cue a farther one.

Optics and sensor, in a camera's order: Gaussian blur of ``blur_px`` acting on
the image before the pixels integrate it (features are drawn on cells of
1/FINE px, blurred there, then averaged over each pixel: blurring the pixel
values instead would keep their sampling error, 0.01–0.02 px on the centroid of
a 5 px² disc), additive Gaussian noise of ``pixel_noise`` grey levels, rounding
to the nearest level and saturation to [0, 255].

Exposure (``Exposure``): background 110, cues and dot 225, ring 25 grey levels;
the noise-free image spans [25, 225], so with the default noise (2 grey levels)
nothing saturates: clipping needs a 15σ excursion, and the levels keep a 6σ
margin up to σ ≈ 4.

Only the padded bounding boxes of the features are drawn and blurred (the blur
of a constant background is the background), so a frame costs its few features
plus one full-frame noise draw. The noise comes from OpenCV's generator
(``cv2.randn``, thread-local) seeded from ``rng`` for every frame: the frame is a
function of ``rng``'s state alone, and 5× cheaper than NumPy's normal generator
for 1.2 Mpx. A camera taking a run of frames draws them from a ``NoiseField``
instead: a window of a 4-frame field drawn once, at an offset drawn per frame.

The image centre of a sphere (or of a tilted circle) is *not* the projection
of its 3-D centre: ``ncsm.vision.detect.correct_sphere_offsets`` removes that
perspective offset (≈ 0.01 px here) for spheres, and the detector measures a
resolved marker's centre from its annulus and dot (docs/vision.md §7).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.errors import NcsmError
from ncsm.sensors.camera import MIN_DEPTH, CameraModel, project, to_camera_frame, undistort_normalized

Array = NDArray[np.float64]
Box = tuple[int, int, int, int]  # pixel index ranges [x0, x1) × [y0, y1)

RING_INNER_RATIO = 0.5  # inner radius of the dark annulus (= radius of the bright dot) / outer radius
SUPERSAMPLE = 16  # rays per pixel side on the features' edges
FINE = 4  # with blur, features are drawn and blurred on cells of 1/FINE px, then averaged over pixels


class VisionError(NcsmError, ValueError):
    """Invalid input to the renderer or the detector (shape, dtype, value)."""


@dataclass(frozen=True)
class Exposure:
    """Grey levels (0–255) of the noise-free image."""

    background: float = 110.0  # the wall and everything not a feature
    cue: float = 225.0  # the bright spheres
    ring: float = 25.0  # the marker's dark annulus
    dot: float = 225.0  # the marker's bright centre


def render_frame(
    cam: CameraModel,
    spheres_K: ArrayLike,
    sphere_radius: float,
    ring_center_K: ArrayLike | None,
    ring_normal_K: ArrayLike,
    ring_radius: float,
    blur_px: float,
    pixel_noise: float,
    rng: np.random.Generator,
    exposure: Exposure = Exposure(),
    supersample: int = SUPERSAMPLE,
    background: NDArray[np.float32] | None = None,
    response: NDArray[np.float32] | None = None,
    noise_field: NoiseField | None = None,
) -> NDArray[np.uint8]:
    """One 8-bit grey frame (H, W) of the cues and the marker seen by ``cam``.

    spheres_K (M, 3): cue centres in K (m); ring_center_K (3,) is B in K, or None
    for no marker; ring_normal_K (3,) the wall normal in K (any length, either
    sign). Features behind the camera or out of the frame are not drawn; partly
    visible ones are clipped at the frame edge. ``background`` (H, W) replaces the
    uniform ``exposure.background`` (a scene, ``ncsm.vision.scene``) and
    ``response`` (H, W) multiplies the optical image before the noise (exposure
    gain × vignetting). Draws from ``rng`` only when ``pixel_noise`` > 0; ``noise_field``: see ``expose``.
    """
    optical = render_optical(
        cam, spheres_K, sphere_radius, ring_center_K, ring_normal_K, ring_radius, blur_px, exposure, supersample, background
    )
    return expose(optical, pixel_noise, rng, response, noise_field)


class NoiseField:
    """One camera's pixel noise for a run of frames: a (2H, 2W) field of independent N(½, σ²) grey levels (the
    ½ rounds to the nearest level), drawn once from ``rng``, of which each frame takes the H × W window at an
    offset drawn from its ``rng``.

    A pixel's noise in two frames is two different samples of the field unless their offsets coincide
    (probability 1/(HW)), so it is independent from frame to frame and, within a frame, from pixel to pixel;
    only the frames as wholes share values (one frame's noise recurs shifted in another). A frame then costs
    two integer draws instead of HW normal ones (with a realistic scene, a tenth of a trial).
    """

    def __init__(self, shape: tuple[int, int], sigma: float, rng: np.random.Generator) -> None:
        if sigma <= 0.0:
            raise VisionError(f"pixel_noise must be positive for a noise field, got {sigma}")
        H, W = shape
        self.shape, self.sigma = (H, W), float(sigma)
        self._field = np.empty((2 * H, 2 * W), np.float32)
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        cv2.randn(self._field, 0.5, self.sigma)
        self._field.setflags(write=False)

    def window(self, rng: np.random.Generator) -> NDArray[np.float32]:
        """One frame's noise (H, W), read-only: the field's window at an offset drawn from ``rng``."""
        H, W = self.shape
        y, x = rng.integers(0, (H, W))
        return self._field[y : y + H, x : x + W]


def expose(
    optical: NDArray[np.float32],
    pixel_noise: float,
    rng: np.random.Generator,
    response: NDArray[np.float32] | None = None,
    noise_field: NoiseField | None = None,
) -> NDArray[np.uint8]:
    """The sensor: an optical image (H, W) float32, grey levels, times ``response`` (if given), plus Gaussian
    noise of ``pixel_noise`` when > 0, rounded and saturated to uint8.

    The noise is a window of ``noise_field`` (of this σ and shape) if given, else a fresh draw seeded by one
    ``rng`` draw. ``optical`` is overwritten.
    """
    if pixel_noise < 0.0:
        raise VisionError(f"pixel_noise must be non-negative, got {pixel_noise}")
    if response is not None:
        optical *= response
    # +0.5 before truncation rounds to the nearest grey level (half up); clipping saturates at 0 and 255.
    if pixel_noise > 0.0 and noise_field is not None:
        if noise_field.shape != optical.shape or noise_field.sigma != pixel_noise:
            raise VisionError(f"noise_field is for shape {noise_field.shape} and σ {noise_field.sigma}, the frame "
                              f"{optical.shape} and {pixel_noise}")
        optical += noise_field.window(rng)
    elif pixel_noise > 0.0:
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        noise = np.empty_like(optical)
        cv2.randn(noise, 0.5, float(pixel_noise))
        optical += noise
    else:
        optical += 0.5
    np.clip(optical, 0.0, 255.0, out=optical)
    return optical.astype(np.uint8)


def render_optical(
    cam: CameraModel,
    spheres_K: ArrayLike,
    sphere_radius: float,
    ring_center_K: ArrayLike | None,
    ring_normal_K: ArrayLike,
    ring_radius: float,
    blur_px: float,
    exposure: Exposure = Exposure(),
    supersample: int = SUPERSAMPLE,
    background: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """The noise-free, unquantised image (H, W) float32 in grey levels: ``render_frame`` before noise and rounding.

    With blur, the features are composited on a grid FINE times finer than
    the pixels, blurred there and then averaged over each pixel, so the blur acts
    before the pixel integration as in a camera (blurring the pixel coverages
    instead would keep their sub-pixel sampling error, ≈ 0.01–0.02 px on the
    centroid of a 5 px² disc). ``supersample`` is the number of rays per pixel side
    on the features' edges (a multiple of FINE). ``background`` (H, W) float32:
    what lies behind the features instead of the uniform ``exposure.background``;
    the features are then drawn over it and only their difference from it is
    blurred (a textured background is already smooth at the pixel scale, and is
    not blurred twice inside the features' boxes).
    """
    spheres = np.asarray(spheres_K, dtype=float).reshape(-1, 3)
    if sphere_radius <= 0.0 or ring_radius <= 0.0 or blur_px < 0.0 or supersample < FINE or supersample % FINE:
        raise VisionError(
            f"need sphere_radius > 0, ring_radius > 0, blur_px >= 0, supersample a multiple of {FINE}; got "
            f"{sphere_radius}, {ring_radius}, {blur_px}, {supersample}"
        )
    fine = FINE if blur_px > 0.0 else 1
    layers: list[tuple[Box, Callable[[Box, int, int], Array], float]] = []  # far to near
    if ring_center_K is not None:
        box = ring_box(cam, ring_center_K, ring_normal_K, ring_radius)
        if box is not None:
            for radius, level in ((ring_radius, exposure.ring), (RING_INNER_RATIO * ring_radius, exposure.dot)):
                layers.append((box, partial(disc_coverage, cam, ring_center_K, ring_normal_K, radius), level))
    distance = np.linalg.norm(spheres - cam.p_KO, axis=-1)
    for i in np.argsort(-distance, kind="stable"):
        box = sphere_box(cam, spheres[i], sphere_radius)
        if box is not None:
            layers.append((box, partial(sphere_coverage, cam, spheres[i], sphere_radius), exposure.cue))
    W, H = cam.resolution
    if background is None:
        frame = np.full((H, W), exposure.background, dtype=np.float32)
    elif background.shape != (H, W):
        raise VisionError(f"background must have shape {(H, W)}, got {background.shape}")
    else:
        frame = background.astype(np.float32, copy=True)
    pad = math.ceil(4.0 * blur_px) + 1 if blur_px > 0.0 else 0
    for region in merge_boxes([_pad_box(box, pad, W, H) for box, _, _ in layers]):
        rx0, ry0, rx1, ry1 = region
        if background is None:
            base = np.full(((ry1 - ry0) * fine, (rx1 - rx0) * fine), exposure.background, dtype=np.float32)
        else:
            base = cv2.resize(frame[ry0:ry1, rx0:rx1], None, fx=fine, fy=fine, interpolation=cv2.INTER_NEAREST)
        canvas = base.copy()
        for box, cover, level in layers:
            if boxes_overlap(box, region):  # then inside it: regions are disjoint unions of padded boxes
                x0, y0, x1, y1 = box
                patch = canvas[(y0 - ry0) * fine : (y1 - ry0) * fine, (x0 - rx0) * fine : (x1 - rx0) * fine]
                patch += (cover(box, supersample // fine, fine) * (level - patch)).astype(np.float32)
        if background is not None:
            canvas -= base  # the features' difference from the background: only it is blurred
        if blur_px > 0.0:
            s = blur_px * fine
            canvas = cv2.GaussianBlur(canvas, (0, 0), sigmaX=s, sigmaY=s, borderType=cv2.BORDER_REPLICATE)
        means = cv2.resize(canvas, (rx1 - rx0, ry1 - ry0), interpolation=cv2.INTER_AREA)  # pixel means
        if background is None:
            frame[ry0:ry1, rx0:rx1] = means
        else:
            frame[ry0:ry1, rx0:rx1] += means
    return frame


def sphere_box(cam: CameraModel, center_K: ArrayLike, radius: float) -> Box | None:
    """Pixel box holding the image of a sphere (the image of its bounding cube), clipped; None if not imaged."""
    c = np.asarray(center_K, dtype=float)
    corners = c + radius * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return _image_box(cam, corners)


def ring_box(cam: CameraModel, center_K: ArrayLike, normal_K: ArrayLike, radius: float) -> Box | None:
    """Pixel box holding the image of a planar disc (the image of its circumscribed square), clipped; None if not imaged."""
    t1, t2 = _plane_axes(normal_K)
    c = np.asarray(center_K, dtype=float)
    corners = c + radius * np.array([s1 * t1 + s2 * t2 for s1 in (-1, 1) for s2 in (-1, 1)])
    return _image_box(cam, corners)


def sphere_coverage(
    cam: CameraModel, center_K: ArrayLike, radius: float, box: Box, supersample: int = SUPERSAMPLE, fine: int = 1
) -> Array:
    """Fraction (h·fine, w·fine) of each cell of ``box`` covered by the sphere's image (rays inside its silhouette cone).

    Cells are pixels split fine × fine; ``supersample`` rays per cell side on the edges.
    """
    cx, cy, cz = to_camera_frame(cam, center_K)
    r2 = cx * cx + cy * cy + cz * cz - radius * radius

    def inside(m: Array) -> NDArray[np.bool_]:
        x, y = m[..., 0], m[..., 1]
        dc = x * cx + y * cy + cz  # ray (x, y, 1) · centre
        return (dc > 0.0) & (dc * dc >= (x * x + y * y + 1.0) * r2)

    return _coverage(cam, box, inside, supersample, fine)


def disc_coverage(
    cam: CameraModel,
    center_K: ArrayLike,
    normal_K: ArrayLike,
    radius: float,
    box: Box,
    supersample: int = SUPERSAMPLE,
    fine: int = 1,
) -> Array:
    """Fraction (h·fine, w·fine) of each cell of ``box`` covered by the image of a planar disc (centre, normal in K; m)."""
    c = to_camera_frame(cam, center_K)
    nx, ny, nz = np.asarray(normal_K, dtype=float) @ cam.R_KC
    nc = nx * c[0] + ny * c[1] + nz * c[2]

    def inside(m: Array) -> NDArray[np.bool_]:
        x, y = m[..., 0], m[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = nc / (x * nx + y * ny + nz)  # depth of the ray's hit on the wall plane
        dx, dy, dz = t * x - c[0], t * y - c[1], t - c[2]
        return (t > 0.0) & (dx * dx + dy * dy + dz * dz <= radius * radius)

    return _coverage(cam, box, inside, supersample, fine)


def _coverage(cam: CameraModel, box: Box, inside: Callable[[Array], NDArray[np.bool_]], supersample: int, fine: int) -> Array:
    """Area fraction (h·fine, w·fine) of each cell of ``box`` whose rays satisfy ``inside``.

    ``inside`` takes undistorted normalised coordinates (..., 2), i.e. the rays
    (x, y, 1) in C. Adaptive: each cell is probed at its four corners; cells
    whose corners disagree, and their four side neighbours (a convex region can
    enter a cell between two corners only if it reaches into the neighbour across
    that side), are edge cells and get a regular ``supersample`` × ``supersample``
    grid of rays; the others are wholly in or out. Exact to the grid's resolution
    for convex image regions at least two cells across.
    """
    x0, y0, x1, y1 = box
    step = 1.0 / fine
    u = x0 - 0.5 + step * np.arange((x1 - x0) * fine + 1)  # cell corners
    v = y0 - 0.5 + step * np.arange((y1 - y0) * fine + 1)
    corners = inside(undistort_normalized(cam, _grid(u, v)))
    probes = np.stack([corners[:-1, :-1], corners[1:, :-1], corners[:-1, 1:], corners[1:, 1:]])
    full = probes.all(axis=0)
    edge = cv2.dilate((probes.any(axis=0) & ~full).astype(np.uint8), _CROSS) > 0
    coverage = full.astype(float)
    rows, cols = np.nonzero(edge)
    if rows.size:
        offsets = step * (np.arange(supersample) + 0.5) / supersample
        uv = np.stack([u[cols], v[rows]], axis=-1)[:, None, :] + _grid(offsets, offsets).reshape(1, -1, 2)
        coverage[rows, cols] = inside(undistort_normalized(cam, uv)).mean(axis=1)
    return coverage


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _grid(u: Array, v: Array) -> Array:
    """Pixel coordinates (len(v), len(u), 2) of the grid u × v (rows along v)."""
    return np.stack(np.broadcast_arrays(u[None, :], v[:, None]), axis=-1).astype(float)


def _plane_axes(normal: ArrayLike) -> tuple[Array, Array]:
    """Two orthonormal vectors spanning the plane normal to ``normal``."""
    n = np.asarray(normal, dtype=float)
    norm = np.linalg.norm(n)
    if not np.isfinite(norm) or norm == 0.0:
        raise VisionError(f"ring normal must be a finite non-zero vector, got {n}")
    n = n / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def _image_box(cam: CameraModel, corners_K: Array) -> Box | None:
    """Pixels (clipped to the frame, with a 1 px guard) spanned by the images of a convex body's corners."""
    if np.any(to_camera_frame(cam, corners_K)[:, 2] <= MIN_DEPTH):
        return None
    uv, _ = project(cam, corners_K)
    W, H = cam.resolution
    x0, y0 = np.floor(uv.min(axis=0) + 0.5).astype(int) - 1
    x1, y1 = np.floor(uv.max(axis=0) + 0.5).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    return (int(x0), int(y0), int(x1), int(y1)) if x0 < x1 and y0 < y1 else None


def _pad_box(box: Box, pad: int, W: int, H: int) -> Box:
    x0, y0, x1, y1 = box
    return max(x0 - pad, 0), max(y0 - pad, 0), min(x1 + pad, W), min(y1 + pad, H)


def merge_boxes(boxes: list[Box]) -> list[Box]:
    """Disjoint boxes covering the union of ``boxes`` (overlapping ones merged into their bounding box)."""
    merged = list(boxes)
    changed = True
    while changed:
        changed = False
        for i in range(len(merged)):
            for j in range(i + 1, len(merged)):
                a, b = merged[i], merged[j]
                if boxes_overlap(a, b):
                    merged[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    del merged[j]
                    changed = True
                    break
            if changed:
                break
    return merged


def boxes_overlap(a: Box, b: Box) -> bool:
    """Whether two pixel boxes [x0, x1) × [y0, y1) share a pixel."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
