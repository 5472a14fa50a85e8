"""Hostile and broken input against the service's UDP endpoint (real loopback sockets, the real
design and core): random bytes, truncated and bit-flipped frames, NaN/inf/huge values, huge
timestamps, wrong system/component ids, replays, reordering, a ground station's (system 255)
HEARTBEAT and its command to the vehicle, SERVO_OUTPUT_RAW out of range, foreign or repeated;
with signing on also unsigned (a GCS without the key
too), wrong-key, forged-future-timestamp and stale-stream packets. 60,000 datagrams in all.

Checked: the endpoint survives and answers every legitimate sample (each exactly once, with its
time_usec, and nothing else); the core never sees a non-finite y nor any value of a rejected
frame; every datagram is accounted once (used + sum of unused reasons = received = sent) and the
reasons that a category determines are counted exactly; every sample carries its own applied
command (SERVO_OUTPUT_RAW sent first in its datagram), never a rejected one."""
from __future__ import annotations

import math

import pytest

import fuzztools as F

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

N = 30_000


def check(res, signed: bool) -> None:
    c = res.counters
    cat = res.categories
    ex = res.extra
    # no crash, nothing lost on the way: every datagram sent was received and accounted once
    assert c["datagrams_in"] == res.sent == res.hostile + res.legit
    unused = {k[len("unused_"):]: v for k, v in c.items() if k.startswith("unused_")}
    assert c["datagrams_used"] == res.legit
    assert sum(unused.values()) == res.sent - c["datagrams_used"] == res.hostile
    assert c["samples"] == res.legit == ex["legit_samples"]
    # reasons a category fixes, exactly
    assert unused.get("non_finite", 0) == cat["nan"]
    assert unused.get("out_of_range", 0) == cat["huge_value"] + cat["servo_out_of_range"]
    assert unused.get("time_jump", 0) == cat["huge_time"]
    assert unused.get("foreign_system", 0) == cat["foreign_sys"] + cat["servo_foreign"]
    assert unused.get("foreign_component", 0) == cat["foreign_comp"]
    # a GCS is another system: its HEARTBEAT is not the vehicle's, its commands are not for us
    assert unused.get("other_heartbeat", 0) == c.get("heartbeat_other", 0) == cat["gcs_heartbeat"]
    assert unused.get("not_for_us", 0) == cat["gcs_not_for_us"]
    assert c.get("heartbeat_in", 0) == 0 and ex["last_heartbeat"] is None
    assert unused.get("truncated", 0) >= cat["truncated"]
    assert unused.get("bad_data", 0) + unused.get("bad_signature", 0) >= cat["bitflip"]
    if signed:
        assert unused.get("unsigned", 0) == (cat["unsigned"] + cat["unsigned_heartbeat"]
                                             + cat["gcs_unsigned"])
        assert unused.get("replayed", 0) == cat["replay"]
        assert unused.get("stale_timestamp", 0) == cat["stale_stream"]
        assert unused.get("bad_signature", 0) >= cat["wrong_key"] + cat["forged_future"]
        assert res.unsigned_answers == 0, "the service must sign what it sends"
        assert unused.get("duplicate", 0) + unused.get("stale", 0) \
            == cat["reorder"] + cat["servo_duplicate"]                  # replays: replayed
    else:
        assert unused.get("duplicate", 0) + unused.get("stale", 0) \
            == cat["replay"] + cat["reorder"] + cat["servo_duplicate"]
    allowed = {"bad_data", "truncated", "bad_frame", "unknown_msgid", "non_finite",
               "out_of_range", "time_jump", "foreign_system", "foreign_component", "duplicate",
               "stale", "late", "unsigned", "bad_signature", "replayed", "stale_timestamp",
               "other_heartbeat", "not_for_us"}
    assert set(unused) <= allowed, set(unused) - allowed
    # commands: one per legitimate sample, with its time, and no other
    expected = ex["expected"]
    assert sorted(res.answers) == sorted(expected)
    # the core: stepped once per legitimate sample, never with a non-finite or rejected value
    assert ex["core_nonfinite"] == 0
    assert ex["core_steps"] == res.legit
    legit_rows = set(expected.values())
    for row in ex["core_rows"]:
        assert all(math.isfinite(v) for v in row)
        assert tuple(row[:4]) in legit_rows, f"the core saw a value no legitimate sample had: {row}"
    assert ex["service_counters"].get("core_errors", 0) == 0
    # the applied command: each sample its own, decoded at limit/500 rad per us (or exactly a
    # command the service sent, within half a us of it)
    lim = ex["limits_rad"]
    assert len(ex["applied"]) == res.legit
    taken = {tuple(float(v) for v in a) for _, a, _ in ex["applied"] if a is not None}
    assert set(ex["core_applied"]) <= taken, "the core got an applied input no sample carried"
    assert 0 < len(ex["core_applied"]) == ex["service_counters"].get("applied", 0)
    for t, got, exact in ex["applied"]:
        want = [(u - 1500) / 500 * li for u, li in zip(ex["expected_servo"][t], lim, strict=True)]
        assert got is not None, t
        tol = [0.5 / 500 * li + 1e-12 for li in lim] if exact else [1e-12, 1e-12]
        assert all(abs(g - w) <= e for g, w, e in zip(got, want, tol, strict=True)), (t, got, want)


@pytest.mark.timeout(120)
def test_fuzz_service_unsigned(tmp_path):
    res = F.fuzz_service(N, seed=11, tmpdir=str(tmp_path), timeout_s=90)
    check(res, signed=False)


@pytest.mark.timeout(120)
def test_fuzz_service_signed(tmp_path):
    res = F.fuzz_service(N, seed=12, secret=F.SECRET, tmpdir=str(tmp_path), timeout_s=90)
    check(res, signed=True)
