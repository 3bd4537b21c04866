"""Keep numba's on-disk cache of the kernels consistent with their sources.

numba's cache (``@njit(cache=True)``) checks only the stamp of the file that *defines* a function. A kernel
that calls a kernel of another file (``observer_batch`` -> ``observer_chain`` -> ``bouc_wen``) therefore
keeps its cached machine code, with the old callee compiled in, when only the callee's file changes (measured
here: after an edit of ``observer_chain.py`` the batched runs gave the numbers of the old code until the cache
was removed; numba issue #6845). Compile-time constants imported from the reference modules
(``railmr_damper.bouc_wen``: ``LAMBDA_H_MAX``, ``MAX_SUBSTEPS``) are frozen in the same way.

:func:`guard` hashes every source the compiled code depends on and removes the cache files in the kernels'
``__pycache__`` when the hash differs from the one recorded there, so the next call compiles afresh (a ``git
pull``, an edit, an upgrade of numba). Processes racing here at most compile twice: a removed cache file is a
cache miss for numba, never an error. Left open: a process still running the old code (a long sweep started
before the pull) can write old-code cache files after a new process stamped the directory; restart such
processes after an update.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import warnings
from pathlib import Path

#: the file in ``__pycache__`` recording the hash of the sources its cache files were compiled from
STAMP_NAME = "railmr-kernels.sources"


def sources_digest(sources, extra: str = "") -> str:
    """SHA-256 (hex) over the names and contents of ``sources`` (in the order given) and ``extra``."""
    h = hashlib.sha256(extra.encode())
    for path in sources:
        p = Path(path)
        h.update(p.name.encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


def guard(cache_dir, sources, extra: str = "") -> bool:
    """Remove numba's cache files (``*.nbi``, ``*.nbc``) in ``cache_dir`` unless they were compiled from these
    ``sources`` (and ``extra``, e.g. numba's version); record the sources' hash. Returns True if the cache there
    is now empty of other sources' code (removed, or none there), False if it was current or could not be
    cleared (a directory this process may not write: numba cannot write its cache there either, and reads only
    what is already there, so the caller gets a warning). Never raises."""
    cache_dir = Path(cache_dir)
    digest = sources_digest(sources, extra)
    stamp = cache_dir / STAMP_NAME
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for f in list(cache_dir.glob("*.nbi")) + list(cache_dir.glob("*.nbc")):
            f.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = cache_dir / f"{STAMP_NAME}.{os.getpid()}"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError as exc:
        warnings.warn(f"railmr kernels: cannot check numba's cache in {cache_dir} ({exc}); if the kernel sources "
                      f"changed since it was written, remove its *.nbi / *.nbc files", stacklevel=2)
        return False
    return True


def kernel_sources() -> list[Path]:
    """The files the compiled kernels are built from: this package's modules and the reference module whose
    constants they compile in."""
    here = Path(__file__).resolve().parent
    files = sorted(here.glob("*.py"))
    spec = importlib.util.find_spec("railmr_damper.bouc_wen")
    if spec is not None and spec.origin:
        files.append(Path(spec.origin))
    return files
