"""Lossy links in real time: simulator <-> tests/udpproxy.py <-> service, a Zenoh subscriber.

20 % loss and every datagram delayed U(0, 20) ms in both directions (so datagrams are also
reordered: the proxy sends each at its own due time), 20 s of real-time flight (the issue 9
scenario): missing samples are predicted, not taken for faults; a network-late sample is not
taken for a stall of our own loop; commands keep flowing (the simulator's command-timeout
failsafe never trips); lost and late commands, which make the vehicle hold an older one, are not
taken for a fault, because the vehicle reports what it applied (SERVO_OUTPUT_RAW) and the
detector uses that; a real 0.15 rad aileron bias is still detected within three samples of its
first delivered sample after the onset, named aileron, and not called unrecoverable.

The default configuration is used on both ends. Before the applied input was used, this link
raised a false aileron fault at 8.6 s of a 20 s flight and then took the real bias for a float.
One 20 s flight cannot measure a false-alarm rate: the same link without the applied input makes
about 30 false alarms per hour (so this test passes without it in most runs too); the rate is
measured over hours, without sockets, in tests/test_lossy_commands.py (none with it in 10 h).
Here the point is the real pipeline: the simulator's SERVO_OUTPUT_RAW reaches the detector for
(nearly) every sample it takes, often reporting a command other than the last one sent.
"""
from __future__ import annotations

import json
import socket
import time

import pytest

from harness import Proc, free_tcp_port, free_udp_port, processes, py, wait_ready

from nettools import ZenohObserver, mavlink2
from udpproxy import Impairment, UdpProxy

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

RATE = 100.0
T = 1.0 / RATE


