"""``ftc-sim`` with a latency tap: the benchmarks' simulator process.

    python -m benchmarks._simtap --tap-out FILE.json [ftc-sim flags...]

Runs the packaged simulator unchanged (same command line, same loop) with a subclass of
``sim_bridge.sim.Simulator`` that records, on the simulator's own clock (``loop.time()``, i.e.
CLOCK_MONOTONIC, comparable across processes):

* ``send_t[k]`` -- when the datagram of sample k (ATTITUDE + AOA_SSA) had been handed to the
  kernel (right after ``sendto`` returned; on loopback the datagram is then already in the
  service's socket buffer);
* ``recv_t[k]`` -- when the first HIL_ACTUATOR_CONTROLS stamped with sample k's ``time_usec``
  was read by the simulator's event loop (``datagram_received``).

``recv_t - send_t`` is the telemetry-sent -> command-received latency of sample k, round trip
through the service, measured where the vehicle sees it. At exit it writes the simulator's
summary plus those arrays (JSON) to ``--tap-out``. Nothing in the package is modified.
"""
from __future__ import annotations

import json
import math
import sys


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--tap-out" not in argv:
        print("_simtap: --tap-out FILE is required", file=sys.stderr)
        return 2
    i = argv.index("--tap-out")
    out_path = argv[i + 1]
    del argv[i:i + 2]

    from sim_bridge import cli
    from sim_bridge import sim as sim_mod

    original = sim_mod.Simulator

    class TapSimulator(sim_mod.Simulator):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.tap_send: list[float] = []
            self.tap_recv: dict[int, float] = {}
            command = self.adapter.command     # the adapter's command handler, tapped

            def tapped(source, norm, stamp, t_sim):
                if source == "hil" and stamp is not None:
                    k = int(round(stamp * self.rate / 1e6))
                    if k not in self.tap_recv:
                        assert self.loop is not None       # set by run() before any datagram
                        self.tap_recv[k] = self.loop.time()   # still inside datagram_received
                return command(source, norm, stamp, t_sim)
            # this one instance's handler is wrapped (the adapter is built by Simulator)
            self.adapter.command = tapped  # type: ignore[method-assign]

        def _send_sample(self, k: int) -> None:
            super()._send_sample(k)
            # _send_sample is called once per k, in order (real time and lockstep)
            if k == len(self.tap_send):
                assert self.loop is not None                  # set while the simulator runs
                self.tap_send.append(self.loop.time())


    made: list = []

    class Recorder(TapSimulator):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    # run_simulator builds sim_mod.Simulator(...): swap the class for the run, then restore
    sim_mod.Simulator = Recorder            # type: ignore[misc]
    try:
        rc = cli.main(argv)
    finally:
        sim_mod.Simulator = original        # type: ignore[misc]
    if made:
        s = made[0]
        n = len(s.tap_send)
        recv = [s.tap_recv.get(k, math.nan) for k in range(n)]
        data = {"summary": s.summary(), "rate_hz": s.rate, "send_t": s.tap_send,
                "recv_t": [None if math.isnan(v) else v for v in recv],
                "t0": s.t0, "rc": rc}
        with open(out_path, "w") as fh:
            json.dump(data, fh, default=float)
    return rc


if __name__ == "__main__":
    sys.exit(main())
