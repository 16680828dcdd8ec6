"""The detector: sub-pixel cue and target centroids in any 8-bit frame (OpenCV).

The detector knows the *appearance* of the features, not how the frame was
drawn: cues are bright round blobs on a darker background; the target marker is
a dark blob whose centre is bright (a dark ring around a bright dot). Grey
(H, W) or colour (H, W, 3|4) uint8 frames are accepted (colour: the rounded
mean of the first three channels, so the channel order does not matter).

Steps (image coordinates (u, v) = (column, row) in px, integers at pixel centres):

1. **Noise and threshold.** The sensor noise σ is estimated from horizontal
   pixel differences (median absolute deviation over every 32nd row); the
   candidate threshold is T = max(threshold_sigma·σ, min_contrast) grey levels.
2. **Background: the surround.** A closing of the opening by a square a little
   wider than the largest feature image (``max_feature_radius_px``) removes
   every feature and keeps edges, wide stripes and shading: contrast is
   measured against each feature's immediate surround, and a feature touching
   an edge stands apart from it.
3. **Regions.** When tracking (both predictions given) only windows around the
   predictions are searched. Otherwise, on COARSE× smaller images (block means
   for bright blobs, block minima for dark ones) pixels standing out from their
   background by T/2 and by ``texture_sigma`` × the local texture's robust σ
   mark the regions worth a look; components too large or too thin for a
   feature (edges, lines) are dropped unless a part above half their peak is
   feature-shaped. Each becomes a padded box at full resolution.
4. **Components and centroid.** In each region the pixels brighter (darker)
   than the background by T (raised to ``texture_sigma`` × the region's texture
   σ) form bright (dark) 8-connected components; a bright component that falls
   apart above half its peak (touching cues, a cue on a fainter line) is split.
   Each blob is refined in a window of its bounding box plus ``margin_px``:
   weights w = max(s − t, 0), t = weight_fraction·T, with s the contrast (for a
   bright blob rescaled to its coverage (I − bg)/(L − bg) with each pixel's own
   background, so an uneven surround does not pull it; |contrast| for a dark
   one, so the marker's bright centre counts too), on the blob's own and on
   unlabelled pixels. The centroid is the w-weighted mean; the weights vanish
   continuously at the blob's edge (little pixel locking). A resolved marker
   reports its centre's image from the coverages of its disc and of its dot
   (``_marker_centre``), against the plane of the wall's grey levels around it.
5. **Target.** Whole dark blobs of contrast ≥ ``min_contrast``, aspect ≤
   ``max_target_aspect``, filled like a disc (``target_fill``), whose centre is
   brighter than −target_centre_ratio × their darkness and which, once
   resolved (``resolved_target_px``), hold exactly one bright dot of the
   marker's proportions (``target_dot_ratio``). It must be the only one in the
   frame (no prediction) or within ``target_gate_px`` (prediction), where a
   resolved one with its dot tested outranks unresolved ones, and an unresolved
   one with a dot of those proportions seen outranks those without: two
   candidates of the same rank leave the target missing. A marker overlapped by
   another bright blob of feature size (a cue in front of it), or whose dot and
   disc are not concentric (``max_eccentricity``), is reported missing.
6. **Cues.** Bright blobs not more elongated than ``max_aspect``, filled like a
   disc (``min_fill``–``max_fill``), not cut by the frame (or region) edge, and
   not at the centre of a dark blob (its dot). With predictions: optimal assignment (Hungarian)
   of blobs to predictions within each cue's gate (``cue_gates_px`` or
   ``gate_px``) and of its expected size (``cue_radii_px``); a blob within ``gate_px`` of two predictions, one of which got no
   blob, could be either cue and is given to neither. Without predictions the cues
   lie along the link in a known order, so M blobs are accepted only if they are
   the *only* chain among the candidates: ordered along their principal axis, none
   farther than ``chain_perpendicular`` × length from it, consecutive gaps at least
   ``chain_min_gap`` × length, radii within ``chain_size_ratio``, contrasts
   within ``chain_peak_ratio`` of each other and of the brightest candidate, the
   chain no longer than ``chain_max_span_radii`` mean cue radii; the tip end is
   the one along ``tip_direction_uv``. Otherwise all cues are reported missing.

Missing features are NaN. Perspective: the centroid of a sphere's image is not
the image of its centre; ``correct_sphere_offsets`` maps centroids to projected
centres given the silhouette half-angle (``sphere_half_angle`` from a distance,
``sphere_half_angle_from_size`` from the blob's measured radius).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from ncsm.sensors.camera import CameraModel, project, undistort_normalized
from ncsm.sensors.vision import OCCLUSION_OVERLAP_PX  # one rule for both imagers
from ncsm.vision.render import Box, VisionError, merge_boxes

Array = NDArray[np.float64]

COARSE = 4  # block size of the coarse image on which candidates are located
LINE_FILL = 0.3  # a coarse component filling less of its bounding box is a line or an edge, not a blob
# Marker design rule (docs/vision.md §7): a marker whose outer radius images to MARKER_MIN_RADIUS_PX or more is
# found when tracked in ≥ 90 % of frames in either scene (misses are reported, never guessed), 95 % of them within
# MARKER_PRECISION_PX of B's projection. The default marker (26 mm) meets it over the default working range with
# 22 % to spare at its far corner (4.87 px; tests/test_vision_backgrounds.py); at 3 px the realistic scene's texture
# hides it in ≈ 40 % of frames.
MARKER_MIN_RADIUS_PX = 4.0
MARKER_DOT_RATIO = 0.5  # the marker's design: radius of its bright dot / its outer radius
MARKER_EDGE_PX = 2  # how far a resolved marker's dot's blurred edge reaches into its ring (< ring width 2.5 px)
MARKER_PRECISION_PX = 0.25
MAX_RESCALE = 4.0  # largest rescaling of a bright blob's contrast (where its surround is nearly as bright)
MAD_SIGMA = 1.4826  # σ of a normal distribution per median absolute deviation


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds and gates of ``detect`` (px and grey levels)."""

    threshold_sigma: float = 5.0  # candidate threshold in units of the estimated noise σ
    min_contrast: float = 12.0  # grey levels: floor of the candidate threshold
    weight_fraction: float = 0.5  # centroid weights: contrast minus this × the candidate threshold
    max_feature_radius_px: float = 24.0  # largest cue or marker image radius (26 mm at 1.08 m; B ends ≥ 1.1 m off: 23.3 px)
    min_fill: float = 0.6  # cues: least area above half peak / area of the ellipse of the weighted second moments
    max_fill: float = 1.6  # cues: largest such ratio (a uniform disc: ≈ 1; a ring, a cross or an L: far off)
    min_target_radius_px: float = 1.0  # target: smallest equivalent radius of the dark annulus
    texture_sigma: float = 3.0  # threshold ≥ this × the local texture's robust σ (contrast against the surround)
    margin_px: int = 3  # refinement window margin beyond a component's bounding box
    min_area_px: int = 4  # smallest component kept
    max_aspect: float = 1.4  # cues: largest ratio of the principal axes (a sphere image: ≤ 1/cos θ ≈ 1.3 at the corners)
    max_target_aspect: float = 2.0  # target: a circle seen obliquely is an ellipse (2: 60° off the wall's normal)
    target_fill: tuple[float, float] = (0.6, 1.5)  # target: least and largest fill (the marker: 0.7–1.1 at 2–6 m)
    target_centre_ratio: float = 0.75  # target centre must be brighter than −ratio × its darkness (a dark disc: −1)
    target_dot_ratio: tuple[float, float] = (0.4, 0.8)  # dot radius / annulus radius (marker: 0.58), when resolved:
    resolved_target_px: float = 5.0  # annulus radius from which the dot's proportion is tested
    # A resolved marker's dot and disc are concentric but for perspective (measured ≤ 0.45 px at 20.6 px radius,
    # 0.022 × radius); farther apart, something bright lies over it and it is reported missing.
    max_eccentricity: tuple[float, float] = (0.2, 0.03)  # px + fraction of the radius
    gate_px: float = 10.0  # cue gate around a prediction
    target_gate_px: float = 40.0  # target gate around a prediction
    tip_direction_uv: tuple[float, float] = (0.0, -1.0)  # rough image direction from the first cue to the last
    chain_perpendicular: float = 0.15  # geometric association: largest distance from the chain axis / length
    chain_min_gap: float = 0.2  # geometric association: smallest gap between consecutive cues / length
    chain_size_ratio: float = 1.5  # geometric association: largest ratio of cue radii
    chain_peak_ratio: float = 2.5  # geometric association: largest ratio of cue contrasts (the cues are alike)
    # Geometric association: largest chain length / mean cue image radius (``chain_span_radii`` of the arm's cue
    # layout; the default, none, accepts any): three wall decals far apart are not the arm's cues.
    chain_max_span_radii: float = math.inf
    max_chain_candidates: int = 10  # geometric association: blobs of largest flux considered


