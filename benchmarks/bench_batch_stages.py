"""Where the compiled batch path's time goes: CPU cycles per row-step of every stage of
``kernel.step`` and of ``kernel.fly``'s plant and bookkeeping (a profiling harness, not a
figure against a target).

    .venv/bin/python -m benchmarks.bench_batch_stages [--runs 1000] [--duration 10]
                                                      [--rate 100] [--repeat 1] [--chunk ROWS]

It flies ``bench_batch``'s workload (``--runs`` rows, half with an abrupt aileron fault at 5 s)
through ``scenario.run_batch`` with an *instrumented copy* of ``ftc_service/core/kernel.py``:
its source with a time-stamp counter read (``llvm.readcyclecounter``, i.e. ``rdtsc``) inserted
at each stage boundary of ``step`` (the anchors in ``STAGES``) and around ``fly``'s call of the
step, compiled as a module of its own under ``<tmp>/ftc-stage-kernel-<uid>/`` (numba's cache
there: ~2.5 min of CPU the first time for a given kernel source). The product kernel is not
touched; the copy computes the same results (``--check`` compares the flight's summaries
with the product kernel's, same seed). The counter reads cost ~20 cycles each, ~30 of them per
chunk step (``scenario._ROW_CHUNK`` rows, a few more per row with a declared fault): ~1 % of
the figures. Cycles are the counter's (constant rate: ``constant_tsc``; wall-clock, so an
interval over ``CAP`` ticks, a preemption on a loaded machine, is counted and left out),
converted to ns with its rate measured against ``perf_counter``.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ftc_service  # noqa: E402,F401  (single-threaded BLAS before numpy is imported)

# isort: split

import numpy as np  # noqa: E402

import config  # noqa: E402
from benchmarks._common import load1  # noqa: E402
from benchmarks.bench_batch import batch_rows  # noqa: E402
from ftc_service.core import kernel_status  # noqa: E402
from ftc_service.core.design import design  # noqa: E402
from ftc_service.evaluation import scenario  # noqa: E402

KERNEL = Path(__file__).resolve().parents[1] / "ftc_service" / "core" / "kernel.py"

# (label, the first line of ``step``'s body that starts the stage); each stage runs to the
# next anchor, the last to the end of the step
STAGES = (
    ("views and scratch", "    dims = _iv(pi, I_DIMS)"),
    ("inputs", "    # -- inputs:"),
    ("0 applied input", "    # -- 0:"),
    ("1 observer residual", "    # -- 1:"),
    ("2 whitening (both models)", "    # -- 2:"),
    ("2 model-error bound", "    if dims[D_BOUND]:"),
    ("3 SPRT", "    # -- 3:"),
    ("3 noise-model choice", "    # (robust) the noise-model choice"),
    ("3b GLR, sensor innovations", "    # -- 3b:"),
    ("evidence windows", "    # the evidence window of every SPRT test"),
    ("4 estimate, declare (+ row tails)", "    # -- 4:"),
    ("4 episode isolation", "        diff = chi2_sum[1, b] - chi2_sum[0, b]"),
    ("4 sensor/second stage", "        prev_iso = iso_s[b]"),
    ("4 classify", "        if fault[b] and iso_s[b] >= 0 and ((surf_kind"),
    ("4 latch, clear", "        if (not fault[b]) or iso_s[b] < 0 or (ext and"),
    ("4 r_prev, evidence zeroing", "    for i in range(p):\n        for b in range(B):\n"
                                   "            if run[b]:\n                r_prev"),
    ("5 bank seed, C, Linv, J", "    # -- 5:"),
    ("5 switching", "    act = _iv(pi, I_ACT)"),
    ("5 bank M, G", "    Xpost[:, :] = X"),
    ("5b tracking, command", "    bd = scal[S_BLEND]"),
    ("6 authority", "    # -- 6:"),
    ("7 bank A, Bu predictions", "    # -- 7:"),
    ("7 observer prediction, outputs", "    Ad = _fm(pf, pi, F_AD, (n, n))"),
)
FLY = ("fly: y = C x + D delta + v", "fly: bookkeeping and plant")
NS = len(STAGES)
ROWSTEPS = NS + len(FLY)        # slot counting the row-steps flown
STEP_DEF = "def step(pf, pi, sf, si, sb, y, ua, of, oi, ob):"
FLY_CALL = "            step(pf, pic, cf, ci, cb, y, ua_none, of, oi, ob)"
FLY_DEF_END = "        det_t, counts, pic, cf, ci, cb, Bc, nout):"
FLY_LOOP = "            t = kk * T"
# the first line after the loop over periods: the scatter of the chunk's transposed plant state
# (its loop's two header lines before it)
FLY_END = "                x[r0 + c, q] = xT[q, c]"

RDTSC = '''
from numba.extending import intrinsic as _intrinsic
from llvmlite import ir as _ir


@_intrinsic
def _rdtsc(typingctx):
    def codegen(context, builder, sig, args):
        fn = cgutils.get_or_insert_function(builder.module, _ir.FunctionType(_ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return types.int64(), codegen
'''


CAP = 200_000      # counter ticks: a longer interval was a preemption (counted, not summed)


def _tick(indent: str, slot: int) -> str:
    return (f"{indent}_t1 = _rdtsc()\n{indent}if _t1 - _t0 < {CAP}:\n"
            f"{indent}    _tacc[{slot}] += _t1 - _t0\n{indent}else:\n"
            f"{indent}    _tacc[{ROWSTEPS + 1}] += 1\n{indent}_t0 = _t1\n")


def instrumented_source(src: str) -> str:
    """kernel.py's source with the counter reads inserted (module docstring)."""
    lines = src.splitlines(keepends=True)
    out: list[str] = []
    in_step = False
    nxt = 0
    for li, ln in enumerate(lines):
        s = ln.rstrip("\n")
        ahead = "".join(lines[li:li + 4])
        if s == STEP_DEF:
            out.append(s[:-2] + ", _tacc):\n")
            in_step = True
            continue
        if in_step and nxt < NS and ahead.startswith(STAGES[nxt][1]):
            ind = s[:len(s) - len(s.lstrip())]
            out.append(f"{ind}_t0 = _rdtsc()\n" if nxt == 0 else _tick(ind, nxt - 1))
            nxt += 1
        elif in_step and s.startswith("# ------") and "flights" in s:
            # the step's end: the blank lines before this heading belong to the step's body
            while out and out[-1].strip() == "":
                out.pop()
            out.append(_tick("    ", NS - 1) + "\n\n")
            in_step = False
        if s == FLY_CALL:
            out.append(_tick("            ", NS))
            out.append(FLY_CALL[:-1] + ", _tacc)\n")
            out.append("            _t0 = _rdtsc()\n")
            out.append(f"            _tacc[{ROWSTEPS}] += R\n")
            continue
        if s == FLY_DEF_END:
            out.append(s[:-2] + ", _tacc):\n")
            continue
        if s == FLY_END:
            # the end of the loop over periods: before the scatter loop's two header lines
            out.insert(len(out) - 2, _tick("            ", NS + 1))
        out.append(ln)
        if s == FLY_LOOP:
            out.append("            _t0 = _rdtsc()\n")
    if nxt != NS:
        raise SystemExit(f"stage anchor not found in kernel.py: {STAGES[nxt][1]!r}")
    text = "".join(out)
    for needle in ("_tacc):", FLY_CALL[:-1] + ", _tacc)"):
        if needle not in text:
            raise SystemExit(f"fly anchor not found in kernel.py: {needle!r}")
    text = text.replace("from .state import", "from ftc_service.core.state import")
    head, sep, rest = text.partition("\nfrom ftc_service.core.state import")
    line_end = rest.index("\n")
    return head + sep + rest[:line_end + 1] + RDTSC + rest[line_end + 1:]


