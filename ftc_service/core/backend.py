"""Which implementation runs :meth:`Core.step`: the compiled kernel or the numpy reference.

``FTC_KERNEL`` (environment) chooses: ``auto`` (default) the compiled kernel (``kernel``, numba)
when it loads, else the numpy reference; ``numba`` the kernel or an error; ``numpy`` the
reference. :func:`load` decides once per process and compiles the kernel's signatures there
(from numba's on-disk cache when it holds them), then forbids any further compilation, so a
call with unexpected argument types is an error, never a compilation inside the loop. The
service calls it at start-up and logs :attr:`KernelStatus.line` (the core itself does no I/O);
:class:`Core` calls it when built.

Cache. numba keeps compiled code next to the module (``__pycache__``), or where
``NUMBA_CACHE_DIR`` says, or in the user's cache directory; when none of these is writable
(a read-only install run by a user without a home directory) the cache goes to
``<tmp>/ftc-numba-cache-<uid>``. Any failure to import numba, to locate a cache or to compile
falls back to the numpy reference with the reason in :attr:`KernelStatus.line`.
"""
from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass, field
from types import ModuleType

__all__ = ["ENV", "KernelStatus", "load", "loaded", "signatures"]

ENV = "FTC_KERNEL"
CHOICES = ("auto", "numba", "numpy")


@dataclass(frozen=True)
class KernelStatus:
    """``backend`` "numba" or "numpy"; ``detail`` why (one line); ``kernel`` the compiled
    module (None for numpy); ``cache`` where its compiled code lives ("" if not cached);
    ``from_cache`` whether every signature loaded from the cache (no compilation)."""
    backend: str
    detail: str
    kernel: ModuleType | None = field(default=None, repr=False)
    cache: str = ""
    from_cache: bool = False

    @property
    def line(self) -> str:
        """The one log line naming the implementation in use and why."""
        if self.backend == "numba":
            how = "loaded from the cache" if self.from_cache else "compiled, cache written"
            where = self.cache or "no cache"
            return f"core kernel: compiled (numba {self.detail}), {how} ({where})"
        return f"core kernel: numpy reference ({self.detail})"


_STATUS: KernelStatus | None = None


def loaded() -> KernelStatus | None:
    """The decision already made in this process, or None."""
    return _STATUS


def signatures(kernel) -> dict:
    """Argument types of every compiled entry point of ``kernel`` (the only ones allowed)."""
    from numba import types
    f1, i1, b1 = types.float64[::1], types.int64[::1], types.boolean[::1]
    f2, i2, b2 = types.float64[:, ::1], types.int64[:, ::1], types.boolean[:, ::1]
    state = (f1, i1, f1, i1, b1)
    return {kernel.step: [state + (f2, f2, f2, i2, b2)]}


def _fallback_cache_dir() -> str:
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return os.path.join(tempfile.gettempdir(), f"ftc-numba-cache-{uid}")


def _import_kernel():
    name = __name__.rsplit(".", 1)[0] + ".kernel"
    try:
        from . import kernel
        return kernel
    except RuntimeError as exc:          # numba: no writable cache location for the module
        if "cannot cache" not in str(exc):
            raise
        sys.modules.pop(name, None)
        import numba
        numba.config.CACHE_DIR = _fallback_cache_dir()
        from . import kernel
        return kernel


def _compile(kernel) -> tuple[str, bool]:
    hits = misses = 0
    cache = ""
    for disp, sigs in signatures(kernel).items():
        for sig in sigs:
            if tuple(sig) in disp.overloads:        # another caller of load() got there first
                continue
            try:
                disp.compile(sig)
            except RuntimeError:                     # ... and switched compilation off since
                if tuple(sig) not in disp.overloads:
                    raise
        st = disp.stats
        hits += sum(st.cache_hits.values())
        misses += sum(st.cache_misses.values())
        cache = cache or str(st.cache_path or "")
        disp.disable_compile()
    return cache, misses == 0 and hits > 0


def load() -> KernelStatus:
    """Choose the implementation (module docstring) once per process; compile the kernel.

    Callers in two threads at once (a warm-up and a first :class:`Core`) both get the kernel:
    imports wait for each other, compilation is numba's, under its lock."""
    global _STATUS
    if _STATUS is not None:
        return _STATUS
    choice = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if choice not in CHOICES:
        _STATUS = KernelStatus("numpy", f"{ENV}={choice!r} is not one of {', '.join(CHOICES)}")
        return _STATUS
    if choice == "numpy":
        _STATUS = KernelStatus("numpy", f"{ENV}=numpy")
        return _STATUS
    try:
        kernel = _import_kernel()
        cache, from_cache = _compile(kernel)
        import numba
        _STATUS = KernelStatus("numba", numba.__version__, kernel, cache, from_cache)
    except Exception as exc:   # ImportError, no cache location, a compiler error
        if choice == "numba":
            raise
        msg = str(exc).strip().splitlines()
        _STATUS = KernelStatus("numpy", f"compiled kernel unavailable: {type(exc).__name__}"
                               + (f": {msg[0][:160]}" if msg else ""))
    return _STATUS
