"""Camera-space manipulation (paper §3; Skaar et al., ref. 3): the model h*(P, C), its estimation, targeting.

Camera-space coordinates are pixels relative to the (nominal) principal point.
See docs/csm.md for the procedure, the identifiability discussion and the
measured figures.
"""

from ncsm.csm.estimation import LOSSES, CSMFit, Flatten, Flattening, Moments, estimate, estimate_moments
from ncsm.csm.focal import FocalFit, estimate_focal
from ncsm.csm.model import (
    C_from_rotation,
    initial_from_camera,
    jacobian_C,
    jacobian_P,
    model_matrix,
    optical_axis,
    project,
    quaternion_from_rotation,
    rotation,
    scale,
)
from ncsm.csm.targeting import distance_to_trace, locate, solve_joint, trace
from ncsm.csm.weights import weights_by_proximity, weights_by_recency

__all__ = [
    "LOSSES",
    "CSMFit",
    "C_from_rotation",
    "Flatten",
    "Flattening",
    "FocalFit",
    "Moments",
    "distance_to_trace",
    "estimate",
    "estimate_focal",
    "estimate_moments",
    "initial_from_camera",
    "jacobian_C",
    "jacobian_P",
    "locate",
    "model_matrix",
    "optical_axis",
    "project",
    "quaternion_from_rotation",
    "rotation",
    "scale",
    "solve_joint",
    "trace",
    "weights_by_proximity",
    "weights_by_recency",
]
