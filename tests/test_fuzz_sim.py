"""Hostile and broken input against the simulator's UDP endpoint (real loopback sockets, the
simulator in lockstep): random bytes, truncated and bit-flipped frames, NaN/inf controls, huge,
future and stale stamps, replays, wrong system id, our own component id, commands for another
system, an unsupported control group, a ground station (system 255) addressing others, or us
harmlessly (RC release, heartbeat, clearing a failure, an unsupported command); with signing on
also unsigned (a GCS without the key too), wrong-key, forged future-timestamp and stale-stream
packets. 60,000 datagrams in all.

Checked: the simulator survives and flies to the end on the legitimate commands; no rejected
packet ever moves a surface (the commanded deflection of every period is the legitimate
command's); every datagram is accounted once (commands + sum of drop reasons = received =
sent: commands + drops + ignored + injections + heartbeats), and the reasons a category
determines are counted exactly."""
from __future__ import annotations

import numpy as np
import pytest

import fuzztools as F
from simtools import read_truth

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)

N = 30_000
LIMIT = (0.35, 0.35)


def check(res, signed: bool) -> None:
    c = res.counters
    cat = res.categories
    drops = c["dropped"]
    s = res.extra["summary"]
    assert c["rx_datagrams"] == res.sent == res.hostile + res.legit
    # a sample the simulator re-sent (no answer for a heartbeat period, e.g. a stalled machine)
    # is answered again; if the first answer got there after all, the second one is stale
    late = res.legit - s["commands"]["hil"]
    assert 0 <= late <= res.extra.get("reanswers", 0)
    assert s["commands"]["sact"] == 0 and s["commands"]["rc"] == 0
    # a ground station's messages for us are handled (and counted) as any system's
    assert c["ignored"] == ({"COMMAND_LONG": cat["gcs_unsupported_cmd"]}
                            if cat["gcs_unsupported_cmd"] else {})
    assert c["injections"] == ({"ACCEPTED": cat["gcs_inject_clear"]}
                               if cat["gcs_inject_clear"] else {})
    assert c["heartbeats_in"] == cat["gcs_heartbeat"]
    handled = cat["gcs_unsupported_cmd"] + cat["gcs_inject_clear"] + cat["gcs_heartbeat"]
    assert sum(drops.values()) == res.sent - s["commands"]["hil"] - handled \
        == res.hostile - handled + late
    assert drops.get("bad_value", 0) == cat["nan"]
    assert drops.get("future_stamp", 0) == cat["huge_time"] + cat["future"]
    assert drops.get("foreign_sysid", 0) == cat["foreign_sys"]
    assert drops.get("own_component", 0) == cat["own_comp"]
    assert drops.get("not_for_us", 0) == (cat["not_for_us"] + cat["cmd_not_for_us"]
                                          + cat["gcs_not_for_us"] + cat["gcs_cmd_not_for_us"])
    assert drops.get("rc_no_channels", 0) == cat["gcs_rc_release"]
    assert drops.get("unsupported_group", 0) == cat["bad_group"]
    assert drops.get("truncated", 0) >= cat["truncated"]
    assert drops.get("bad_crc", 0) + drops.get("bad_signature", 0) >= cat["bitflip"]
    if signed:
        assert drops.get("stale", 0) == cat["stale"] + late
        assert drops.get("replayed", 0) == cat["replay"]
        assert drops.get("unsigned", 0) == cat["unsigned"] + cat["gcs_unsigned"]
        assert drops.get("stale_timestamp", 0) == cat["stale_stream"]
        assert drops.get("bad_signature", 0) >= cat["wrong_key"] + cat["forged_future"]
        assert res.unsigned_answers == 0, "the simulator must sign what it sends"
    else:
        assert drops.get("stale", 0) == cat["stale"] + cat["replay"] + late
    # the simulator flew every period on the legitimate command, never on a rejected one
    tr = read_truth(res.extra["truth"])
    k = res.extra["rounds"]            # samples answered (each once in the truth)
    assert k == s["samples_sent"] - 1 and len(tr["t"]) == k + 1
    want = np.array([F.legit_command(i) for i in range(k)])
    np.testing.assert_allclose(tr["cmd_aileron"][:k], want[:, 0] * LIMIT[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr["cmd_rudder"][:k], want[:, 1] * LIMIT[1], rtol=0, atol=1e-12)
    assert not np.any(tr["failsafe"])


@pytest.mark.timeout(120)
def test_fuzz_sim_unsigned(tmp_path):
    res = F.fuzz_sim(N, seed=21, tmpdir=str(tmp_path), timeout_s=90)
    check(res, signed=False)


@pytest.mark.timeout(120)
def test_fuzz_sim_signed(tmp_path):
    res = F.fuzz_sim(N, seed=22, secret=F.SECRET, tmpdir=str(tmp_path), timeout_s=90)
    check(res, signed=True)