DEFAULT_CONFIG = DetectorConfig()
CHAIN_SPAN_SLACK = 1.5  # ``chain_span_radii``: perspective (the cues' depths differ) and blur on the cues' radii


def chain_span_radii(cues_L: ArrayLike, cue_radius: float) -> float:
    """The largest image length of the cue chain in mean cue image radii, for cues at ``cues_L`` (M, 3) m in the
    link frame of radius ``cue_radius`` m: their largest distance apart / radius (the image of a length at the
    cues' depth is at most that of the same length facing the camera), times CHAIN_SPAN_SLACK."""
    p = np.asarray(cues_L, dtype=float).reshape(-1, 3)
    span = float(np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1).max())
    return CHAIN_SPAN_SLACK * span / cue_radius


@dataclass(frozen=True)
class Blob:
    """One connected component above threshold, refined. Contrasts in grey levels, lengths in px."""

    uv: Array  # (2,) weighted centroid
    polarity: int  # +1 brighter than the background, −1 darker
    flux: float  # sum of the centroid weights (grey levels · px²)
    peak: float  # largest 3×3-mean contrast in the blob's polarity (≥ 0)
    radius_px: float  # equivalent radius of the area above half the peak
    aspect: float  # ratio of the principal axes of the weighted second moments (≥ 1)
    fill: float  # area above half the peak / π · 4√(λ1 λ2) of the weighted second moments (uniform disc ≈ 1)
    centre_contrast: float  # signed I − background at the centroid (3×3 mean)
    box: Box  # component bounding box [x0, x1) × [y0, y1)
    truncated: bool  # touches the frame or search-region edge
    eccentricity_px: float = 0.0  # a resolved marker: its dot's centroid from its disc's (0 when not measured)


@dataclass(frozen=True)
class Detection:
    """What ``detect`` found in one frame. NaN / −1 where a feature is missing.

    cues_uv (M, 2) and target_uv (2,) px; cue_blobs (M,) and target_blob index
    ``blobs`` (every candidate found); the predictions used (NaN when none) and
    the estimated noise σ (grey levels) are kept for drawing and diagnostics.
    """

    cues_uv: Array
    target_uv: Array
    cue_blobs: tuple[int, ...]
    target_blob: int
    blobs: tuple[Blob, ...]
    predicted_cues_uv: Array
    predicted_target_uv: Array
    noise_sigma: float

    @property
    def cues_radius_px(self) -> Array:
        """(M,) equivalent radius of each detected cue's blob, NaN where missing."""
        return np.array([self.blobs[i].radius_px if i >= 0 else np.nan for i in self.cue_blobs])


def detect(
    image: ArrayLike,
    n_cues: int,
    predicted_cues_uv: ArrayLike | None = None,
    predicted_target_uv: ArrayLike | None = None,
    config: DetectorConfig = DEFAULT_CONFIG,
    cue_gates_px: ArrayLike | None = None,
    cue_radii_px: ArrayLike | None = None,
) -> Detection:
    """Detect the ``n_cues`` cues (in link order) and the target marker in an 8-bit frame.

    predicted_cues_uv (n_cues, 2) px gates the cue association (a NaN row: that
    cue is not looked for); None: the cues are associated by their chain geometry.
    cue_gates_px (n_cues,) overrides ``config.gate_px`` per cue (a tracker widens
    the gate of a cue it has not seen for a while); cue_radii_px (n_cues,) the
    image radius each cue is expected to have (NaN: any): a blob more than
    ``chain_size_ratio`` times larger or smaller is not that cue (a fragment of two
    merged cues is not one of them). predicted_target_uv (2,) px
    gates the target. With both predictions only windows around them are
    searched (each gate plus the largest feature radius); otherwise the whole
    frame. Raises VisionError on a bad frame or shape.
    """
    grey = as_grey(image)
    pred_cues = _prediction(predicted_cues_uv, (n_cues, 2), "predicted_cues_uv", allow_nan=True)
    pred_target = _prediction(predicted_target_uv, (2,), "predicted_target_uv", allow_nan=False)
    gates = np.full(n_cues, config.gate_px) if cue_gates_px is None else np.asarray(cue_gates_px, dtype=float)
    if gates.shape != (n_cues,):
        raise VisionError(f"cue_gates_px must have shape ({n_cues},), got {gates.shape}")
    radii = np.full(n_cues, np.nan) if cue_radii_px is None else np.asarray(cue_radii_px, dtype=float)
    if radii.shape != (n_cues,):
        raise VisionError(f"cue_radii_px must have shape ({n_cues},), got {radii.shape}")
    sigma = estimate_noise(grey)
    threshold = max(config.threshold_sigma * sigma, config.min_contrast)
    if pred_cues is not None and pred_target is not None:  # tracking: only the gates need looking at
        regions = _windows(grey.shape, pred_cues, gates, pred_target, config)
    else:
        regions = _regions(grey, threshold, config)
    blobs = tuple(b for region in regions for b in _find_blobs(grey, region, threshold, config))
    target_blob, dots = _choose_target(blobs, pred_target, config)
    candidates = [i for i, b in enumerate(blobs) if i not in dots and _is_cue(b, config)]
    if pred_cues is not None:
        cue_blobs = _assign(blobs, candidates, pred_cues, gates, config.gate_px, radii, config.chain_size_ratio)
    else:
        cue_blobs = _chain(blobs, candidates, n_cues, config)
    cues_uv = np.array([blobs[i].uv if i >= 0 else (np.nan, np.nan) for i in cue_blobs], dtype=float).reshape(n_cues, 2)
    target_uv = blobs[target_blob].uv.copy() if target_blob >= 0 else np.full(2, np.nan)
    return Detection(
        cues_uv=cues_uv,
        target_uv=target_uv,
        cue_blobs=tuple(int(i) for i in cue_blobs),
        target_blob=target_blob,
        blobs=blobs,
        predicted_cues_uv=np.full((n_cues, 2), np.nan) if pred_cues is None else pred_cues,
        predicted_target_uv=np.full(2, np.nan) if pred_target is None else pred_target,
        noise_sigma=sigma,
    )


