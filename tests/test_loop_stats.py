"""records.p99_max: the status loop percentile, exactly np.percentile(a, 99) and a.max()."""
import math

import numpy as np
import pytest

from ftc_service.records import LoopStats, p99_max


@pytest.mark.parametrize("n", [1, 2, 3, 50, 99, 100, 101, 1999, 2000])
def test_p99_max_is_numpys(n):
    rng = np.random.default_rng(n)
    for a in (rng.exponential(100.0, n), np.round(rng.exponential(100.0, n)), np.full(n, 3.0),
              rng.integers(0, 4, n).astype(float)):
        p, m = p99_max(a)
        assert p == float(np.percentile(a, 99)) and m == float(a.max())


def test_p99_max_nan_and_loop_stats():
    p, m = p99_max(np.array([1.0, np.nan, 3.0]))
    assert math.isnan(p) and math.isnan(m)
    a = np.arange(2000.0)
    d = LoopStats(1000.0, 1000.0, a, a[::-1].copy(), a).to_dict()
    assert d["tick_us_p99"] == round(float(np.percentile(a, 99)), 1) == d["latency_us_p99"]
    assert d["tick_us_max"] == 1999.0 == d["late_us_max"]
    e = LoopStats(0.0, None, np.zeros(0), np.zeros(0), np.zeros(0)).to_dict()
    assert e["tick_us_p99"] is None and e["tick_us_max"] is None and e["latency_us_p99"] is None
