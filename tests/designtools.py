"""Dump everything designed from a configuration, for comparing BLAS kernels (test_design_repro).

``python tests/designtools.py OUT.npz`` writes, for the default configuration at 50, 100, 250 and
1000 Hz, every array of :func:`ftc_service.core.design.design` (observer W, L, H, T, whitening,
SPRT, isolation, the LQG bank, MMST), the core's derived arrays, and the residual, innovation
and SPRT traces of a short closed-loop batch, plus the OpenBLAS kernel(s) numpy and scipy run
(``corename:<library>``), so a parent process can run it under several ``OPENBLAS_CORETYPE``
values and compare.
"""
from __future__ import annotations

import ctypes
import dataclasses
import glob
import os
import sys
from typing import Any

import numpy as np

RATES_HZ = (50.0, 100.0, 250.0, 1000.0)


def openblas_corenames() -> dict[str, str]:
    """{library: OpenBLAS core name} for the OpenBLAS builds numpy and scipy load (may be {}).

    Asked of the libraries themselves (``openblas_get_corename``), so it shows which kernel
    ``OPENBLAS_CORETYPE`` actually selected.
    """
    import numpy
    import scipy
    import scipy.linalg  # loads scipy's OpenBLAS
    out: dict[str, str] = {}
    for pkg in (numpy, scipy):
        libdir = os.path.dirname(str(pkg.__file__)) + ".libs"
        for path in sorted(glob.glob(os.path.join(libdir, "*openblas*.so*"))):
            lib = ctypes.CDLL(path)
            for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                        "openblas_get_corename64_", "openblas_get_corename"):
                fn = getattr(lib, sym, None)
                if fn is not None:
                    fn.restype = ctypes.c_char_p
                    out[f"{pkg.__name__}:{os.path.basename(path)}"] = fn().decode()
                    break
    if not out:
        try:
            import threadpoolctl
        except ImportError:
            return out
        for info in threadpoolctl.threadpool_info():
            if info.get("internal_api") == "openblas" and info.get("architecture"):
                out[os.path.basename(info["filepath"])] = info["architecture"]
    return out


def flatten(obj, prefix: str, out: dict[str, np.ndarray]) -> None:
    """Every number and array reachable from ``obj`` (dataclasses, tuples), keyed by path."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            if f.name != "cfg":
                flatten(getattr(obj, f.name), f"{prefix}.{f.name}", out)
    elif isinstance(obj, (tuple, list)):
        for i, v in enumerate(obj):
            flatten(v, f"{prefix}[{i}]", out)
    elif isinstance(obj, np.ndarray) and obj.dtype.kind in "biuf":
        out[prefix] = np.asarray(obj, float)
    elif isinstance(obj, (bool, int, float, np.number)):
        out[prefix] = np.asarray(obj, float)


def design_arrays(rates=RATES_HZ) -> dict[str, np.ndarray]:
    """Every designed array at each rate, the core's derived arrays and a short batch's traces."""
    import config
    from ftc_service.core import Core
    from ftc_service.core.design import design
    from ftc_service.evaluation.scenario import fault_rows, run_batch
    cfg = config.load()
    out: dict[str, np.ndarray] = {}
    for rate in rates:
        d = design(cfg, rate)
        key = f"{rate:g}Hz"
        flatten(d, key, out)
        core = Core(d, 1)
        for name in ("_Linv", "_logdet", "_ss_gain"):
            out[f"{key}.core.{name}"] = np.asarray(getattr(core, name), float)
    # the extensions' bank models too (the sensor models: the worst-conditioned DAREs, whose
    # solutions differed by 1.1e-9 relative between kernels at 1 kHz before lti.dare_filter)
    ext = config.load(overrides={"isolation": {"sensors": True, "second_fault": True},
                                 "mmst": {"models": list(config.MODEL_NAMES)}})
    for rate in (100.0, 1000.0):
        flatten(design(ext, rate), f"ext.{rate:g}Hz", out)
    d = design(cfg, 100.0)
    specs = [None, config.parse_fault_spec("aileron:abrupt@1.0:magnitude=0.05"),
             config.parse_fault_spec("rudder:incipient@1.0:rate=0.1"),
             config.parse_fault_spec("aileron:intermittent@1.0:amplitude=1,period=0.5,width=0.03")]
    tr = run_batch(d, fault_rows(specs), 2.0, seed=3, record=True)
    for name in ("residual", "innovation", "sprt", "u", "phi", "fault", "controller"):
        out[f"trace.{name}"] = np.asarray(tr.rec[name], float)
    out["trace.first_detection_s"] = tr.first_detection_s
    out["trace.ise_phi"] = tr.ise_phi
    return out


def main(path: str) -> None:
    arrays = design_arrays()
    names = openblas_corenames()
    out: dict[str, Any] = {**arrays, **{f"corename:{k}": np.array(v) for k, v in names.items()}}
    np.savez(path, **out)


if __name__ == "__main__":
    main(sys.argv[1])
