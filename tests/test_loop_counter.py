"""One missed-tick counter for the service and its floors (issue 13): the kernel's receive time
of a datagram (``ftc_mavlink.rxtime``), the floor responders' counter
(``benchmarks._responder``), the supervisor's latency over the run, the loop trace
(``ftc_service.looptrace``) and its attribution (``benchmarks.loop_trace``).

Real UDP on 127.0.0.1; no upper bound on any time (a loaded machine may take long): only lower
bounds that a sleep guarantees, and counts."""
from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

import config
from benchmarks._responder import Counter
from benchmarks.loop_trace import attribute
from ftc_mavlink.rxtime import rx_age_ns
from ftc_service.core.design import design
from ftc_service.looptrace import LoopTrace
from ftc_service.supervisor import LAT_BIN_US, StartDesign, Supervisor, default_core
from ftc_service.telemetry import Sample

e2e = pytest.mark.e2e       # real sockets (tests/conftest.py)


@pytest.fixture
def udp_pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(10.0)
    yield rx, tx
    rx.close()
    tx.close()


@e2e
def test_kernel_receive_age_is_at_least_the_time_waited_since(udp_pair):
    rx, tx = udp_pair
    assert rx_age_ns(rx.fileno()) is None       # nothing stamped yet (this turns stamps on)
    tx.sendto(b"x", rx.getsockname())
    rx.recvfrom(64)
    time.sleep(0.005)
    age = rx_age_ns(rx.fileno())
    assert age is not None and age >= 5_000_000
    assert rx_age_ns(-1) is None                # not a socket: no stamp, no exception


@e2e
def test_responder_counts_an_answer_later_than_a_period_as_missed(udp_pair):
    rx, tx = udp_pair
    fast, slow, off = Counter(1000.0), Counter(1.0 / 50.0), Counter(None)
    rx_age_ns(rx.fileno())
    for _ in range(3):
        tx.sendto(b"x", rx.getsockname())
        rx.recvfrom(64)
        time.sleep(0.002)                       # > 1 ms: late at 1 kHz, on time at 50 s
        for c in (fast, slow, off):
            c.sent(rx.fileno())
    assert (fast.answered, fast.missed, fast.unstamped) == (3, 3, 0)
    assert (slow.answered, slow.missed) == (3, 0)
    assert min(fast.lat_us) >= 2000.0
    assert fast.line().startswith("answered 3, missed 3, latency p50 ")
    assert off.line() == "answered 3" and not off.lat_us       # nothing counted


def test_run_latency_is_the_histogram_of_every_tick():
    d = design(config.load(), 100.0)
    cfg = config.load(overrides={"service": {"rate_hz": 100.0}})
    _, factory, consts = default_core()
    sup = Supervisor(cfg, "uavL", consts)
    assert sup.start() == [StartDesign(100.0)]
    sup.on_design_ready(d, factory(d), 0.0)
    assert sup.run_latency_us(99) is None
    # 102.5 us x 98, 4.2025 ms, 200 ms (beyond the bins); mid-bin, whatever the rounding
    lat_s = [102.5e-6] * 98 + [4202.5e-6, 0.2]
    for k, lat in enumerate(lat_s):
        t = k / 100.0
        s = Sample(round(t * 1e6), np.zeros(5), True, True, t, None, False, 0.0, 0.0, True)
        sup.on_sample(s, t)
        sup.on_sent(t + lat, t + lat, 50.0)
    assert sup.run_latency_us(50) == 100.0 + LAT_BIN_US
    assert sup.run_latency_us(99) == 4200.0 + LAT_BIN_US
    assert sup.run_latency_us(100) == 100_000.0          # the last bin: beyond 100 ms
    assert sup.counters["missed"] == 1                   # 200 ms > the 10 ms period; 4.2 is not


def test_attribution_names_what_overlapped_each_missed_tick(tmp_path):
    """A synthetic 1 kHz trace: six ticks missed, one per cause, and on-time ones."""
    T = 1e-3
    tr = LoopTrace(str(tmp_path / "t.json"))
    # (arrived, began, sent): on time, then one late tick per cause
    ticks = [(0.000, 0.0001, 0.0003),                 # on time
             (0.010, 0.0110, 0.0113),                 # gc between receive and send
             (0.020, 0.0210, 0.0213),                 # bus thread published a status
             (0.030, 0.0310, 0.0313),                 # loop status snapshot when it came
             (0.040, 0.0410, 0.0413),                 # lag probe / watchdog
             (0.050, 0.0501, 0.0520),                 # own CPU 1.9 ms ...
             (0.0505, 0.0520, 0.0523),                # ... and the next one queued behind it
             (0.060, 0.0611, 0.0612)]                 # nothing traced: a late wake-up
    for a, b, s in ticks:
        tr.tick(a, b, s, (s - b) * 1e6)
    tr.event("gc2", 0.0105, 0.0108)
    tr.event("bus_status", 0.0200, 0.0209)
    tr.event("status", 0.0300, 0.0309)
    tr.event("timer", 0.0400, 0.0409)
    tr.close(rate_hz=1000.0)
    trace = json.loads((tmp_path / "t.json").read_text())
    assert trace["meta"]["rate_hz"] == 1000.0 and len(trace["sent"]) == len(ticks)
    att = attribute(trace, 1.0 / T)
    assert att["missed"] == 7
    assert att["causes"] == {"gc": 1, "bus_thread": 1, "loop_status": 1, "loop_timer": 1,
                           "own_cpu": 1, "backlog": 1, "wake": 1}
