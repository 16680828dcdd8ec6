"""Real images in the loop: the built-in renderer, the OpenCV detector and the rendering imager.

See docs/vision.md for the image model, the detector and the measured figures.
"""

from ncsm.vision.detect import (
    DEFAULT_CONFIG,
    Blob,
    Detection,
    DetectorConfig,
    as_grey,
    chain_span_radii,
    correct_sphere_offsets,
    detect,
    draw_detections,
    estimate_noise,
    sphere_half_angle,
    sphere_half_angle_from_size,
)
from ncsm.vision.imager import Frame, RenderedImager
from ncsm.vision.render import (
    RING_INNER_RATIO,
    SUPERSAMPLE,
    Exposure,
    NoiseField,
    VisionError,
    expose,
    render_frame,
    render_optical,
)
from ncsm.vision.scene import Scene, SceneRenderer, build_scene, scene_rng

__all__ = [
    "DEFAULT_CONFIG",
    "RING_INNER_RATIO",
    "SUPERSAMPLE",
    "Blob",
    "Detection",
    "DetectorConfig",
    "Exposure",
    "Frame",
    "NoiseField",
    "RenderedImager",
    "Scene",
    "SceneRenderer",
    "VisionError",
    "as_grey",
    "build_scene",
    "chain_span_radii",
    "correct_sphere_offsets",
    "detect",
    "draw_detections",
    "estimate_noise",
    "expose",
    "render_frame",
    "render_optical",
    "scene_rng",
    "sphere_half_angle",
    "sphere_half_angle_from_size",
]
