"""aerosonde-ftc supervisory service: FDI (left-EA observer, whitened SPRT), MMST-LQG, I/O shell.

The numerical core works on small matrices (tens of rows); multi-threaded BLAS only adds
contention on such sizes, so the package asks OpenBLAS/MKL for one thread unless the user said
otherwise (this must happen before numpy is first imported).
"""
import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
