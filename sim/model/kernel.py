"""numba settings shared by every compiled kernel of sim (models, controller, engine).

A kernel is a numba function that allocates nothing: every array it touches is owned by its
caller for the whole call, so it runs without numba's reference counting (`_nrt=False`; the
counting of each array view was about a seventh of the loop's time). `cache=True` keeps the
compiled code on disk (a first call then costs about a second instead of a compile).

numba keys a cached function on its own file only, yet a kernel's machine code includes the
kernels it calls from other files (a controller's includes the kinematics, the loop's
everything): after an edit of one kernel file, its callers elsewhere would load stale code.
So the cache lives in a directory named by a hash of every file of sim that holds kernels:
any edit of one of them starts a fresh cache (a compile of a minute or two), never a stale
one. The directory is NUMBA_CACHE_DIR if set, else .numba_cache at the project's root.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba

KERNEL: dict[str, Any] = {"cache": True, "error_model": "numpy", "_nrt": False}
#: A kernel whose arguments are large named tuples (the plant's parameters and scratch, the
#: controller's gains, state and scratch), inlined into its callers by numba itself: numba
#: passes a named tuple of arrays field by field (7-11 words an array), so a call of
#: evaluate_state(t, q, dq, w, P, B) copied about 500 words and plant_step -> _ab2_step twice
#: that; LLVM does not inline functions of that size. Same arithmetic, same order: only the
#: copies go (docs/performance.md, "sec5 at 20x").
INLINED: dict[str, Any] = {**KERNEL, "inline": "always"}
#: For the few compiled functions that allocate (workspaces, Python entry points).
ALLOCATING: dict[str, Any] = {"cache": True, "error_model": "numpy"}


def _kernel_sources_hash() -> str:
    """A hash of every sim source file that defines a numba kernel."""
    root = Path(__file__).resolve().parents[1]  # sim/
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"@njit" in text or path.name == "kernel.py":
            h.update(str(path.relative_to(root)).encode())
            h.update(text)
    return h.hexdigest()[:16]


_BASE = os.environ.get("NUMBA_CACHE_DIR") or str(
    Path(__file__).resolve().parents[2] / ".numba_cache"
)
numba.config.CACHE_DIR = os.path.join(_BASE, _kernel_sources_hash())  # type: ignore[attr-defined]
