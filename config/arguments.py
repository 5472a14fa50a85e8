"""Command-line number converters every program shares (``ftc-service``, ``ftc-sim``,
``ftc-monitor``, ``./run-demo``): argparse ``type=`` callables that turn a flag's text into a
number or raise ``argparse.ArgumentTypeError`` with a one-line message (argparse prefixes the
flag: ``argument --rate: 'x' is not a number``). One definition, so every program refuses the
same bad values with the same words."""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["positive", "positive_seconds", "non_negative_int", "fraction", "wind_ne",
           "MAX_WIND_M_S"]


def _real(txt: str, unit: str) -> float:
    try:
        return float(txt)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{txt!r} is not a number{unit}") from None


def positive(unit: str = "") -> Callable[[str], float]:
    """A finite number > 0; ``unit`` (e.g. ``"seconds"``) names it in the messages."""
    words = f" of {unit}" if unit else ""

    def convert(txt: str) -> float:
        v = _real(txt, words)
        if not math.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{txt!r}: must be a finite number{words} > 0")
        return v
    return convert


positive_seconds = positive("seconds")


def non_negative_int(txt: str) -> int:
    """An integer >= 0 (a seed)."""
    try:
        v = int(txt)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{txt!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{txt!r}: must be >= 0")
    return v


def fraction(txt: str) -> float:
    """A number in [0, 1) (a dispersion)."""
    v = _real(txt, "")
    if not (math.isfinite(v) and 0.0 <= v < 1.0):
        raise argparse.ArgumentTypeError(f"{txt!r}: must be in [0, 1)")
    return v


MAX_WIND_M_S = 50.0


def wind_ne(txt: str) -> tuple[float, float]:
    """A steady wind ``N,E`` (m/s, north and east components), at most
    :data:`MAX_WIND_M_S` in speed."""
    parts = txt.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{txt!r}: expected N,E in m/s (e.g. 0,5)") from None
    if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{txt!r}: expected two finite numbers N,E in m/s")
    if math.hypot(*vals) > MAX_WIND_M_S:
        raise argparse.ArgumentTypeError(f"{txt!r}: wind above {MAX_WIND_M_S:g} m/s")
    return vals[0], vals[1]
