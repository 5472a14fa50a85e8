"""records.p99_max: the status loop percentile, exactly np.percentile(a, 99) and a.max();
bus.dumps: the status JSON, strict (null for a non-finite float), records nested or not."""
import json
import math

import numpy as np
import pytest

from ftc_service.bus import _finite, dumps
from ftc_service.records import LoopStats, Status, p99_max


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


def _status(tick_us: np.ndarray, residual: tuple) -> Status:
    return Status("uav1", 1.5, 3, "nominal", "nominal", residual, (0.5, np.float64(-2.0)),
                  None, LoopStats(1000.0, 1000.0, tick_us, tick_us.copy(), tick_us),
                  (0.01, -0.02), link={"datagrams_in": 7}, setpoint={"heading_deg": 90.0})


def test_dumps_is_strict_json_of_the_record_with_null_for_non_finite_floats():
    a = np.arange(2000.0)
    st = _status(a, (0.25, 1e-3))
    want = json.loads(json.dumps(_finite(st)))       # the record's JSON object, walked
    assert json.loads(dumps(st)) == want == json.loads(json.dumps(st.to_dict()))
    assert json.loads(dumps({"status": st, "alerts": [st]})) == {"status": want,
                                                                  "alerts": [want]}
    bad = _status(a, (math.nan, math.inf))           # NaN / inf: null, still strict JSON
    got = json.loads(dumps(bad), parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert got["residual"] == [None, None] and got["sprt"] == [0.5, -2.0]
    nan_loop = _status(np.array([1.0, np.nan]), ())
    assert json.loads(dumps(nan_loop))["loop"]["tick_us_p99"] is None