def as_grey(image: ArrayLike) -> NDArray[np.uint8]:
    """A uint8 frame (H, W) or (H, W, 3|4) as grey levels uint8 (H, W); colour → rounded mean of the first three channels."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise VisionError(f"frame must be 8-bit (uint8), got {a.dtype}")
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[2] in (3, 4):
        return cv2.transform(np.ascontiguousarray(a[..., :3]), np.full((1, 3), 1.0 / 3.0))
    raise VisionError(f"frame must be (H, W) or (H, W, 3|4), got shape {a.shape}")


def estimate_noise(grey: NDArray[np.uint8]) -> float:
    """Sensor noise σ (grey levels): MAD of horizontal differences over every 32nd row, / √2."""
    rows = grey[::32].astype(np.int16)
    return MAD_SIGMA * _mad(rows[:, 1:] - rows[:, :-1])[1] / math.sqrt(2.0)


def _median_of_integers(a: NDArray[np.integer]) -> float:
    """The median of an integer array, exactly (``np.median``'s value), by counting: O(n) where sorting is not."""
    lo = int(a.min())
    cumulative = np.cumsum(np.bincount((a - lo).ravel()))
    n = int(cumulative[-1])
    lower, upper = np.searchsorted(cumulative, [(n - 1) // 2 + 1, n // 2 + 1])
    return lo + 0.5 * float(lower + upper)


def _mad(a: NDArray[np.integer]) -> tuple[float, float]:
    """The median of an integer array and the median absolute deviation from it, exactly (half-integers at most)."""
    median = _median_of_integers(a)
    twice = round(2.0 * median)
    return median, 0.5 * _median_of_integers(np.abs(2 * a.astype(np.int32) - twice))


def sphere_half_angle(radius_m: ArrayLike, distance_m: ArrayLike) -> Array:
    """Half-angle (rad) of a sphere's silhouette cone: asin(R / D), D the distance from the optical centre."""
    return np.arcsin(np.asarray(radius_m, dtype=float) / np.asarray(distance_m, dtype=float))


def sphere_half_angle_from_size(cam: CameraModel, uv: ArrayLike, radius_px: ArrayLike) -> Array:
    """Half-angle (rad) of a sphere's silhouette from the equivalent radius √(ab) (px) of its image at ``uv``.

    The image of a sphere of half-angle β whose centre is θ off the optical axis
    is an ellipse with √(ab) ≈ f sin β / cos^{3/2} θ (small β); distortion ignored.
    """
    m = undistort_normalized(cam, uv)
    cos_theta = 1.0 / np.sqrt(1.0 + np.sum(m * m, axis=-1))
    return np.arcsin(np.clip(np.asarray(radius_px, dtype=float) * cos_theta**1.5 / cam.focal_px, 0.0, 1.0))


def correct_sphere_offsets(cam: CameraModel, uv: ArrayLike, half_angle: ArrayLike) -> Array:
    """Projected sphere centres (..., 2) px from the centroids ``uv`` of their images.

    Exact for the pinhole: the silhouette cone of half-angle β around a centre
    θ off the optical axis cuts the image plane in an ellipse whose centre (its
    area centroid) lies radially at tan θ_e = ½(tan(θ + β) + tan(θ − β)) in
    normalised coordinates, i.e. sin 2θ = tan θ_e (cos 2θ + cos 2β), solved for θ:
    2θ = atan(tan θ_e) + asin(tan θ_e cos 2β / √(1 + tan² θ_e)). With radial
    distortion the correction is applied in undistorted coordinates (approximate).
    """
    m = undistort_normalized(cam, uv)
    rho = np.sqrt(np.sum(m * m, axis=-1))
    cos2b = np.cos(2.0 * np.asarray(half_angle, dtype=float))
    theta = 0.5 * (np.arctan(rho) + np.arcsin(rho * cos2b / np.sqrt(1.0 + rho * rho)))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(rho > 0.0, np.tan(theta) / rho, 1.0)
    m_c = m * scale[..., None]
    p_C = np.concatenate([m_c, np.ones((*m_c.shape[:-1], 1))], axis=-1)
    return project(cam, p_C @ cam.R_KC.T + cam.p_KO)[0]


# ---------------------------------------------------------------- internals


def _prediction(p: ArrayLike | None, shape: tuple[int, ...], name: str, allow_nan: bool) -> Array | None:
    """A prediction as a float array of ``shape``: finite, or (if allowed) with whole rows NaN; None passes."""
    if p is None:
        return None
    a = np.array(p, dtype=float)
    if a.shape != shape:
        raise VisionError(f"{name} must have shape {shape}, got {a.shape}")
    nan = np.isnan(a)
    partial_rows = nan.any(axis=-1) & ~nan.all(axis=-1)
    if np.isinf(a).any() or partial_rows.any() or (nan.any() and not allow_nan):
        raise VisionError(f"{name} must be finite{' (or NaN in whole rows)' if allow_nan else ''}, got {a.tolist()}")
    return a


def _structuring(diameter: int) -> NDArray[np.uint8]:
    return cv2.getStructuringElement(cv2.MORPH_RECT, (diameter, diameter))


def _background(image: NDArray[np.uint8] | NDArray[np.float32], diameter: int) -> NDArray[np.uint8] | NDArray[np.float32]:
    """Everything but the features: closing of the opening, by a square of side ``diameter`` px (separable: fast).

    The opening removes bright blobs narrower than the square, the closing dark
    ones (and a marker's bright centre with its ring); edges (monotone steps,
    blurred or not), lines wider than the square and slow shading pass
    unchanged, so a feature's contrast is against its immediate surround and a
    feature touching an edge stands apart from it.
    """
    se = _structuring(diameter)
    opened = cv2.morphologyEx(image, cv2.MORPH_OPEN, se, borderType=cv2.BORDER_REPLICATE)
    return cv2.morphologyEx(opened, cv2.MORPH_CLOSE, se, borderType=cv2.BORDER_REPLICATE)


def _feature_diameter(config: DetectorConfig, scale: float = 1.0) -> int:
    """Odd disc diameter (px at 1/scale) just wider than the largest feature image."""
    return int(2.0 * config.max_feature_radius_px / scale + 3.0) | 1


def _regions(grey: NDArray[np.uint8], threshold: float, config: DetectorConfig) -> list[Box]:
    """Disjoint boxes around the feature-sized things that differ from their surround.

    Found on COARSE× smaller images (block means for bright blobs: they keep a
    blob's contrast and cut the noise by COARSE; block minima for dark ones, so
    a small marker's bright centre does not cancel its ring) against their morphological background
    (``_background``) at half the fine threshold; a component larger than
    twice the background's square, or filling less than LINE_FILL of its
    bounding box, is an edge, a stripe or a line, not a feature. The
    threshold is at least ``texture_sigma`` × the robust σ of the contrast
    around each pixel (median of its magnitude over twice the disc), so a
    texture's grain does not count as features.
    """
    H, W = grey.shape
    h, w = H // COARSE, W // COARSE
    top = grey[: h * COARSE, : w * COARSE]
    means = cv2.resize(top, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    minima = cv2.erode(top, np.ones((COARSE, COARSE), np.uint8), anchor=(0, 0))[::COARSE, ::COARSE].astype(np.float32)
    k = _feature_diameter(config, COARSE)
    pad = 2 * config.margin_px + COARSE
    boxes = []
    for mask, contrast in (_standing_out(means, k, 1, threshold, config), _standing_out(minima, k, -1, threshold, config)):
        # Each polarity apart (a cue on a dark line is not part of the line); a component too large or too thin
        # for a feature is looked at again above half its peak (cues on a fainter bright line or stripe).
        for x, y, bw, bh in _blob_boxes(mask, contrast, k, split=True):
            p = pad + COARSE * max(bw, bh)  # a part above half the peak: its blob reaches about as far again
            boxes.append((max(COARSE * x - p, 0), max(COARSE * y - p, 0), min(COARSE * (x + bw) + p, W),
                          min(COARSE * (y + bh) + p, H)))
    return _union_boxes(boxes, W, H)


def _blob_boxes(mask: NDArray[np.uint8], contrast: NDArray[np.float32], k: int, split: bool) -> list[tuple[int, int, int, int]]:
    """(x, y, w, h) of the components of ``mask`` shaped like a feature: at most 2k across, not a thin line;
    with ``split``, the feature-shaped parts above half its peak of each component that is not."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    out = []
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if max(bw, bh) <= 2 * k and (max(bw, bh) <= 2 or area >= LINE_FILL * bw * bh):
            out.append((x, y, bw, bh))
        elif split:
            comp = labels[y : y + bh, x : x + bw] == i
            c = contrast[y : y + bh, x : x + bw]
            top = (comp & (c > 0.5 * float(c[comp].max()))).astype(np.uint8)
            out += [(x + px, y + py, pw, ph) for px, py, pw, ph in _blob_boxes(top, c, k, split=False)]
    return out


def _union_boxes(boxes: list[Box], W: int, H: int) -> list[Box]:
    """Disjoint boxes covering ``boxes``: the bounding boxes of their 4-connected unions, again until none
    overlap, in the raster order of each union's first pixel (as labelling the boxes' pixels would give).

    Two boxes' pixels are 4-connected when they overlap along one axis and overlap or abut along the other;
    the unions are the connected components of that graph (the boxes lie inside the W × H frame).
    """
    while len(boxes) > 1:
        b = np.array(boxes)
        x0, y0, x1, y1 = (b[:, i] for i in range(4))
        cols = (x0[:, None] < x1[None, :]) & (x0[None, :] < x1[:, None])
        rows = (y0[:, None] < y1[None, :]) & (y0[None, :] < y1[:, None])
        cols_touch = (x0[:, None] <= x1[None, :]) & (x0[None, :] <= x1[:, None])
        rows_touch = (y0[:, None] <= y1[None, :]) & (y0[None, :] <= y1[:, None])
        n, label = _components((cols & rows_touch) | (rows & cols_touch))
        # Raster order of the unions' first pixels: a union's is that of its earliest box (by top row, then left).
        raster = label[np.lexsort((x0, y0))]
        rank = np.empty(n, int)
        rank[raster[np.sort(np.unique(raster, return_index=True)[1])]] = np.arange(n)
        lo, hi = np.full((n, 2), W + H), np.full((n, 2), -1)
        np.minimum.at(lo, rank[label], b[:, :2])
        np.maximum.at(hi, rank[label], b[:, 2:])
        merged = [(int(a), int(c), int(d), int(e)) for (a, c), (d, e) in zip(lo, hi, strict=True)]
        if n == len(boxes):
            return merged
        boxes = merged
    return boxes


def _components(adjacent: NDArray[np.bool_]) -> tuple[int, NDArray[np.int64]]:
    """Number of connected components of the graph with symmetric adjacency matrix ``adjacent`` (n, n), and each
    node's component (0 … n−1, by smallest node), by union–find over its edges."""
    parent = list(range(len(adjacent)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(adjacent, 1)), strict=True):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(i) for i in range(len(parent))])
    uniq, label = np.unique(roots, return_inverse=True)
    return len(uniq), label


def _windows(shape: tuple[int, ...], cues: Array, gates: Array, target: Array, config: DetectorConfig) -> list[Box]:
    """Disjoint boxes around each finite prediction: its gate plus the largest feature radius and the margin."""
    H, W = shape
    boxes = []
    for (u, v), gate in [*zip(cues, gates, strict=True), (target, config.target_gate_px)]:
        if np.isfinite(u) and np.isfinite(v):
            half = gate + config.max_feature_radius_px + config.margin_px
            x0, y0 = max(int(np.floor(u - half)), 0), max(int(np.floor(v - half)), 0)
            x1, y1 = min(int(np.ceil(u + half)) + 1, W), min(int(np.ceil(v + half)) + 1, H)
            if x0 < x1 and y0 < y1:
                boxes.append((x0, y0, x1, y1))
    return merge_boxes(boxes)


def _standing_out(
    coarse: NDArray[np.float32], k: int, polarity: int, threshold: float, config: DetectorConfig
) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """Coarse pixels of ``polarity`` contrast above ½ threshold and above ``texture_sigma`` × the local texture's σ,
    and that contrast (polarity-signed, against the local median)."""
    contrast = polarity * (coarse - _background(coarse, k))
    window = min(2 * k + 1, 255)
    level = cv2.medianBlur(np.clip(contrast + 128.5, 0.0, 255.0).astype(np.uint8), window).astype(np.float32) - 128.0
    contrast -= level  # against the local median of the contrast: the background's noise bias out
    texture = cv2.medianBlur(np.clip(np.abs(contrast) + 0.5, 0.0, 255.0).astype(np.uint8), window).astype(np.float32)
    return (contrast > np.maximum(0.5 * threshold, config.texture_sigma * MAD_SIGMA * texture)).astype(np.uint8), contrast


def _find_blobs(grey: NDArray[np.uint8], region: Box, threshold: float, config: DetectorConfig) -> list[Blob]:
    """Refined bright and dark components of ``grey`` inside ``region``, against its morphological background.

    The background is computed on the region grown by the disc's diameter (so it
    sees each feature's surround) and subtracted; everything after works on
    that difference, with the threshold raised to ``texture_sigma`` × the robust σ
    of the difference over that window when the surround is textured.
    """
    x0, y0, x1, y1 = region
    H, W = grey.shape
    k = _feature_diameter(config)
    gx0, gy0, gx1, gy1 = max(x0 - k, 0), max(y0 - k, 0), min(x1 + k, W), min(y1 + k, H)
    grown = grey[gy0:gy1, gx0:gx1]
    difference = grown.astype(np.int16) - _background(grown, k)  # exact integers: their medians by counting
    bias, spread = _mad(difference)  # the background's residual bias (its extrema of noise), the texture's MAD
    contrast = difference.astype(np.float32) - np.float32(bias)
    threshold = max(threshold, config.texture_sigma * MAD_SIGMA * spread)
    diff = contrast[y0 - gy0 : y1 - gy0, x0 - gx0 : x1 - gx0]
    raw = grown[y0 - gy0 : y1 - gy0, x0 - gx0 : x1 - gx0].astype(np.float32)
    blobs = []
    bright = (np.zeros(0, np.int32), np.zeros((1, 5), np.int32))
    for polarity in (1, -1):
        n, labels, stats, _ = cv2.connectedComponentsWithStats((polarity * diff > threshold).astype(np.uint8), connectivity=8)
        if polarity > 0:
            bright = (labels, stats)
        else:
            labels = _guard_bright(labels, stats, *bright)
        h, w = labels.shape
        m = config.margin_px + 1
        for i in range(1, n):
            bx, by, bw, bh, area = (int(v) for v in stats[i])
            if area < config.min_area_px:
                continue
            # The component's window (bounding box + margin): all that its refinement reads.
            cx0, cy0, cx1, cy1 = max(bx - m, 0), max(by - m, 0), min(bx + bw + m, w), min(by + bh + m, h)
            crop, crop_labels = diff[cy0:cy1, cx0:cx1], labels[cy0:cy1, cx0:cx1]
            window = (x0 + cx0, y0 + cy0, x0 + cx1, y0 + cy1)
            parts = _split(crop, crop_labels, i, config) if polarity > 0 else None
            for lab, j, level in parts or [(crop_labels, i, config.weight_fraction * threshold)]:
                blob = _refine(crop, raw[cy0:cy1, cx0:cx1], lab, j, window, polarity, level, config)
                if blob is not None:  # cut by the frame or the search region, not by the crop
                    bx0, by0, bx1, by1 = blob.box
                    blobs.append(replace(blob, truncated=bx0 == x0 or by0 == y0 or bx1 == x1 or by1 == y1))
    return blobs


GUARD = -2  # label of the pixels a dark blob's refinement ignores: the light of a bright blob beside it
GUARD_PX = 2  # how far beyond a bright blob's thresholded pixels its blurred light still reaches
SYMMETRY_PASSES = 2  # iterations of the marker's centroid without the reflection of a neighbour's guarded light


def _guard_bright(dark: NDArray[np.int32], dark_stats: NDArray[np.int32], bright: NDArray[np.int32],
                  bright_stats: NDArray[np.int32]) -> NDArray[np.int32]:
    """The dark label map with the unlabelled pixels within GUARD_PX of a bright component labelled GUARD, except
    for bright components inside a dark one's box (a marker's own bright centre): a cue beside the marker then
    neither adds its light to the marker's weights nor sets its window's background. ``*_stats``: OpenCV's
    component statistics (row 0 the background)."""
    lo_d, hi_d = dark_stats[1:, None, :2], dark_stats[1:, None, :2] + dark_stats[1:, None, 2:4]  # (dark, 1, 2)
    lo_b, hi_b = bright_stats[None, :, :2], bright_stats[None, :, :2] + bright_stats[None, :, 2:4]  # (1, bright, 2)
    inside = np.all((lo_d <= lo_b) & (hi_b <= hi_d), axis=-1).any(axis=0)  # per bright component
    outside = ~inside
    outside[0] = False  # the background
    if not outside.any():
        return dark
    near = cv2.dilate(outside[bright].astype(np.uint8), _structuring(2 * GUARD_PX + 1)) > 0
    return np.where(near & (dark == 0), GUARD, dark).astype(np.int32)


def _centroid(weights: Array, xx: Array, yy: Array, guarded: NDArray[np.bool_] | None = None) -> tuple[float, float]:
    """The centroid (px, the window's pixel grid ``xx``, ``yy``) of ``weights`` (positive flux); with ``guarded``,
    without the point reflections of the guarded pixels through it.

    The guarded pixels (a bright neighbour's light) carry no weight, so the marker's side next to the neighbour
    is missing from its weights and the centroid moves away from it; leaving out the opposite side too restores
    the central symmetry of the marker's image (an ellipse), whose centre is then unchanged (SYMMETRY_PASSES
    iterations from the plain centroid).
    """
    flux = float(weights.sum())
    cu, cv = float((weights * xx).sum() / flux), float((weights * yy).sum() / flux)
    if guarded is None or not guarded.any():
        return cu, cv
    h, w = guarded.shape
    y0, x0 = int(yy[0, 0]), int(xx[0, 0])
    for _ in range(SYMMETRY_PASSES):
        qy, qx = np.rint(2.0 * cv - yy).astype(int) - y0, np.rint(2.0 * cu - xx).astype(int) - x0
        seen = (qy >= 0) & (qy < h) & (qx >= 0) & (qx < w)
        mirrored = np.zeros_like(guarded)
        mirrored[seen] = guarded[qy[seen], qx[seen]]
        kept = np.where(mirrored, 0.0, weights)
        flux = float(kept.sum())
        if flux <= 0.0:
            break
        cu, cv = float((kept * xx).sum() / flux), float((kept * yy).sum() / flux)
    return cu, cv


def _split(
    sub: NDArray[np.float32], labels: NDArray[np.int32], label: int, config: DetectorConfig
) -> list[tuple[NDArray[np.int32], int, float]] | None:
    """Touching cues, or a cue on a fainter bright line: the parts of bright component ``label`` above half its
    peak, if there are several or one of less than half its area; else None.

    Half the peak above the background around the component (its window's border
    median). Returns (label map, label, weight threshold) per part; in each map
    the other parts and every other component are excluded (−1 or their label).
    """
    comp = labels == label
    ys, xs = np.nonzero(comp)
    m = config.margin_px
    win = sub[max(ys.min() - m, 0) : ys.max() + m + 1, max(xs.min() - m, 0) : xs.max() + m + 1]
    base = float(np.median(_border(win)))
    level = 0.5 * (float(sub[comp].max()) - base)
    n, parts, stats, _ = cv2.connectedComponentsWithStats((comp & (sub - base > level)).astype(np.uint8), connectivity=8)
    big = [k for k in range(1, n) if stats[k, 4] >= config.min_area_px]
    if not big or (len(big) == 1 and stats[big[0], 4] > 0.5 * np.count_nonzero(comp)):
        return None  # one blob, not one on a fainter line or stripe that it would otherwise be measured with
    merged = np.where(comp, parts, -1).astype(np.int32)
    return [(merged, k, level) for k in big]


def _border(a: NDArray) -> NDArray:
    """The pixels on the edge of a 2-D window."""
    return np.concatenate([a[0], a[-1], a[1:-1, 0], a[1:-1, -1]])


def _border_plane(win: NDArray, usable: NDArray[np.bool_], level: float) -> NDArray:
    """The plane a + b·x + c·y (grey levels over the window's pixels) fitted to its usable border pixels.

    Robust to a feature crossing the border: pixels farther than 3 robust σ (at least 1 grey level) from a
    first least-squares fit are left out of the second. Too few pixels: the flat ``level``.
    """
    h, w = win.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    on = np.zeros((h, w), bool)
    on[0], on[-1], on[:, 0], on[:, -1] = True, True, True, True
    on &= usable
    if np.count_nonzero(on) < 12:
        return np.full((h, w), level)
    A = np.stack([np.ones(np.count_nonzero(on)), xx[on], yy[on]], axis=1)
    values = win[on].astype(float)
    coef = np.linalg.lstsq(A, values, rcond=None)[0]
    residual = values - A @ coef
    keep = np.abs(residual) <= max(3.0 * MAD_SIGMA * float(np.median(np.abs(residual))), 1.0)
    if np.count_nonzero(keep) < 12:
        return np.full((h, w), level)
    coef = np.linalg.lstsq(A[keep], values[keep], rcond=None)[0]
    return coef[0] + coef[1] * xx + coef[2] * yy


def _marker_centre(grey: NDArray, below: NDArray, ring: NDArray[np.bool_], own: NDArray[np.bool_],
                   guarded: NDArray[np.bool_], xx: Array, yy: Array, threshold: float,
                   ) -> tuple[tuple[float, float], float] | None:
    """The image of a resolved marker's centre (window px) from the coverages of its disc and of its dot.

    ``grey`` the window's grey levels, ``below`` the wall's plane minus them (ring pixels positive), ``ring``
    the dark component's pixels, ``own`` the pixels it may use. A disc's image centroid is off its centre's
    image by ≈ k r² (the nearer side images larger); the whole disc's (radius R) and the dot's (ρR) give the
    centre's: (c_dot − ρ² c_disc) / (1 − ρ²). Coverages, not contrasts: inside the marker a pixel's weight is 1
    whatever the wall around it, the disc's edge is read against the wall's plane (``below``) only where it
    meets the wall, and the dot against the ring's own level, so neither a textured wall nor its fitted plane's
    error inside the marker moves the result. Also the distance between the two centroids (px): a few tenths
    of k R² for a whole marker, more when something bright lies over it. None if the dot or the ring cannot be
    measured.
    """
    smooth = cv2.blur(grey, (3, 3), borderType=cv2.BORDER_REPLICATE)
    hole = _brightest_hole(ring, smooth)
    if hole is None:
        return None
    ring_level, dot_level = float(smooth[ring].min()), float(smooth[hole].max())
    span = below[ring].max()
    if dot_level - ring_level <= threshold or span <= threshold:
        return None
    grow = np.ones((2 * MARKER_EDGE_PX + 1,) * 2, np.uint8)
    # The dot's blurred edge reaches into the ring's pixels; MARKER_EDGE_PX around the hole is the dot's side. The
    # disc's edge is what lies within MARKER_EDGE_PX of its half-dark core: a darker stretch of wall that the
    # component runs into (a shadow, a seam) is not marker.
    inner = cv2.dilate(hole.astype(np.uint8), grow).astype(bool)
    marker = cv2.dilate((inner | (ring & (below >= 0.5 * span))).astype(np.uint8), grow).astype(bool)
    edge = own & marker & (below > threshold)
    disc = np.where(inner, 1.0, np.where(edge, np.clip(below / span, 0.0, 1.0), 0.0))
    dot = np.where(inner, np.clip((grey - ring_level) / (dot_level - ring_level), 0.0, 1.0), 0.0)
    (cu, cv), (du, dv) = _centroid(disc, xx, yy, guarded), _centroid(dot, xx, yy, guarded)
    rho2 = MARKER_DOT_RATIO**2
    return ((du - rho2 * cu) / (1.0 - rho2), (dv - rho2 * cv) / (1.0 - rho2)), math.hypot(du - cu, dv - cv)


def _brightest_hole(mask: NDArray[np.bool_], smooth: NDArray) -> NDArray[np.bool_] | None:
    """The hole of ``mask`` (pixels not in it and not connected, 4-neighbours, to the window's border through such
    pixels) holding the brightest ``smooth`` pixel of all its holes: the marker's dot, not a patch of wall that the
    dark component happens to encircle. None without a hole."""
    _, labels = cv2.connectedComponents((~mask).astype(np.uint8), connectivity=4)
    holes = ~mask & ~np.isin(labels, np.unique(_border(labels)))
    if not holes.any():
        return None
    brightest = np.unravel_index(np.argmax(np.where(holes, smooth, -np.inf)), mask.shape)
    return labels == labels[brightest]


def _refine(
    sub: NDArray[np.float32],
    raw: NDArray[np.float32],
    labels: NDArray[np.int32],
    label: int,
    region: Box,
    polarity: int,
    threshold: float,
    config: DetectorConfig,
) -> Blob | None:
    """Background-subtracted, thresholded-weight centroid and shape of component ``label`` of region ``sub``.

    ``sub`` is the contrast, ``raw`` the grey levels of the same pixels.
    Weights w = max(signal − threshold, 0) on the component's own pixels and on
    unlabelled ones (0); pixels with any other label are excluded. None if no
    pixel stands above its window's background by the threshold.
    """
    ys, xs = np.nonzero(labels == label)
    by, bx, ey, ex = int(ys.min()), int(xs.min()), int(ys.max()) + 1, int(xs.max()) + 1
    h, w = sub.shape
    m = config.margin_px
    wx0, wy0, wx1, wy1 = max(bx - m, 0), max(by - m, 0), min(ex + m, w), min(ey + m, h)
    win = sub[wy0:wy1, wx0:wx1]
    lab = labels[wy0:wy1, wx0:wx1]
    if polarity > 0:
        edge = _border(win)[_border(lab) != GUARD]
        contrast = win - np.median(edge if edge.size else _border(win))
    else:
        # A marker is printed on the wall: its contrast is taken against the plane of the wall's grey levels
        # around it. The morphological background under it is a patchwork of the surround's extremes (on a
        # textured wall it varies across the marker) and moved B's image by 0.2 px at close range.
        grey = raw[wy0:wy1, wx0:wx1]
        contrast = -(grey - _border_plane(grey, lab != GUARD, float(np.median(_border(grey)))))
    own = (lab == label) | (lab == 0)
    if polarity > 0:
        # A uniformly bright cue over an uneven surround (an edge, a texture): its coverage of a pixel is
        # (I − bg) / (L − bg) with the pixel's own background bg; contrasts are rescaled to the window's median
        # background so that the weights follow coverage, not the surround (a uniform surround: unchanged).
        bright = raw[wy0:wy1, wx0:wx1]
        bg = bright - contrast
        level = float(cv2.blur(bright, (3, 3), borderType=cv2.BORDER_REPLICATE)[lab == label].max())
        span = level - float(np.median(_border(bg)))
        signal = contrast * np.clip(span / np.maximum(level - bg, threshold), 0.0, MAX_RESCALE)
        contrast = signal
    else:
        signal = np.abs(contrast)  # a dark marker's bright centre counts too
    weights = np.where(own, np.maximum(signal - threshold, 0.0), 0.0).astype(float)
    flux = float(weights.sum())
    if flux <= 0.0:
        return None
    yy, xx = np.mgrid[wy0:wy1, wx0:wx1].astype(float)
    guarded = lab == GUARD
    cu, cv = _centroid(weights, xx, yy, guarded if polarity < 0 else None)
    du, dv = xx - cu, yy - cv
    suu, suv, svv = (weights * du * du).sum(), (weights * du * dv).sum(), (weights * dv * dv).sum()
    ev = np.linalg.eigvalsh(np.array([[suu, suv], [suv, svv]]) / flux)
    aspect = float(np.sqrt(ev[1] / ev[0])) if ev[0] > 0.0 else np.inf
    smooth = cv2.blur(contrast, (3, 3), borderType=cv2.BORDER_REPLICATE)
    peak = float(smooth[lab == label].max())
    area = np.count_nonzero(own & (contrast > 0.5 * peak))
    radius = float(np.sqrt(area / np.pi))
    fill = float(area / (4.0 * np.pi * np.sqrt(ev[0] * ev[1]))) if ev[0] > 0.0 else np.inf
    ci = min(max(round(cv) - wy0, 0), wy1 - wy0 - 1)
    cj = min(max(round(cu) - wx0, 0), wx1 - wx0 - 1)
    centre, eccentricity = (cu, cv), 0.0
    if polarity < 0 and radius >= config.resolved_target_px:
        # The marker's centroid would put B behind the wall (0.21 mm for 22 mm, both cameras): its centre's image.
        measured = _marker_centre(grey, contrast, lab == label, own, guarded, xx, yy, threshold)
        if measured is not None:
            centre, eccentricity = measured
    ox, oy = region[0], region[1]
    return Blob(
        uv=np.array([centre[0] + ox, centre[1] + oy]),
        polarity=polarity,
        flux=flux,
        peak=peak,
        radius_px=radius,
        aspect=aspect,
        fill=fill,
        centre_contrast=float(polarity * smooth[ci, cj]),
        box=(ox + bx, oy + by, ox + ex, oy + ey),
        truncated=bx == 0 or by == 0 or ex == w or ey == h,
        eccentricity_px=eccentricity,
    )


def _is_cue(b: Blob, config: DetectorConfig) -> bool:
    """A cue's image: bright, whole, round (aspect) and filled like a disc (not a ring, a cross or a corner)."""
    return (
        b.polarity > 0
        and not b.truncated
        and b.aspect <= config.max_aspect
        and config.min_fill <= b.fill <= config.max_fill
        and b.radius_px <= config.max_feature_radius_px
    )


def _choose_target(blobs: tuple[Blob, ...], predicted: Array | None, config: DetectorConfig) -> tuple[int, set[int]]:
    """Index of the target blob (−1 if none, ambiguous or occluded) and the indices of the bright dots inside any dark blob.

    A marker: a whole dark blob of at least ``min_contrast``, not too elongated,
    filled like a disc (not a line, a cross or a corner), of at least the least radius,
    whose centre is bright enough and which, when large enough to resolve it,
    has exactly one dot of the marker's proportions. Without a prediction it must be
    the only one in the frame; with one, the only one within the gate. A resolved one
    whose dot was tested outranks unresolved ones (a small ring of other proportions,
    whose hole is too small to test, is no rival to a marker that has passed), and an
    unresolved one in which a dot of the marker's proportions is seen outranks those
    in which none is (a far ring decal with a hole too small to be seen: a rival with
    which B was never found from the start, at 4.5 px).
    """
    markers, dots, dot_radius = [], set(), {}  # dot_radius: the resolved markers whose dot was tested
    with_dot = set()  # the candidates, resolved or not, with one dot of the marker's proportions seen inside
    for i, b in enumerate(blobs):
        if b.polarity > 0:
            continue
        # A bright blob at the centre of a dark one is its dot, whether or not the dark one passes for the
        # marker below (one partly hidden fails its fill test): never a cue.
        inside = [
            j
            for j, d in enumerate(blobs)
            if d.polarity > 0 and np.linalg.norm(d.uv - b.uv) <= 0.4 * b.radius_px and _contains(b.box, d.box)
        ]
        dots.update(inside)
        if (
            b.truncated
            or b.aspect > config.max_target_aspect
            or b.radius_px < config.min_target_radius_px
            or not config.target_fill[0] <= b.fill <= config.target_fill[1]
            or b.peak < config.min_contrast
            or b.centre_contrast < -config.target_centre_ratio * b.peak
        ):
            continue
        lo, hi = config.target_dot_ratio
        proportioned = len(inside) == 1 and lo <= blobs[inside[0]].radius_px / b.radius_px <= hi
        if proportioned:
            with_dot.add(i)
        if b.radius_px < config.resolved_target_px:
            markers.append(i)
        elif proportioned:
            markers.append(i)
            dot_radius[i] = blobs[inside[0]].radius_px
    if predicted is not None:
        markers = [i for i in markers if np.linalg.norm(blobs[i].uv - predicted) <= config.target_gate_px]
    markers = [i for i in markers if i in dot_radius] or [i for i in markers if i in with_dot] or markers
    if len(markers) != 1:
        return -1, dots
    chosen = markers[0]
    marker = blobs[chosen]
    size = 4.0 * marker.radius_px  # an occluder is a feature-sized blob, not a bright stretch of background
    reach = math.hypot(marker.radius_px, dot_radius.get(chosen, 0.0))  # the disc of annulus and dot together
    # A bright fleck inside the marker smaller than its dot is part of its picture (a split dot), and a faint
    # one beside it is the wall's texture: neither is a cue in front of it. A cue hides the marker when their
    # discs (half-peak radii; the marker's of annulus and dot) overlap by more than OCCLUSION_OVERLAP_PX: short of
    # that, its light and that light's reflection through the marker's centre are left out of the marker's weights
    # (``_guard_bright``, ``_centroid``), which moves it by ≤ 0.15 px. Late in the approach a cue of the arm at rest
    # can overlap the marker by ≈ 0.5 px (and beyond: B is then lost, docs/vision.md §7).
    occluded = any(
        b.polarity > 0
        and j not in dots
        and b.radius_px <= size
        and b.peak >= 0.5 * marker.peak
        and np.linalg.norm(b.uv - marker.uv) < reach + b.radius_px - OCCLUSION_OVERLAP_PX
        and not (_contains(marker.box, b.box) and b.radius_px <= 0.8 * marker.radius_px)
        for j, b in enumerate(blobs)
    )
    lopsided = marker.eccentricity_px > config.max_eccentricity[0] + config.max_eccentricity[1] * marker.radius_px
    return (-1 if occluded or lopsided else chosen), dots


def _assign(blobs: tuple[Blob, ...], candidates: list[int], predicted: Array, gates: Array, gate: float,
            radii: Array, size_ratio: float) -> list[int]:
    """Blob index per predicted cue by optimal assignment within each cue's gate; −1 where none or ambiguous.

    A blob is within a cue's gate if it is near enough and, where the cue's radius ``radii`` is expected, no more
    than ``size_ratio`` times larger or smaller. Ambiguity is judged at the base ``gate``: a blob within it of
    two predictions, one of which got no blob, could be either cue and is given to neither.
    """
    out = [-1] * len(predicted)
    if not candidates:
        return out
    uv = np.array([blobs[i].uv for i in candidates])
    dist = np.linalg.norm(predicted[:, None, :] - uv[None, :, :], axis=-1)  # NaN for a cue without prediction
    ratio = np.array([blobs[i].radius_px for i in candidates])[None, :] / radii[:, None]  # NaN: no expectation
    inside = (dist <= gates[:, None]) & ~((ratio > size_ratio) | (ratio < 1.0 / size_ratio))
    rows, cols = linear_sum_assignment(np.where(inside, dist, 1e6))
    owner = {}
    for r, c in zip(rows, cols, strict=True):
        if inside[r, c]:
            out[r] = candidates[c]
            owner[c] = r
    for r in range(len(predicted)):
        if out[r] < 0:
            for c in np.flatnonzero(dist[r] <= gate):
                if c in owner:  # r's blob went to another cue: nobody can tell whose it is
                    out[owner[c]] = -1
    return out


def _chain(blobs: tuple[Blob, ...], candidates: list[int], n_cues: int, config: DetectorConfig) -> list[int]:
    """Blob index per cue in link order if exactly one chain of n_cues blobs fits; else all −1."""
    if n_cues == 0:
        return []
    if not candidates:
        return [-1] * n_cues
    brightest = max(blobs[i].peak for i in candidates)  # the cues are bright alike: faint texture specks are not cues
    bright = [i for i in candidates if blobs[i].peak >= brightest / config.chain_peak_ratio]
    top = sorted(bright, key=lambda i: -blobs[i].flux)[: config.max_chain_candidates]
    tip = np.asarray(config.tip_direction_uv, dtype=float)
    chains = []
    for combo in itertools.combinations(top, n_cues):
        uv = np.array([blobs[i].uv for i in combo])
        radii = np.array([blobs[i].radius_px for i in combo])
        peaks = np.array([blobs[i].peak for i in combo])
        if radii.max() > config.chain_size_ratio * radii.min() or peaks.max() > config.chain_peak_ratio * peaks.min():
            continue
        centred = uv - uv.mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0] if n_cues > 1 else tip
        along, perp = centred @ axis, centred @ np.array([-axis[1], axis[0]])
        order = np.argsort(along)
        length = along[order[-1]] - along[order[0]]
        if n_cues > 1 and (
            length <= 0.0
            or length > config.chain_max_span_radii * radii.mean()
            or np.abs(perp).max() > config.chain_perpendicular * length
            or np.diff(along[order]).min() < config.chain_min_gap * length
        ):
            continue
        if (uv[order[-1]] - uv[order[0]]) @ tip < 0.0:
            order = order[::-1]
        chains.append([combo[k] for k in order])
    return chains[0] if len(chains) == 1 else [-1] * n_cues


