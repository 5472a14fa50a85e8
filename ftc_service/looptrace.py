"""A per-tick trace of the service's loop, for attributing missed ticks (issue 13).

Off unless the environment variable ``FTC_LOOP_TRACE`` names a file: the service then records,
for every tick, on the loop's clock (``loop.time()``, CLOCK_MONOTONIC, s):

* ``arrived`` -- its sample's kernel receive time (``Sample.arrived``);
* ``began`` -- when the tick began (the loop handed the sample to the service);
* ``sent`` -- when its command had left;
* ``tick_us`` -- the tick's compute time (the supervisor's ``tick_us``),

and, as ``[kind, start, end]`` intervals, the other work on the loop thread (``status``: a
status snapshot, ``timer``: the lag probe / watchdog) and the interpreter's garbage collections
(``gc0`` / ``gc1`` / ``gc2``, by generation, from :data:`gc.callbacks`, whatever thread ran
them). At stop it writes them as JSON to that file; ``python -m benchmarks.loop_trace FILE
--rate HZ`` attributes each missed tick to what overlapped it. Tracing costs a few array appends
per tick; a run being measured for its figures is not traced.
"""
from __future__ import annotations

import array
import gc
import json
import logging
import os
import time
from typing import Any

__all__ = ["LoopTrace", "from_env", "ENV"]

ENV = "FTC_LOOP_TRACE"
log = logging.getLogger("ftc_service.looptrace")


class LoopTrace:
    """The trace (module docstring); :meth:`close` writes it to ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.cols: dict[str, array.array] = {k: array.array("d") for k in
                                             ("arrived", "began", "sent", "tick_us")}
        self.events: list[tuple[str, float, float]] = []
        self._gc_t0 = 0.0
        gc.callbacks.append(self._gc)

    def _gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._gc_t0 = time.monotonic()
        else:
            self.events.append((f"gc{info.get('generation', '?')}", self._gc_t0,
                                time.monotonic()))

    def tick(self, arrived: float, began: float, sent: float, tick_us: float) -> None:
        c = self.cols
        c["arrived"].append(arrived)
        c["began"].append(began)
        c["sent"].append(sent)
        c["tick_us"].append(tick_us)

    def event(self, kind: str, start: float, end: float) -> None:
        self.events.append((kind, start, end))

    def close(self, **meta: Any) -> None:
        try:
            gc.callbacks.remove(self._gc)
        except ValueError:
            pass
        out: dict[str, Any] = {k: v.tolist() for k, v in self.cols.items()}
        out["events"] = self.events
        out["meta"] = meta
        try:
            with open(self.path, "w", encoding="utf-8") as fh:
                json.dump(out, fh)
        except OSError as exc:
            log.error("%s=%s: cannot write the loop trace: %s", ENV, self.path, exc)
            return
        log.info("loop trace of %d ticks written to %s", len(self.cols["sent"]), self.path)


def from_env() -> LoopTrace | None:
    """The trace ``FTC_LOOP_TRACE`` asks for, or None."""
    path = os.environ.get(ENV, "")
    return LoopTrace(path) if path else None
