"""Which implementation runs :meth:`Core.step`: the compiled kernel or the numpy reference.

``FTC_KERNEL`` (environment) chooses: ``auto`` (default) the compiled kernel (``kernel``, numba)
when it loads, else the numpy reference; ``numba`` the kernel or an error; ``numpy`` the
reference. :func:`load` decides once per process and compiles the kernel's signatures there
(from numba's on-disk cache when it holds them), then forbids any further compilation, so a
call with unexpected argument types is an error, never a compilation inside the loop. The
service has it done in a thread beside its start-up and logs :attr:`KernelStatus.line` (the core
itself does no I/O); :class:`Core` calls it when built (waiting for that load).

Deferred load (:func:`load_when_needed`, ``FTC_KERNEL`` auto; not used by the service). Importing
numba and loading the kernel from the cache cost ~0.5 s of CPU, mostly under the GIL. A caller
may ask for the load only once a core needs it: the first :class:`Core` then has it started
after its first step and flies on the numpy reference meanwhile, moving to the kernel, state and
all, at its first step after the load. It takes the kernel off the path to the first core
command (2.17 s vs 2.20 s for the numpy reference at load 15, ``benchmarks.bench_startup``), but
a 100 Hz loop under load missed ticks while the kernel loaded beside it
(``tests/test_zenoh_failures.py`` 3 failures in 4 runs), so the service does not use it.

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
from typing import Any

__all__ = ["ENV", "KernelStatus", "choice", "load", "load_when_needed", "loaded", "loading",
           "requested", "signatures", "start_if_needed"]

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
_LOADING = False           # a load() under way, in some thread
_WHEN_NEEDED: list = []    # [start] from load_when_needed(), until the first Core calls it


def loaded() -> KernelStatus | None:
    """The decision already made in this process, or None."""
    return _STATUS


def loading() -> bool:
    """True while a :func:`load` is deciding (in some thread), or has been started by
    :func:`start_if_needed`, and has not finished."""
    return _STATUS is None and _LOADING


def load_when_needed(start) -> None:
    """The caller (the service) loads the kernel itself, in a thread, once a core needs it:
    ``start()`` starts that thread (which calls :func:`load`); the first :class:`Core` built
    without an explicit backend calls it after its first step (:func:`start_if_needed`) and
    flies on the numpy reference until the load has finished."""
    _WHEN_NEEDED[:] = [start]


def requested() -> bool:
    """A load asked for by :func:`load_when_needed` that has not been started yet."""
    return bool(_WHEN_NEEDED) and _STATUS is None


def start_if_needed() -> None:
    """Start the load :func:`load_when_needed` asked for, once (no-op otherwise)."""
    global _LOADING
    if not _WHEN_NEEDED or _STATUS is not None:
        return
    start = _WHEN_NEEDED.pop()
    _LOADING = True
    try:
        start()
    except BaseException:
        _LOADING = False
        raise


def choice() -> str:
    """``FTC_KERNEL`` as :func:`load` reads it: "auto", "numba", "numpy" (or the bad value)."""
    return os.environ.get(ENV, "auto").strip().lower() or "auto"


def signatures(kernel) -> dict:
    """Argument types of every compiled entry point of ``kernel`` (the only ones allowed)."""
    from numba import types
    f1, i1, b1 = types.float64[::1], types.int64[::1], types.boolean[::1]
    f2, i2, b2 = types.float64[:, ::1], types.int64[:, ::1], types.boolean[:, ::1]
    state = (f1, i1, f1, i1, b1)
    # B rows, and batch 1 (a 1-D measurement: the copy compiled with B = 1 a constant)
    return {kernel.step: [state + (f2, f2, f2, i2, b2), state + (f1, f2, f2, i2, b2)]}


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
        numba_config: Any = numba.config      # its settings are set at import, untyped
        numba_config.CACHE_DIR = _fallback_cache_dir()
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

    Callers in two threads at once (a loading thread and a :class:`Core`) both get the kernel:
    imports wait for each other, compilation is numba's, under its lock."""
    global _LOADING
    if _STATUS is not None:
        return _STATUS
    _LOADING = True
    try:
        return _decide()
    finally:
        _LOADING = False


def _decide() -> KernelStatus:
    global _STATUS
    choice_ = choice()
    if choice_ not in CHOICES:
        _STATUS = KernelStatus("numpy", f"{ENV}={choice_!r} is not one of {', '.join(CHOICES)}")
        return _STATUS
    if choice_ == "numpy":
        _STATUS = KernelStatus("numpy", f"{ENV}=numpy")
        return _STATUS
    try:
        kernel = _import_kernel()
        cache, from_cache = _compile(kernel)
        import numba
        _STATUS = KernelStatus("numba", numba.__version__, kernel, cache, from_cache)
    except Exception as exc:   # ImportError, no cache location, a compiler error
        if choice_ == "numba":
            raise
        msg = str(exc).strip().splitlines()
        _STATUS = KernelStatus("numpy", f"compiled kernel unavailable: {type(exc).__name__}"
                               + (f": {msg[0][:160]}" if msg else ""))
    return _STATUS
