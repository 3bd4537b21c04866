"""The kernels' numba cache follows every source it was compiled from (kernels/cache_guard.py)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from railmr_loop.kernels import cache_guard
from railmr_loop.kernels.cache_guard import STAMP_NAME, guard, kernel_sources, sources_digest


def _touch(d: Path, names):
    for n in names:
        (d / n).write_bytes(b"x")


def test_guard_removes_cache_compiled_from_other_sources_only(tmp_path):
    src = tmp_path / "a.py"
    src.write_text("A = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    _touch(cache, ["a.f-1.py311.nbi", "a.f-1.py311.1.nbc", "a.cpython-311.pyc"])
    assert guard(cache, [src], extra="0.68") is True                 # nothing recorded: removed
    assert sorted(p.name for p in cache.iterdir()) == ["a.cpython-311.pyc", STAMP_NAME]
    assert (cache / STAMP_NAME).read_text() == sources_digest([src], "0.68")
    _touch(cache, ["a.f-1.py311.nbi", "a.f-1.py311.1.nbc"])
    assert guard(cache, [src], extra="0.68") is False                # same sources: kept
    assert (cache / "a.f-1.py311.1.nbc").exists()
    assert guard(cache, [src], extra="0.69") is True                 # another numba: removed
    assert not (cache / "a.f-1.py311.1.nbc").exists()
    _touch(cache, ["a.f-1.py311.nbi"])
    src.write_text("A = 2\n")                                       # a source changed: removed
    assert guard(cache, [src], extra="0.69") is True
    assert not (cache / "a.f-1.py311.nbi").exists()
    assert not list(cache.glob(f"{STAMP_NAME}.*"))                  # no temporary stamp left


def test_guard_warns_and_never_raises_on_an_unwritable_cache_dir(tmp_path):
    src = tmp_path / "a.py"
    src.write_text("A = 1\n")
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.warns(UserWarning, match="cannot check numba's cache"):
        assert guard(blocker / "__pycache__", [src]) is False        # cannot be created: a warning, no error


def test_the_package_guards_the_directory_numba_caches_the_kernels_in():
    from railmr_loop.kernels import bouc_wen, observer_batch
    path = Path(bouc_wen.force_mm._cache._cache_path)
    assert Path(observer_batch.run._cache._cache_path) == path       # one directory for every kernel module
    assert (path / STAMP_NAME).read_text() == sources_digest(kernel_sources(), __import__("numba").__version__)


def test_kernel_sources_cover_the_package_and_its_compiled_constants():
    names = {p.name for p in kernel_sources()}
    here = Path(cache_guard.__file__).parent
    assert {p.name for p in here.glob("*.py")} <= names
    assert any(p.parent.name == "railmr_damper" and p.name == "bouc_wen.py" for p in kernel_sources())


CALLEE = "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + {k}\n"
CALLER = "from numba import njit\nfrom .a import f\n\n@njit(cache=True)\ndef g(x):\n    return 10 * f(x)\n"
RUN = textwrap.dedent("""
    import sys
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    if sys.argv[2] == "guard":
        from railmr_loop.kernels.cache_guard import guard
        pkg = Path(sys.argv[1]) / "kc"
        guard(pkg / "__pycache__", sorted(pkg.glob("*.py")))
    from kc.b import g
    print(g(1))
""")


def _run(root: Path, mode: str) -> int:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", RUN, str(root), mode], capture_output=True, text=True, env=env,
                         timeout=300, check=True)
    return int(out.stdout.split()[-1])


def _edit_callee(pkg: Path, k: int) -> None:
    (pkg / "a.py").write_text(CALLEE.format(k=k))
    st = (pkg / "a.py").stat()
    os.utime(pkg / "a.py", ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))   # a later stamp, surely


def test_numba_keeps_a_stale_caller_and_the_guard_recompiles_it(tmp_path):
    """The behaviour the guard exists for (numba 0.68): the caller's cache survives an edit of the callee's
    file. If this first half ever fails, numba tracks dependencies itself and the guard could go."""
    pkg = tmp_path / "kc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "b.py").write_text(CALLER)
    _edit_callee(pkg, 1)
    assert _run(tmp_path, "plain") == 20
    _edit_callee(pkg, 2)
    assert _run(tmp_path, "plain") == 20            # stale: g still calls the old f (x + 1)
    assert _run(tmp_path, "guard") == 30            # the guard saw a new source and removed the cache
    assert _run(tmp_path, "guard") == 30            # and keeps the fresh one
