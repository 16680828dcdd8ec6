"""Typed errors raised at the library's boundaries."""


class NcsmError(Exception):
    """Base class of every error ncsm raises on purpose."""


class ScenarioError(NcsmError, ValueError):
    """A scenario file or value is invalid. The message names the field path."""


class EstimationError(NcsmError, ValueError):
    """A camera-space model cannot be estimated from the given samples."""
