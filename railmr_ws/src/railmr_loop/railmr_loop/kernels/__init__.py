"""Compiled (numba) per-period kernels beside their readable numpy references (docs/architecture.md).

:mod:`.bouc_wen` (eqs 19-23), :mod:`.anfis` (section 3.2), :mod:`.observer_chain` (the Kalman observer,
the damper controller, the current-shaping system controller, the MR dampers, the plant, one whole
run) and :mod:`.components` (the same behind the component interfaces, and :func:`~.components.kernelize`).
Each kernel returns the floats of its reference (tests/loop/test_kernels.py).
"""
from pathlib import Path as _Path

import numba as _numba

from . import bouc_wen as _bouc_wen
from .cache_guard import guard as _guard
from .cache_guard import kernel_sources as _kernel_sources

# numba checks a cached kernel against its own file only: drop the cache when any kernel source changed. The
# directory is the one numba itself uses for these files (beside them, or under NUMBA_CACHE_DIR / the user-wide
# cache when that is not writable): every kernel module sits in this folder, so they share it.
_cache = getattr(_bouc_wen.force_mm, "_cache", None)
_guard(_Path(getattr(_cache, "_cache_path", None) or _Path(__file__).resolve().parent / "__pycache__"),
       _kernel_sources(), extra=_numba.__version__)