def load_instrumented():
    """The instrumented kernel module (compiled on first use, cached under <tmp>)."""
    src = instrumented_source(KERNEL.read_text())
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    where = Path(tempfile.gettempdir()) / f"ftc-stage-kernel-{uid}"
    where.mkdir(exist_ok=True)
    name = "ftc_stage_kernel_" + hashlib.sha1(src.encode()).hexdigest()[:12]
    path = where / f"{name}.py"
    if not path.exists():
        path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def tsc_hz(mod) -> float:
    """The counter's rate, against perf_counter over 0.2 s."""
    import numba

    @numba.njit
    def read():
        return mod._rdtsc()
    read()
    t0, c0 = time.perf_counter(), read()
    time.sleep(0.2)
    t1, c1 = time.perf_counter(), read()
    return (c1 - c0) / (t1 - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=0, metavar="ROWS",
                    help="rows per compiled chunk (scenario._ROW_CHUNK; default its own)")
    ap.add_argument("--check", action="store_true",
                    help="also fly the product kernel and compare the summaries")
    a = ap.parse_args(argv)
    if a.chunk > 0:
        scenario._ROW_CHUNK = a.chunk
    st = kernel_status()
    if st.kernel is None:
        print(f"no compiled kernel: {st.line}")
        return 1
    t0 = time.process_time()
    mod = load_instrumented()
    d = design(config.load(), a.rate)
    fr = batch_rows(a.runs)
    tacc = np.zeros(ROWSTEPS + 2, np.int64)
    fly = mod.fly

    def wrapped(*args):
        return fly(*args, tacc)
    scenario._FLY[:] = [wrapped]
    scenario.run_batch(d, batch_rows(2), 0.1)          # compiles (or loads) the copy
    print(f"# instrumented kernel ready in {time.process_time() - t0:.1f} s CPU ({mod.__file__})")
    hz = tsc_hz(mod)
    tacc[:] = 0
    load = load1()
    c0 = time.process_time()
    for i in range(a.repeat):
        tr = scenario.run_batch(d, fr, a.duration, seed=1 + i)
    cpu = time.process_time() - c0
    rs = int(tacc[ROWSTEPS])
    cyc = tacc[:ROWSTEPS].astype(float) / max(rs, 1)
    tot = cyc.sum()
    print(f"# {a.runs} runs x {a.duration:g} s at {a.rate:g} Hz x {a.repeat}, {len(d.bank)} "
          f"models; {rs} row-steps through fly (chunks of {scenario._ROW_CHUNK}); counter "
          f"{hz / 1e9:.3f} GHz; load {load:.2f} -> {load1():.2f}; process CPU "
          f"{cpu / max(rs, 1) * 1e9:.0f} ns per row-step (all of run_batch); "
          f"{tacc[ROWSTEPS + 1]} intervals over {CAP} ticks left out (preempted)")
    print(f"{'stage':<34} {'cycles/row-step':>16} {'ns/row-step':>12} {'share':>7}")
    for lab, c in zip([s[0] for s in STAGES] + list(FLY), cyc, strict=True):
        print(f"{lab:<34} {c:16.1f} {c / hz * 1e9:12.1f} {c / tot:7.1%}")
    print(f"{'total in fly':<34} {tot:16.1f} {tot / hz * 1e9:12.1f}")
    if a.check:
        scenario._FLY[:] = []
        ref = scenario.run_batch(d, fr, a.duration, seed=a.repeat)
        same = all(np.array_equal(getattr(ref, f), getattr(tr, f), equal_nan=True)
                   for f in scenario._ROW_FIELDS)
        print(f"# product kernel, same seed: summaries {'identical' if same else 'DIFFER'}")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
