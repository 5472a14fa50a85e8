"""What ``ftc-eval campaign`` and ``ftc-eval robustness`` share: their common flags, the checks
and error lines, the output tail (``--json``, ``--json-out``, the table, ``--report``), the
number formats and the ROC drawing. One piece of code serving both."""
from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable

import numpy as np

import config

from . import executor
from .executor import ExecutorError

__all__ = ["COLORS", "ms", "pct", "add_arguments", "check_arguments", "run", "computed", "output",
           "plot_roc"]

COLORS = {"ftc": "C0", "thesis_sprt": "C3", "fixed_threshold": "C2", "cusum": "C1",
          "px4_attitude": "C4", "bound": "k"}


def ms(v) -> str:
    """Seconds as milliseconds (0.1 ms below 0.1 s); '-' for None."""
    if v is None:
        return "-"
    return f"{1e3 * v:.0f}" if v >= 0.0995 else f"{1e3 * v:.1f}"


def pct(v) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def add_arguments(p, quick_help: str, report_help: str) -> None:
    """--quick --seed --rates, the executor's flags, --json --json-out --report --quiet."""
    p.add_argument("--quick", action="store_true", help=quick_help)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rates", type=float, nargs="+", default=None,
                   help="telemetry rates, Hz (default 100 250 1000)")
    executor.add_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of the tables")
    p.add_argument("--json-out", metavar="FILE", help="also write the JSON into FILE")
    p.add_argument("--report", metavar="DIR", help=report_help)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def check_arguments(args) -> str | None:
    """The one-line complaint about the common flags, or None."""
    bad = executor.check_arguments(args)
    if bad:
        return bad
    if args.seed < 0:
        return "--seed must be >= 0"
    if args.rates is not None and not all(math.isfinite(r) and r > 0 for r in args.rates):
        return "--rates must be > 0 Hz"
    return None


def run(args, compute: Callable[[], dict], print_table: Callable[[dict], None],
        report_what: str = "files") -> int:
    """Check the common flags, ``compute()`` the result (a bad configuration, airframe or
    cluster: one line, exit 2), then the output tail: ``--json-out``, ``--json`` or the table,
    the report line. Returns the exit code."""
    bad = check_arguments(args)
    if bad:
        print(f"ftc-eval: error: {bad}", file=sys.stderr)
        return 2
    res = computed(compute)
    if res is None:
        return 2
    if args.json_out:
        try:
            with open(args.json_out, "w") as fh:
                json.dump(res, fh, indent=1)
        except OSError as exc:
            print(f"ftc-eval: error: --json-out {args.json_out}: {exc.strerror or exc}",
                  file=sys.stderr)
            return 2
    return output(res, args.json, print_table, "report", "Report", report_what, args.report)


def computed(compute: Callable[[], dict]) -> dict | None:
    """``compute()``; None after one line on stderr if the configuration, the airframe or the
    cluster is bad (``ConfigError``, ``AirframeError``, ``ExecutorError``, ``ValueError``)."""
    from aerosonde.airframe import AirframeError
    try:
        return compute()
    except (config.ConfigError, ExecutorError, AirframeError, ValueError) as exc:
        print(f"ftc-eval: error: {exc}", file=sys.stderr)
        return None


def output(res: dict, as_json: bool, print_table: Callable[[dict], None], files_key: str,
           files_title: str, files_what: str, files_dir: str | None, indent: int = 1) -> int:
    """The result on stdout: JSON (``as_json``) or the table, then, if ``res`` lists files
    under ``files_key``, the line ``{files_title}: N {files_what} in {files_dir}``. Returns 0."""
    if as_json:
        print(json.dumps(res, indent=indent))
    else:
        print_table(res)
        if files_key in res:
            print(f"{files_title}: {len(res[files_key])} {files_what} in {files_dir}")
    return 0


def plot_roc(ax, curves: list[dict], hours: float, y_label: str, log_y: bool) -> None:
    """One ROC panel: per detector (``curves``: {``detector``, ``fa_per_hour``, ``y``} with the
    operating point first) y against false alarms per hour along its threshold sweep; zero
    rates are drawn at half an alarm over the ``hours`` flown (dotted line)."""
    floor = 0.5 / hours
    for rc in curves:
        fa = np.array(rc["fa_per_hour"], float)
        y = np.array([np.nan if v is None else v for v in rc["y"]], float)
        o = np.argsort(fa, kind="stable")
        fa_p = np.where(fa > 0, fa, floor)
        col = COLORS.get(rc["detector"], None)
        ax.plot(fa_p[o], y[o], ".-", color=col, label=rc["detector"])
        ax.plot([fa_p[0]], [y[0]], "*", ms=11, color=col)
    ax.axvline(floor, color="0.6", lw=0.6, ls=":")
    ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel(f"false alarms / h ({hours:.2f} h; 0 drawn at {floor:.2g})", fontsize=8)
    ax.set_ylabel(y_label, fontsize=8)