def delivered_sample_times(proxy: UdpProxy) -> list[float]:
    """Times (s) of the telemetry samples that reached the service newer than any before (the
    ones its pairer accepts), in delivery order."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out, last = [], -1
    for _, data in proxy.delivered("up"):
        for m in mav.parse_buffer(data) or ():
            if m.get_type() == "AOA_SSA" and m.time_usec > last:
                last = m.time_usec
                out.append(m.time_usec * 1e-6)
    return out


def test_udpproxy_is_seeded_and_counts_every_datagram():
    """The proxy itself: same seed -> same drops; received = sent + dropped - duplicated."""
    def run(seed):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sink.bind(("127.0.0.1", 0))
        sink.settimeout(0.5)
        src = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            with UdpProxy(sink.getsockname()[1], seed=seed, record=True,
                          up=Impairment(loss=0.2, jitter_s=0.005, dup=0.1)) as px:
                for i in range(500):
                    src.sendto(i.to_bytes(4, "big"), ("127.0.0.1", px.port))
                    if i % 20 == 0:
                        time.sleep(0.002)     # paced: the sink's buffer must not overflow
                got = []
                deadline = time.monotonic() + 5
                c = px.counters()["up"]
                while time.monotonic() < deadline:
                    c = px.counters()["up"]
                    if c.get("received") == 500 and c.get("sent", 0) + c.get("dropped", 0) \
                            - c.get("duplicated", 0) == 500:
                        break
                    time.sleep(0.02)
                while True:
                    try:
                        got.append(int.from_bytes(sink.recv(16), "big"))
                    except TimeoutError:
                        break
                return c, got
        finally:
            sink.close()
            src.close()

    c1, got1 = run(7)
    c2, got2 = run(7)
    assert c1["received"] == 500
    assert c1["sent"] + c1["dropped"] - c1["duplicated"] == 500, c1
    assert 60 < c1["dropped"] < 140 and c1["duplicated"] > 20, c1
    assert sorted(set(got1)) == sorted(set(got2))        # same datagrams dropped
    assert len(got1) == c1["sent"]
    assert got1 != sorted(got1) and c1["reordered"] > 0   # 5 ms jitter reorders back-to-back sends


def test_real_time_20pct_loss_20ms_jitter_both_ways_no_false_alarm_fault_still_caught(tmp_path):
    onset = 16.337
    duration = 20.0
    udp, zport = free_udp_port(), free_tcp_port()
    zep = f"tcp/127.0.0.1:{zport}"
    imp = dict(loss=0.2, jitter_s=0.020)
    obs = None
    with processes() as procs, UdpProxy(udp, up=Impairment(**imp), down=Impairment(**imp),
                                        seed=20, record=True) as px:
        try:
            svc = Proc(py("-m", "ftc_service", "--mavlink", f"udpin:127.0.0.1:{udp}",
                          "--zenoh-listen", zep, "--vehicle", "uav1"),
                       tmp_path / "service.log")
            procs.append(svc)
            obs = ZenohObserver(zep, vehicle="uav1", proc=svc)
            wait_ready(lambda: obs.is_alive("uav1"), svc, "liveliness token")
            summary = tmp_path / "sim.json"
            sim = Proc(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{px.port}",
                          "--duration", str(duration), "--seed", "5",
                          "--fault", f"aileron:abrupt@{onset}:magnitude=0.15",
                          "--summary-json", str(summary)),
                       tmp_path / "sim.log")
            procs.append(sim)
            assert sim.wait(timeout=duration + 60) == 0, sim.log()[-2000:]
            sim_log = sim.log()
            time.sleep(0.3)
            st = obs.last_status()
            assert st is not None
            svc.stop()
            alerts = obs.get_alerts()
        finally:
            if obs is not None:
                obs.close()
        counters = px.counters()

    # the impairment really happened, both ways
    for d in ("up", "down"):
        c = counters[d]
        assert 0.15 < c["dropped"] / c["received"] < 0.25, counters
        assert c["reordered"] > 20, counters

    # commands kept flowing: the simulator's command-timeout failsafe never engaged
    sim_sum = json.loads(summary.read_text())
    assert sim_sum["failsafe_engaged"] == 0, sim_sum
    assert "failsafe engaged (" not in sim_log             # the engage warning

    # no false alarm: nothing before the onset, no link alert at all
    assert all(a["t"] >= onset for a in alerts), [a for a in alerts if a["t"] < onset]
    # (the service sees the link go when the simulator ends: only that link_lost is expected)
    assert not [a for a in alerts if a["event"].startswith("link_")
                and a["t"] < duration - 0.05], alerts
    lp = st["loop"]
    assert lp["predicted"] > 100                      # lost samples were bridged, not faults
    # jitter is not a stall: network-late samples are counted apart (real stalls of our own
    # loop, which do re-initialise the estimators, happen too on a loaded machine)
    assert lp["late_network"] > 50, lp
    # the detector had the vehicle's applied input for (nearly) every sample it took
    assert lp["applied"] > 0.9 * lp["ticks"], lp
    # ... and it did differ from the command sent when commands were lost or late
    assert lp["applied_held"] > 100, lp

    # the fault: detected within three samples of its first delivered sample after the onset
    det = [a for a in alerts if a["event"] == "fault_detected"]
    assert det and det[0]["actuator"] == "aileron", alerts
    assert not [a for a in alerts if a["event"] == "fault_unrecoverable"], alerts
    after = [t for t in delivered_sample_times(px) if t > onset]
    assert det[0]["t"] <= after[2] + 1e-6, (det[0]["t"], after[:5])
    print(f"\nlossy link 20 % / 20 ms both ways: proxy {counters}; service predicted "
          f"{lp['predicted']}, late_network {lp['late_network']}, missed {lp['missed']}; "
          f"first delivered after onset {after[:3]}, detected t={det[0]['t']} "
          f"({round((det[0]['t'] - after[0]) / T) + 1}. delivered-grid sample); sim failsafe "
          f"{sim_sum['failsafe_engaged']}, commands {sim_sum['commands']}; applied used "
          f"{lp['applied']} of {lp['ticks']} ticks; fault at end {st.get('fault')}")
