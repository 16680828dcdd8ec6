"""The compiler for ncsm's numerical kernels: Numba ``njit`` with an on-disk cache.

Every kernel is compiled once per machine and source version and cached on disk; later processes,
sweep workers included, load it from there. The options are fixed here so that every kernel compiles
the same way:

- ``cache=True``, in a directory of its own for each version of the kernels' source (a digest of
  the modules that define kernels, Numba's and Python's versions): an edited or upgraded ncsm never
  meets kernels compiled from other code. Numba's own cache checks only the file a kernel is defined
  in, not the kernels and constants it uses from other modules; the digest covers those as long as a
  kernel uses globals of kernel modules only (the rule for every kernel here). The directory is ``$NCSM_CACHE_DIR``, else
  ``$XDG_CACHE_HOME/ncsm`` (``~/.cache/ncsm``), then ``numba-<digest>``; it may be deleted at any time
  (the next run compiles again, ≈ 1–2 min);
- ``error_model="numpy"``: a division by zero gives inf/NaN as in NumPy instead of raising, and
  the kernels carry no per-division checks;
- no ``fastmath``: IEEE semantics, so the same inputs give the same bits on one machine
  (records are byte-identical for a seed).

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python (slow; for debugging and coverage).
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def _source_digest() -> str:
    """A digest of the kernel modules' source (this one and those importing it) and the compiler's versions."""
    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        source = path.read_bytes()
        if path.name == "jit.py" or b"from ncsm.jit import" in source:
            h.update(str(path.relative_to(root)).encode())
            h.update(source)
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where this version of ncsm keeps its compiled kernels."""
    base = os.environ.get("NCSM_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ncsm"
    return Path(base) / f"numba-{_source_digest()}"


numba.config.CACHE_DIR = str(cache_dir())  # read when each kernel below is decorated


# Written into cache_dir() once a process has compiled every kernel (``compiled``). Numba keys its cache
# entries by the source files' paths, so kernels compiled from one checkout are not found from another with
# the same source: the marker names the checkout too (else sweep workers there would each compile).
WARM_MARKER = "warm-" + hashlib.sha256(str(Path(__file__).resolve().parent).encode()).hexdigest()[:12]


def compiled() -> bool:
    """Whether this version's kernels, compiled from this checkout, are all in the disk cache (a process has
    marked it so)."""
    return (cache_dir() / WARM_MARKER).exists()


def mark_compiled() -> None:
    """Record that every kernel of this version is in the disk cache (after a run that used them all)."""
    directory = cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    (directory / WARM_MARKER).touch()


def kernel(fn: F) -> F:
    """Compile ``fn`` as an ncsm kernel (nopython, cached, NumPy error model)."""
    return numba.njit(cache=True, error_model="numpy")(fn)
