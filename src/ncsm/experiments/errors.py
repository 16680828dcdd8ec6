"""The sweep's typed error."""

from __future__ import annotations

from ncsm.errors import NcsmError


class SweepError(NcsmError, ValueError):
    """Bad sweep input or sweep directory (exit 2): the message names the option or file."""
