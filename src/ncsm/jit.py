"""The compiler for ncsm's numerical kernels: Numba ``njit`` with an on-disk cache.

Every kernel is compiled once per machine and cached beside its module (``__pycache__``, or
``NUMBA_CACHE_DIR``); later processes, sweep workers included, load it from there. The options are
fixed here so that every kernel compiles the same way:

- ``cache=True``: compile once, not in every process;
- ``error_model="numpy"``: a division by zero gives inf/NaN as in NumPy instead of raising, and
  the kernels carry no per-division checks;
- no ``fastmath``: IEEE semantics, so the same inputs give the same bits on one machine
  (records are byte-identical for a seed).

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python (slow; for debugging and coverage).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def kernel(fn: F) -> F:
    """Compile ``fn`` as an ncsm kernel (nopython, cached, NumPy error model)."""
    return numba.njit(cache=True, error_model="numpy")(fn)
