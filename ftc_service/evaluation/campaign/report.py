"""The campaign's PNG report (``--report DIR``): delay distributions and CDFs per kind, delay
against magnitude per rate, the ROC, the ISE bars."""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from .. import cli_common as common
from .grid import UNITS
from .monitors import BASELINES
from .summary import RunDelays

__all__ = ["write_report"]


def write_report(res: dict, out_dir: str, runs: dict[float, RunDelays]) -> list[str]:
    """PNG figures (matplotlib Agg) into ``out_dir``; returns their paths.

    ``runs`` {rate: per-run delays (nan = missed)} from the campaign (not part of the JSON).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.lines
    import matplotlib.patches
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    files = []
    gr = res["grid"]
    rates = gr["rates_hz"]
    names = ("ftc",) + BASELINES
    colors = common.COLORS

    def save(fig, name, rect=(0, 0, 1, 1)):
        path = os.path.join(out_dir, name)
        fig.tight_layout(rect=rect)
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)

    # 1. delay distributions per kind: boxes of the per-run delays (detected runs) of every
    # detector, grouped by rate; and the main detector's empirical CDF including the misses
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    nd = len(names)
    for ax, kind in zip(axes.flat, gr["kinds"], strict=False):
        for ri, rate in enumerate(rates):
            rr = runs[rate]
            sel = rr.kind == kind
            for ni, n in enumerate(names):
                v = rr.delay[n][sel]
                x = ri * (nd + 1) + ni
                found = v[np.isfinite(v)] * 1e3
                if found.size:
                    bp = ax.boxplot([found], positions=[x], widths=0.7, whis=(5, 95),
                                    showfliers=True, flierprops=dict(ms=2), patch_artist=True)
                    for box in bp["boxes"]:
                        box.set_facecolor(colors[n])
                        box.set_alpha(0.6)
                ax.text(x, 0.01, f"{100 * np.isfinite(v).mean():.0f}%", fontsize=6,
                        ha="center", va="bottom", transform=ax.get_xaxis_transform(),
                        rotation=90, color=colors[n])
            ax.plot([ri * (nd + 1) - 0.5, ri * (nd + 1) + nd - 0.5], [1e3 / rate] * 2, "k:",
                    lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks([ri * (nd + 1) + (nd - 1) / 2 for ri in range(len(rates))])
        ax.set_xticklabels([f"{r:g} Hz" for r in rates])
        ax.set_title(kind)
        ax.set_ylabel("delay (ms), box 25-75 %, whiskers 5-95 %")
    handles: list[Any] = [matplotlib.patches.Patch(color=colors[n], alpha=0.6, label=n)
                          for n in names]
    handles.append(matplotlib.lines.Line2D([], [], color="k", ls=":", label="one sample"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle("Detection delay per kind, actuators and magnitudes pooled (boxes: detected "
                 "runs; percentages at the bottom: detected within the window). Residual "
                 "baselines and PX4 on the nominal-LQG flight.", fontsize=9)
    save(fig, "delay_by_kind.png", rect=(0, 0.04, 1, 1))

    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, kind in zip(axes.flat, gr["kinds"], strict=False):
        for ri, rate in enumerate(rates):
            rr = runs[rate]
            for ai, act in enumerate(gr["actuators"]):
                sel = (rr.kind == kind) & (rr.actuator == act)
                for key, ls in (("ftc", "-"), ("bound", "--")):
                    v = (rr.delay["ftc"] if key == "ftc" else rr.bound)[sel]
                    if not v.size:
                        continue
                    xs = np.sort(v[np.isfinite(v)]) * 1e3
                    ys = np.arange(1, xs.size + 1) / v.size
                    ax.step(np.r_[xs, gr["window_s"] * 1e3], np.r_[ys, ys[-1] if ys.size else 0],
                            where="post", color=f"C{ri}", ls=ls, lw=1.4 if ai == 0 else 0.8,
                            alpha=1.0 if ai == 0 else 0.7,
                            label=(f"{rate:g} Hz {act}" if key == "ftc" else None))
        ax.set_xscale("log")
        ax.set_ylim(0, 1.02)
        ax.set_title(kind)
        ax.set_xlabel("delay (ms)")
        ax.set_ylabel("fraction of runs detected")
    axes.flat[0].plot([], [], "k--", label="full-information bound")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("Service detector: CDF of the detection delay per kind (thick aileron, thin "
                 "rudder; a curve ending below 1 = missed runs)", fontsize=9)
    save(fig, "delay_cdf_by_kind.png")

    # 2. delay vs magnitude, one figure per rate
    mkinds = [k for k in gr["kinds"] if gr["magnitudes"][k][0] is not None]
    for rate in rates:
        fig, axes = plt.subplots(len(gr["actuators"]), len(mkinds),
                                 figsize=(4 * len(mkinds), 3.5 * len(gr["actuators"])),
                                 squeeze=False)
        for ai, act in enumerate(gr["actuators"]):
            for ki, kind in enumerate(mkinds):
                ax = axes[ai, ki]
                gs = [g for g in res["groups"] if g["rate_hz"] == rate and g["kind"] == kind
                      and g["actuator"] == act]
                mags = [g["magnitude"] for g in gs]
                for n in names:
                    med = [g["detectors"][n]["delay_s"]["median"] for g in gs]
                    ax.plot(mags, [np.nan if v is None else 1e3 * v for v in med], "o-",
                            color=colors[n], label=n, ms=4)
                bf = [g["bound_full_info_s"]["median"] for g in gs]
                ax.plot(mags, [np.nan if v is None else 1e3 * v for v in bf], "k--",
                        label="full-information bound")
                ax.axhline(1e3 / rate, color="k", ls=":", lw=0.8, label="one sample")
                if kind != "loss":
                    ax.set_xscale("log")
                ax.set_yscale("log")
                ax.set_xlabel(f"{kind} magnitude ({UNITS[kind]})", fontsize=8)
                ax.set_ylabel("median delay (ms)")
                ax.set_title(f"{act} {kind}", fontsize=9)
        axes[0, 0].legend(fontsize=6)
        fig.suptitle(f"Median detection delay vs magnitude at {rate:g} Hz (missing point: "
                     "no detection)")
        save(fig, f"delay_vs_magnitude_{rate:g}Hz.png")

    # 3. ROC
    fig, axes = plt.subplots(1, len(rates), figsize=(5 * len(rates), 4.2), squeeze=False)
    for ax, rate in zip(axes[0], rates, strict=True):
        hours = [x["hours"] for x in res["no_fault"]["per_rate"] if x["rate_hz"] == rate][0]
        curves = [{"detector": rc["detector"], "fa_per_hour": rc["fa_per_hour"],
                   "y": [None if v is None else 1e3 * v for v in rc["delay_s_median"]]}
                  for rc in res["roc"] if rc["rate_hz"] == rate]
        common.plot_roc(ax, curves, hours, "median delay over all fault runs (ms)", log_y=True)
        ax.set_title(f"ROC at {rate:g} Hz (* operating point)")
    axes[0, 0].legend(fontsize=7)
    save(fig, "roc.png")

    # 4. ISE bars, FTC vs nominal, at the largest magnitude of each kind
    fig, axes = plt.subplots(len(rates), 2, figsize=(14, 3.3 * len(rates)), squeeze=False)
    for ri, rate in enumerate(rates):
        for qi, q in enumerate(("phi", "beta")):
            ax = axes[ri, qi]
            labels, f_, n_ = [], [], []
            for kind in gr["kinds"]:
                mag = gr["magnitudes"][kind]
                m = None if mag[0] is None else max(mag, key=lambda v: abs(v - 1.0)
                                                    if kind == "loss" else v)
                for act in gr["actuators"]:
                    g = [g for g in res["groups"] if g["rate_hz"] == rate and g["kind"] == kind
                         and g["actuator"] == act and g["magnitude"] == m][0]
                    labels.append(f"{kind}\n{act}" + ("" if m is None else f" {m:g}"))
                    f_.append(g[f"ise_{q}"]["ftc_median"])
                    n_.append(g[f"ise_{q}"]["nominal_median"])
            pos = np.arange(len(labels))
            ax.bar(pos - 0.2, f_, 0.4, label="FTC")
            ax.bar(pos + 0.2, n_, 0.4, label="nominal LQG")
            ax.set_yscale("log")
            ax.set_xticks(pos)
            ax.set_xticklabels(labels, fontsize=6)
            ax.set_ylabel(f"median ISE {q} (rad^2 s)")
            ax.set_title(f"{rate:g} Hz, ISE of {q} over {gr['window_s']:g} s after onset "
                         "(largest magnitude)", fontsize=9)
            ax.legend(fontsize=7)
    save(fig, "ise_bars.png")
    return files

