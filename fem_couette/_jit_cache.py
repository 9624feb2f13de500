"""fem-couette's JIT cache, safe against a run killed while it compiles a kernel.

FFCx takes a kernel's C file, created with O_EXCL, as the lock of its compilation, and the ``.c.cached`` file
beside it as the sign that the compilation is done. A process that finds the C file without that sign waits
``timeout`` seconds for it and then fails. A run killed while it compiles (SIGKILL, or a signal that ends the
process before Python unwinds) leaves the C file behind, and every later run that needs that kernel fails:
"JIT compilation timed out, probably due to a failed previous compile". Seen in a fresh-clone CI on a cold
cache: test_reliability kills runs on purpose, and four later tests failed.

Here every compilation into fem-couette's own cache (``_backend.JIT_OPTIONS["cache_dir"]``) runs under an
exclusive flock of the cache's LOCK_NAME file, which the kernel releases when its holder dies, however it dies.
A process that holds the lock and still finds a C file without its sign knows that nobody is compiling it:
it is a killed run's. Those files are renamed ``*.c.failed`` (what FFCx itself does after a failed compile;
nothing is deleted) and the compilation is tried once more. Processes wait for the lock, not FFCx's timeout.
Other caches (DOLFINx's default one, shared with other programs) are left as FFCx handles them.
"""

from __future__ import annotations

import fcntl
import functools
from collections.abc import Callable
from pathlib import Path

import ffcx.codegeneration.jit as ffcx_jit

LOCK_NAME = "fem-couette-jit.lock"
# FFCx's wait for another process's compile: under the lock nobody else compiles, so one check is enough
WAIT_S = 1


def stale_sources(cache_dir: Path) -> list[Path]:
    """The C files of ``cache_dir`` without their ``.c.cached`` sign: compilations that never finished."""
    return [c for c in cache_dir.glob("*.c") if not c.with_suffix(".c.cached").exists()]


def _locked(compile_: Callable, own_cache: Callable[[], str]) -> Callable:
    @functools.wraps(compile_)
    def locked(*args, cache_dir=None, timeout=10, **kwargs):
        if cache_dir is None or Path(cache_dir).resolve() != Path(own_cache()).resolve():
            return compile_(*args, cache_dir=cache_dir, timeout=timeout, **kwargs)
        folder = Path(cache_dir)
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / LOCK_NAME, "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes or its process dies
            try:
                return compile_(*args, cache_dir=cache_dir, timeout=WAIT_S, **kwargs)
            except TimeoutError:
                for source in stale_sources(folder):
                    source.replace(source.with_suffix(".c.failed"))
                return compile_(*args, cache_dir=cache_dir, timeout=WAIT_S, **kwargs)

    locked.fem_couette_locked = True
    return locked


def install(own_cache: Callable[[], str]) -> None:
    """Every FFCx compilation of forms and expressions into the cache ``own_cache()`` names runs under its
    lock (the module's docstring); idempotent."""
    for name in ("compile_forms", "compile_expressions"):
        compile_ = getattr(ffcx_jit, name)
        if not getattr(compile_, "fem_couette_locked", False):
            setattr(ffcx_jit, name, _locked(compile_, own_cache))
