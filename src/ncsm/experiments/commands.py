"""`ncsm sweep` and `ncsm report` sub-commands (registered into the CLI's parser)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the experiment sub-commands to the `ncsm` parser (none yet)."""