def _contains(outer: Box, inner: Box) -> bool:
    return outer[0] <= inner[0] and outer[1] <= inner[1] and inner[2] <= outer[2] and inner[3] <= outer[3]


def _grow(box: Box, m: int) -> Box:
    return box[0] - m, box[1] - m, box[2] + m, box[3] + m


def draw_detections(image: ArrayLike, detection: Detection, scale: int = 1) -> NDArray[np.uint8]:
    """A BGR picture (H·scale, W·scale, 3) of a frame with what ``detect`` found drawn on it (read-only use).

    Green circles numbered 1…M: the cues in link order; magenta circle and cross:
    the target; red circles: other blobs left unassociated (distractors, rejected
    shapes); yellow crosses: the predictions used as gates.
    ``scale`` enlarges the frame (nearest neighbour) so sub-pixel marks can be seen.
    """
    grey = as_grey(image)
    big = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST) if scale > 1 else grey
    out = cv2.cvtColor(big, cv2.COLOR_GRAY2BGR)
    shift = 4

    def pt(uv: Array) -> tuple[int, int]:
        p = ((np.asarray(uv) + 0.5) * scale - 0.5) * (1 << shift)
        return round(float(p[0])), round(float(p[1]))

    def circle(uv: Array, radius: float, colour: tuple[int, int, int]) -> None:
        cv2.circle(out, pt(uv), round(radius * scale * (1 << shift)), colour, 1, cv2.LINE_AA, shift)

    def cross(uv: Array, size: float, colour: tuple[int, int, int]) -> None:
        d = size * scale * (1 << shift)
        cu, cv = pt(uv)
        cv2.line(out, (int(cu - d), cv), (int(cu + d), cv), colour, 1, cv2.LINE_AA, shift)
        cv2.line(out, (cu, int(cv - d)), (cu, int(cv + d)), colour, 1, cv2.LINE_AA, shift)

    used = {*detection.cue_blobs, detection.target_blob}
    marker = detection.blobs[detection.target_blob].box if detection.target_blob >= 0 else None
    for i, b in enumerate(detection.blobs):
        if i not in used and not (marker is not None and _contains(marker, b.box)):  # the marker's dot is part of it
            circle(b.uv, b.radius_px + 2.0, (0, 0, 255))
    for p in (*detection.predicted_cues_uv, detection.predicted_target_uv):
        if np.all(np.isfinite(p)):
            cross(p, 3.0, (0, 255, 255))
    for k, i in enumerate(detection.cue_blobs):
        if i >= 0:
            b = detection.blobs[i]
            circle(b.uv, b.radius_px + 2.0, (0, 255, 0))
            x, y = pt(b.uv + np.array([b.radius_px + 3.0, -(b.radius_px + 3.0)]))
            cv2.putText(out, str(k + 1), (x >> shift, y >> shift), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1, cv2.LINE_AA)
    if detection.target_blob >= 0:
        b = detection.blobs[detection.target_blob]
        circle(b.uv, b.radius_px + 3.0, (255, 0, 255))
        cross(b.uv, b.radius_px + 5.0, (255, 0, 255))
    return out
