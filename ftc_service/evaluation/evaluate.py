"""``ftc-eval``: offline evaluation through the same batch-shaped core the service runs.

``ftc-eval thesis`` replays the scenarios of thesis section 10.4 (aileron faults at t = 2, 5, 7 s:
abrupt step 0.3 rad; incipient unit ramp; intermittent unit pulses, period 3 / 2 / 2 s, widths
0.14 / 0.03 / 0.08 s) as Monte Carlo batches with the sensor-noise model on, and prints the
detection delays beside the thesis's Tables 10-1..10-3, with a no-fault batch for the
false-alarm rate per hour.

``ftc-eval campaign`` runs the Monte Carlo campaign of ``ftc_service.evaluation.campaign`` (grid
of fault kinds, actuators, magnitudes, onsets and rates, long no-fault batches, baselines on the
same noise); ``--quick`` for a short run, ``--json``, ``--report DIR``; its chunks run in this
process, on ``--jobs N`` local processes or on an existing Dask cluster (``--scheduler
tcp://HOST:8786``, ``ftc_service.evaluation.executor``), with the same result.

``--airframe NAME|FILE`` on every subcommand (INTERFACES.md "Airframes"): the design is the
airframe's (:func:`aerosonde.linearise.airframe_config`) and, for JSBSim airframes, ``thesis``
flies one JSBSim aircraft per run (``scenario.Flight``; ``--turbulence``, ``--wind``), its runs
cut into chunks on ``--jobs N`` processes or a Dask cluster. ``ftc-eval linearise --airframe NAME
[--airspeed V] [--out FILE]`` writes the ``[model]`` TOML of the trim linearisation.
``ftc-eval robustness`` runs ``ftc_service.evaluation.robustness``: the detector on plants that
are not its design model (dispersed A and B, unmodelled gusts), beside the baselines.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import config
from config.arguments import wind_ne

from ..core.design import design
from ..core.isolation import KINDS
from . import campaign, robustness
from . import cli_common as common
from .scenario import Flight, fault_rows, run_batch, run_chunked

__all__ = ["THESIS_SCENARIOS", "thesis", "main"]

# (name, t_fault, spec, thesis delay in s)  -- Tables 10-1, 10-2, 10-3
THESIS_SCENARIOS = [
    ("abrupt", 2.0, "aileron:abrupt@2:magnitude=0.3", 0.2312),
    ("incipient", 2.0, "aileron:incipient@2:rate=1.0", 0.3883),
    ("intermittent", 2.0, "aileron:intermittent@2:amplitude=1,period=3,width=0.14", 0.03),
    ("abrupt", 5.0, "aileron:abrupt@5:magnitude=0.3", 0.1845),
    ("incipient", 5.0, "aileron:incipient@5:rate=1.0", 0.3996),
    ("intermittent", 5.0, "aileron:intermittent@5:amplitude=1,period=2,width=0.03", 0.0266),
    ("abrupt", 7.0, "aileron:abrupt@7:magnitude=0.3", 0.1850),
    ("incipient", 7.0, "aileron:incipient@7:rate=1.0", 0.3788),
    ("intermittent", 7.0, "aileron:intermittent@7:amplitude=1,period=2,width=0.08", 0.0266),
]
DURATION_S = 10.0


def _progress(label: str, quiet: bool):
    def cb(frac: float) -> None:
        if not quiet:
            print(f"\r  {label}: {100 * frac:5.1f} %", end="", file=sys.stderr, flush=True)
    return cb


def _mode(values: list[str]) -> str:
    if not values:
        return "none"
    u, c = np.unique(values, return_counts=True)
    return str(u[np.argmax(c)])


def thesis(cfg: config.Config, rate_hz: float, runs: int, seed: int, fa_hours: float,
           quiet: bool = False, plots: str | None = None, flight: Flight | None = None,
           executor=None) -> dict:
    """Run the thesis scenarios and the no-fault batch; return the JSON-ready result.
    ``flight``: fly JSBSim aircraft (``cfg`` then the airframe's, ``airframe_config``), the runs
    spread over ``executor`` (default this process)."""
    d = design(cfg, rate_hz)
    specs = []
    for _, _, s, _ in THESIS_SCENARIOS:
        specs += [config.parse_fault_spec(s)] * runs
    t0 = time.perf_counter()
    if flight is not None:
        from .executor import InProcess
        ex = executor or InProcess()

        def batch(faults, dur, seed, progress=None):
            return run_chunked(cfg, rate_hz, faults, dur, seed, flight, ex)
    else:
        def batch(faults, dur, seed, progress=None):
            return run_batch(d, faults, dur, seed=seed, progress=progress)
    tr = batch(fault_rows(specs), DURATION_S, seed,
               progress=_progress(f"{len(THESIS_SCENARIOS)} scenarios x {runs} runs", quiet))
    rows = []
    for i, (name, tf, spec, thesis_delay) in enumerate(THESIS_SCENARIOS):
        sl = slice(i * runs, (i + 1) * runs)
        delay = tr.first_detection_s[sl] - tf
        found = np.isfinite(delay)
        iso = tr.actuator_at_detection[sl]
        kinds = [KINDS[k] for k in tr.kind_final[sl] if k >= 0]
        row = {
            "scenario": name, "t_fault": tf, "spec": spec,
            "delay_s_median": float(np.median(delay[found])) if found.any() else None,
            "delay_s_p95": float(np.percentile(delay[found], 95)) if found.any() else None,
            "thesis_delay_s": thesis_delay,
            "detected_frac": float(found.mean()),
            "actuator": config.ACTUATORS[0] if np.mean(iso == 0) >= 0.5 else (
                config.ACTUATORS[1] if np.mean(iso == 1) >= 0.5 else "unknown"),
            "isolation_correct_frac": float(np.mean(iso == 0)),
            "kind": _mode(kinds),
            "kind_correct_frac": float(np.mean([k == name for k in kinds])) if kinds else 0.0,
            "false_alarms_before_onset": int(tr.false_alarms[sl].sum()),
            "unrecoverable_frac": float(tr.unrecoverable[sl].mean()),
            "ise_phi_median": float(np.median(tr.ise_phi[sl])),
        }
        if name == "intermittent":
            sp = config.parse_fault_spec(spec)
            period, width = sp.param("period"), sp.param("width")
            onsets = np.arange(tf, DURATION_S, period)
            ok = 0
            total = 0
            for times in tr.pulse_flags[sl]:
                for on in onsets:
                    total += 1
                    ok += any(on < t <= on + width + 1e-9 for t in times)
            row["pulses"] = int(len(onsets))
            row["pulses_flagged_within_width_frac"] = ok / max(total, 1)
        rows.append(row)
    t_fault_wall = time.perf_counter() - t0
    if not quiet:
        print(file=sys.stderr)
    # no-fault batch: at least fa_hours of simulated flight
    n_fa = max(1, int(np.ceil(fa_hours * 3600 / DURATION_S)))
    t1 = time.perf_counter()
    fa = batch(fault_rows([None] * n_fa), DURATION_S, seed + 1,
               progress=_progress(f"no-fault batch, {n_fa * DURATION_S / 3600:.2f} h", quiet))
    t_fa_wall = time.perf_counter() - t1
    if not quiet:
        print(file=sys.stderr)
    hours = n_fa * DURATION_S / 3600
    result = {
        "rate_hz": rate_hz, "runs_per_scenario": runs, "duration_s": DURATION_S,
        "sensor_noise_std": list(cfg.sensor_noise.std),
        "disturbance_preset": cfg.disturbance.preset,
        "sprt": {"alpha": cfg.sprt.alpha, "beta": cfg.sprt.beta,
                 "shift_sigma": list(cfg.sprt.shift_sigma)},
        "rows": rows,
        "false_alarm_hours": hours,
        "false_alarms": int(fa.detections.sum()),
        "false_alarms_per_hour": float(fa.detections.sum() / hours),
        "airframe": "thesis" if flight is None else flight.airframe,
        "plant": "linear model" if flight is None else {
            "jsbsim": flight.airframe, "turbulence": flight.turbulence,
            "wind_ne_m_s": list(flight.wind_ne_m_s), "dispersion": flight.dispersion},
        "wall_s": {"scenarios": t_fault_wall, "no_fault": t_fa_wall},
    }
    if plots and flight is None:
        result["plots"] = _plots(d, plots, seed)
    return result


def _plots(d, out_dir: str, seed: int) -> list[str]:
    """Figures like thesis Figs. 10.5-10.24: residuals, SPRT, outputs, controller (one run)."""
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    files = []
    cases = [("nofault", None, None)] + [(f"{n}_t{int(t)}", s, t) for n, t, s, _ in
                                         THESIS_SCENARIOS]
    specs = [None if s is None else config.parse_fault_spec(s) for _, s, _ in cases]
    tr = run_batch(d, fault_rows(specs), DURATION_S, seed=seed + 2, record=True)
    t = tr.t
    for i, (name, spec, tf) in enumerate(cases):
        fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
        ax[0].plot(t, tr.rec["residual"][:, i, :])
        ax[0].set_ylabel("residual r = W(y - C xhat)")
        ax[1].plot(t, tr.rec["sprt"][:, i, :])
        ax[1].set_yscale("symlog", linthresh=10.0)
        ax[1].axhline(d.sprt.upper, color="k", ls="--", lw=0.8, label="Wald upper")
        ax[1].set_ylabel("SPRT statistic (nats)")
        ax[1].legend(loc="upper right")
        ax[2].plot(t, tr.rec["phi"][:, i], label="phi (rad)")
        ax[2].plot(t, tr.rec["beta"][:, i], label="beta (rad, measured)")
        ax[2].plot(t, tr.rec["delta"][:, i, 0], label="aileron deflection (rad)", lw=0.8)
        ax[2].legend(loc="upper right")
        ax[2].set_ylabel("outputs")
        ax[3].step(t, tr.rec["controller"][:, i], where="post")
        ax[3].set_yticks(range(len(d.model_names)))
        ax[3].set_yticklabels(d.model_names, fontsize=7)
        ax[3].set_ylabel("active model")
        ax[3].set_xlabel("time (s)")
        for a in ax:
            if tf is not None:
                a.axvline(tf, color="r", lw=0.8, alpha=0.6)
        fig.suptitle(f"{name}: {spec or 'no fault'}  ({d.rate_hz:g} Hz)")
        fig.tight_layout()
        path = os.path.join(out_dir, f"thesis_{name}.png")
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files


def _print_table(res: dict) -> None:
    print(f"Thesis scenarios (section 10.4) at {res['rate_hz']:g} Hz, "
          f"{res['runs_per_scenario']} runs each, sensor noise {res['sensor_noise_std']}, "
          f"disturbance '{res['disturbance_preset']}'")
    hdr = (f"{'scenario':<13}{'t_f':>4} {'delay med':>9} {'p95':>7} {'thesis':>7} "
           f"{'detected':>8} {'isolated':>9} {'kind':>13} {'FA<t_f':>6} {'unrecov':>7}")
    print(hdr)
    print("-" * len(hdr))
    for r in res["rows"]:
        med = "-" if r["delay_s_median"] is None else f"{r['delay_s_median']:.3f}"
        p95 = "-" if r["delay_s_p95"] is None else f"{r['delay_s_p95']:.3f}"
        extra = ""
        if "pulses_flagged_within_width_frac" in r:
            extra = f"  pulses in width {100 * r['pulses_flagged_within_width_frac']:.0f} %"
        print(f"{r['scenario']:<13}{r['t_fault']:>4.0f} {med:>9} {p95:>7} "
              f"{r['thesis_delay_s']:>7.4f} {100 * r['detected_frac']:>7.0f}% "
              f"{r['actuator']:>6} {100 * r['isolation_correct_frac']:>2.0f}% "
              f"{r['kind']:>13} {r['false_alarms_before_onset']:>6} "
              f"{100 * r['unrecoverable_frac']:>6.0f}%{extra}")
    print(f"No-fault batch: {res['false_alarm_hours']:.2f} simulated hours, "
          f"{res['false_alarms']} false alarms ({res['false_alarms_per_hour']:.3g} per hour)")
    print("Delays are alert time minus onset (one sample = "
          f"{1 / res['rate_hz']:.4f} s). 'unrecov' = fault_unrecoverable raised: the fault "
          "needs more than the +/-0.35 rad the surface has.")


def add_airframe_argument(p) -> None:
    """``--airframe NAME|FILE`` of an ``ftc-eval`` subcommand (INTERFACES.md "Airframes")."""
    p.add_argument("--airframe", metavar="NAME|FILE", default="thesis",
                   help="thesis (default) | aerosonde | jsbsim:MODEL | FILE.toml: design on its "
                        "lateral trim linearisation")


def airframe_cfg(args, cfg: config.Config) -> config.Config:
    """The configuration of ``args.airframe`` (``aerosonde.linearise.airframe_config``); raises
    ``aerosonde.airframe.AirframeError`` (one line) when it is refused."""
    if getattr(args, "airframe", "thesis") == "thesis":
        return cfg
    from aerosonde.linearise import airframe_config
    ac = airframe_config(cfg, args.airframe)
    print(f"ftc-eval: {ac.line} ({ac.seconds:.2f} s)", file=sys.stderr)
    return ac.cfg


def linearise_cli(args) -> int:
    from aerosonde.airframe import AirframeError, resolve
    from aerosonde.linearise import linearise, model_toml
    try:
        af = resolve(args.airframe)
        if not af.is_jsbsim:
            print(f"ftc-eval: error: --airframe {args.airframe}: a linear airframe, its [model] "
                  "is the configuration's; linearise takes a JSBSim airframe", file=sys.stderr)
            return 2
        if args.airspeed is not None and not (np.isfinite(args.airspeed) and args.airspeed > 0):
            print("ftc-eval: error: --airspeed must be > 0 m/s", file=sys.stderr)
            return 2
        text = model_toml(linearise(af, args.airspeed))
    except AirframeError as exc:
        print(f"ftc-eval: error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        try:
            with open(args.out, "w") as fh:
                fh.write(text)
        except OSError as exc:
            print(f"ftc-eval: error: --out {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 2
    else:
        sys.stdout.write(text)
    return 0


def _plant_arguments(p) -> None:
    p.add_argument("--turbulence", choices=("none", "light", "moderate", "severe"),
                   default="none", help="JSBSim airframes: MIL-F-8785C Dryden (default none)")
    p.add_argument("--wind", metavar="N,E", type=wind_ne, default=(0.0, 0.0),
                   help="JSBSim airframes: steady wind, m/s (default 0,0)")


def main(argv: list[str] | None = None) -> int:
    from . import executor as executor_mod
    ap = argparse.ArgumentParser(prog="ftc-eval", description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="TOML file laid over the packaged defaults")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ln = sub.add_parser("linearise", help="write the [model] TOML of an airframe's lateral trim "
                        "linearisation")
    ln.add_argument("--airframe", metavar="NAME|FILE", required=True,
                    help="aerosonde | jsbsim:MODEL | FILE.toml")
    ln.add_argument("--airspeed", metavar="V", type=float, default=None,
                    help="trim airspeed, m/s (default: the airframe's cruise)")
    ln.add_argument("--out", metavar="FILE", help="write here (default: stdout)")
    th = sub.add_parser("thesis", help="thesis section 10.4 scenarios vs Tables 10-1..10-3")
    add_airframe_argument(th)
    _plant_arguments(th)
    executor_mod.add_arguments(th)
    th.add_argument("--rate", type=float, default=None, help="loop rate, Hz (default sim.rate_hz)")
    th.add_argument("--runs", type=int, default=100, help="Monte Carlo runs per scenario")
    th.add_argument("--seed", type=int, default=0)
    th.add_argument("--fa-hours", type=float, default=1.0,
                    help="simulated hours of the no-fault batch (default 1)")
    th.add_argument("--json", action="store_true", help="print JSON instead of the table")
    th.add_argument("--plots", metavar="DIR", help="write PNG figures into DIR")
    th.add_argument("--quiet", action="store_true", help="no progress on stderr")
    cp = sub.add_parser("campaign", help="Monte Carlo campaign of the FTC supervisor against "
                        "baselines (detection, false alarms, isolation, ISE)")
    campaign.add_arguments(cp)
    add_airframe_argument(cp)
    _plant_arguments(cp)
    rb = sub.add_parser("robustness", help="the detector on plants that are not its design model "
                        "(dispersion, unmodelled gusts): false alarms per hour, delays, "
                        "isolation, beside the baselines")
    robustness.add_arguments(rb)
    add_airframe_argument(rb)
    args = ap.parse_args(argv)
    if args.cmd == "linearise":
        return linearise_cli(args)
    from aerosonde.airframe import AirframeError, resolve
    try:
        cfg = config.load(args.config)
        is_jsbsim = resolve(args.airframe).is_jsbsim
        cfg = airframe_cfg(args, cfg)
    except config.ConfigError as exc:
        print(f"ftc-eval: {exc}", file=sys.stderr)
        return 2
    except AirframeError as exc:
        print(f"ftc-eval: error: --airframe: {exc}", file=sys.stderr)
        return 2
    if args.cmd == "campaign":
        if not is_jsbsim and (args.turbulence != "none" or args.wind != (0.0, 0.0)):
            print(f"ftc-eval: error: --turbulence / --wind need a JSBSim airframe (--airframe "
                  f"{args.airframe} is linear)", file=sys.stderr)
            return 2
        return campaign.run_cli(args, cfg, Flight(args.airframe, args.turbulence, args.wind)
                                if is_jsbsim else None)
    if args.cmd == "robustness":
        if is_jsbsim:
            print(f"ftc-eval: error: robustness --airframe {args.airframe}: its cases name their "
                  "own airframes (the linear ones fly the linear airframe given here, the "
                  "aerosonde-* ones the JSBSim Aerosonde)", file=sys.stderr)
            return 2
        return robustness.run_cli(args, cfg)
    if args.runs < 1:
        print("ftc-eval: --runs must be >= 1", file=sys.stderr)
        return 2
    if args.fa_hours <= 0:
        print("ftc-eval: --fa-hours must be > 0", file=sys.stderr)
        return 2
    rate = args.rate if args.rate is not None else cfg.sim.rate_hz
    if not rate > 0:
        print("ftc-eval: --rate must be > 0 Hz", file=sys.stderr)
        return 2
    bad = executor_mod.check_arguments(args)
    if bad:
        print(f"ftc-eval: error: {bad}", file=sys.stderr)
        return 2
    if not is_jsbsim and (args.turbulence != "none" or args.wind != (0.0, 0.0)):
        print(f"ftc-eval: error: --turbulence / --wind need a JSBSim airframe (--airframe "
              f"{args.airframe} is linear)", file=sys.stderr)
        return 2
    flight = Flight(args.airframe, args.turbulence, args.wind) if is_jsbsim else None

    def compute() -> dict:
        with executor_mod.open_executor(args.scheduler, args.jobs) as ex:
            return thesis(cfg, rate, args.runs, args.seed, args.fa_hours, quiet=args.quiet,
                          plots=args.plots, flight=flight, executor=ex)
    res = common.computed(compute)
    if res is None:
        return 2
    return common.output(res, args.json, _print_table, "plots", "Figures", "PNG files",
                         args.plots, indent=2)


if __name__ == "__main__":
    sys.exit(main())
