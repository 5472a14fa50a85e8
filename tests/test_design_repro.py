"""The same configuration gives the same detector on every BLAS kernel (issue 9, part 1).

The residual subspace is fixed by the model, its basis by the canonical rule of
``observer.canonical_basis``, ranks by an explicit tolerance; what is left between kernels is
round-off. Checked three ways: the whole design and a short closed-loop batch computed in
subprocesses under three OpenBLAS kernels agree to 1e-9 relative; rotating every basis LAPACK
hands to the rules changes nothing; ``ftc-eval thesis`` gives the same JSON numbers on two kernels.
"""
import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import config
from ftc_service.core import observer
from ftc_service.core.design import design
from ftc_service.core.model import discretise

HERE = Path(__file__).resolve().parent
KERNELS = ("Haswell", "SkylakeX", "Sandybridge")
RTOL = 1e-9


def _env(kernel: str) -> dict:
    env = dict(os.environ, OPENBLAS_CORETYPE=kernel)
    env.pop("OPENBLAS_VERBOSE", None)
    return env


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to max |a| (0 for two empty or all-zero arrays)."""
    scale = max(float(np.abs(a).max(initial=0.0)), float(np.abs(b).max(initial=0.0)))
    return float(np.abs(a - b).max(initial=0.0)) / scale if scale > 0 else 0.0


def _kernel_dumps(tmp_path) -> dict[str, dict]:
    """{kernel: arrays} for each kernel OpenBLAS really ran (checked by asking the library)."""
    dumps, ran = {}, {}
    for k in KERNELS:
        path = tmp_path / f"{k}.npz"
        out = subprocess.run([sys.executable, str(HERE / "designtools.py"), str(path)],
                             check=False, env=_env(k), capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stderr[-3000:]
        with np.load(path) as z:
            arrays = {name: z[name] for name in z.files}
        cores = {n: str(arrays.pop(n)) for n in list(arrays) if n.startswith("corename:")}
        if not cores:
            pytest.fail("numpy/scipy are not on OpenBLAS here (the pinned wheels are): "
                        "OPENBLAS_CORETYPE selects nothing, the kernels cannot be compared")
        ran[k] = sorted(set(cores.values()))
        if ran[k] == [k]:
            dumps[k] = arrays
    if len(dumps) < 2:
        pytest.fail(f"fewer than two of {KERNELS} run on this CPU (OpenBLAS ran {ran}): "
                    "the kernels cannot be compared here")
    return dumps


@pytest.mark.e2e
def test_design_and_traces_identical_under_three_openblas_kernels(tmp_path):
    dumps = _kernel_dumps(tmp_path)
    ref_k, *others = list(dumps)
    ref = dumps[ref_k]
    assert any(n.endswith(".obs.W") for n in ref) and "trace.innovation" in ref
    for k in others:
        assert set(dumps[k]) == set(ref), (k, set(dumps[k]) ^ set(ref))
        worst = max((_rel_diff(ref[n], dumps[k][n]), n) for n in ref)
        assert worst[0] <= RTOL, f"{ref_k} vs {k}: {worst[1]} differs by {worst[0]:.3g} relative"


def _numbers(obj, path=""):
    """Flatten a JSON document into {path: value} for its numbers, {path: str} for the rest."""
    if isinstance(obj, dict):
        out = {}
        for key, v in obj.items():
            out.update(_numbers(v, f"{path}.{key}"))
        return out
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{path}[{i}]"))
        return out
    return {path: obj}


@pytest.mark.e2e
def test_ftc_eval_json_identical_under_two_kernels(tmp_path):
    docs = {}
    for k in KERNELS[:2]:
        out = subprocess.run(
            [sys.executable, "-m", "ftc_service.evaluation.evaluate", "thesis", "--runs", "5",
             "--fa-hours", "0.01", "--json", "--quiet"],
            check=False, env=_env(k), capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-3000:]
        doc = json.loads(out.stdout)
        doc.pop("wall_s")                                   # the one machine-dependent entry
        docs[k] = _numbers(doc)
    a, b = docs.values()
    assert a.keys() == b.keys()
    assert len([v for v in a.values() if isinstance(v, float)]) > 50     # delays, ISE, rates
    for key, va in a.items():
        vb = b[key]
        if isinstance(va, float) and isinstance(vb, float):
            assert math.isclose(va, vb, rel_tol=RTOL, abs_tol=1e-300), (key, va, vb)
        else:
            assert va == vb, (key, va, vb)


def _random_orthogonal(rng, n):
    Q, R = np.linalg.qr(rng.standard_normal((n, n)))
    return Q * np.sign(np.diag(R))                  # Haar-distributed, either determinant


@pytest.mark.parametrize("seed", range(40))
def test_rotating_every_basis_lapack_returns_changes_no_design(monkeypatch, seed):
    """LAPACK's bases reach the rules only through ``_left_null_basis`` and ``_row_basis``:
    rotate (and reflect) every one of them at random and the observer comes out the same."""
    cfg = config.load()
    m = discretise(cfg, 100.0)
    ref = observer.design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    # a case with freedom left in the remaining eigenvectors too: a 2-D disturbance, so 2 of
    # the 5 left eigenvectors are picked from multi-dimensional admissible sets (square C)
    E2 = np.column_stack([m.E_d[:, 0], np.arange(1.0, 6.0) * 1e-2])
    lam = np.exp(np.array([-11.5, -19.4, -2.07, -0.98, -0.42]) * m.T_s)
    ref2 = observer.left_eigenstructure_gain(m.A_d, m.C, E2, lam)
    assert ref2.p == 3
    rng = np.random.default_rng(seed)
    for name in ("_row_basis", "_left_null_basis"):
        real = getattr(observer, name)

        def rotated(M, rtol=observer.RANK_RTOL, real=real):
            B = real(M, rtol)
            return _random_orthogonal(rng, B.shape[0]) @ B
        monkeypatch.setattr(observer, name, rotated)
    got = observer.design_discrete(m.A_d, m.C, m.E_d, cfg.observer.eigenvalues, m.T_s)
    got2 = observer.left_eigenstructure_gain(m.A_d, m.C, E2, lam)
    for want, have in ((ref, got), (ref2, got2)):
        for name in ("W", "H", "L", "T"):
            assert _rel_diff(getattr(want, name), getattr(have, name)) < 1e-12, name


def _volume_reference(Q):
    """Oracle for rule 1 of ``canonical_basis``: the first k-subset of largest volume."""
    best, vol = None, -1.0
    for J in itertools.combinations(range(Q.shape[1]), Q.shape[0]):
        v = abs(np.linalg.det(Q[:, J]))
        if v > vol * (1 + 1e-6):
            best, vol = list(J), v
    return best


@pytest.mark.parametrize("seed", range(20))
def test_canonical_basis_depends_on_the_subspace_only(seed):
    rng = np.random.default_rng(100 + seed)
    m, s = 6, int(rng.integers(1, 6))
    Q = np.linalg.qr(rng.standard_normal((m, s)))[0].T             # (s, m) orthonormal rows
    B = observer.canonical_basis(Q)
    assert np.allclose(B @ B.T, np.eye(s), atol=1e-12)              # orthonormal
    assert np.allclose(B @ Q.T @ Q, B, atol=1e-12)                  # in the subspace
    for _ in range(5):
        assert _rel_diff(B, observer.canonical_basis(_random_orthogonal(rng, s) @ Q)) < 1e-12
    # the orthonormal basis closest to its reference rows: B R_J' symmetric positive definite
    # (so positive at its own coordinate), and no rotation of B is nearer
    J = _volume_reference(Q)
    BJ = B[:, J]
    assert np.allclose(BJ, BJ.T, atol=1e-12) and np.linalg.eigvalsh(BJ).min() > 0
    R_J = np.eye(m)[J]
    d0 = np.linalg.norm(B - R_J)
    for _ in range(20):
        assert np.linalg.norm(_random_orthogonal(rng, s) @ B - R_J) >= d0 - 1e-12


def test_canonical_basis_settles_exact_ties_by_order():
    """v = (e0 + e1)/sqrt 2: dropping sensor 0 or 1 is an exact tie; the rule keeps the first
    subset in lexicographic order, {0, 2, 3} (drops 1), whatever basis it is handed."""
    v = np.array([[1.0], [1.0], [0.0], [0.0]]) / np.sqrt(2)
    raw = observer._left_null_basis(v)
    rng = np.random.default_rng(5)
    for _ in range(20):
        B = observer.canonical_basis(_random_orthogonal(rng, 3) @ raw)
        assert np.allclose(B, [[0.5 ** 0.5, -0.5 ** 0.5, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                           atol=1e-12)


def test_canonical_null_space_of_the_model_reads_as_sensors():
    """Channel i is sensor J_i's output error with the disturbance direction projected out:
    beta, p, r, phi (psi, the sensor the disturbance dominates, is the one dropped)."""
    d = design(config.load(), 100.0)
    W = d.obs.W
    assert W.shape == (4, 5)
    assert np.array_equal(np.argmax(np.abs(W), axis=1), [0, 1, 2, 3])
    assert np.all(np.diag(W) > 0)
    v = d.model.C @ d.model.E_d[:, 0]
    assert np.argmax(np.abs(v)) == 4


@pytest.mark.parametrize("rate", [50.0, 100.0, 1000.0])
def test_tiny_perturbation_of_E_keeps_the_residual_count_a_real_coupling_does_not(rate):
    cfg = config.load()
    E = np.asarray(cfg.model.E, float)
    rng = np.random.default_rng(int(rate))
    base = design(cfg, rate)
    assert base.p == 4
    for eps in (1e-14, 1e-14 * np.abs(E).max(), 1e-12):
        pert = config.load(overrides={"model": {"E": (E + eps * rng.standard_normal(E.shape))
                                                .tolist()}})
        d = design(pert, rate)
        assert d.p == 4, eps
        assert _rel_diff(base.obs.W, d.obs.W) < 1e-9, eps
        assert _rel_diff(base.obs.L, d.obs.L) < 1e-9, eps
    # a genuine second disturbance direction (1e-6 relative) is one: a channel fewer
    coupled = config.load(overrides={"model": {"E": (E + 1e-6 * 15 * rng.standard_normal(
        E.shape)).tolist()}})
    assert design(coupled, rate).p == 3


def test_rank_tolerance_sits_between_round_off_and_coupling():
    m = discretise(config.load(), 100.0)
    s = np.linalg.svd(m.C @ m.E_d, compute_uv=False)
    assert s[0] > 0.4 and s[1] < 1e-15 * s[0]            # 0.42 and ~1e-17 (round-off)
    assert observer.numerical_rank(s) == 1
    assert observer.numerical_rank([1.0, 2e-9]) == 2 and observer.numerical_rank([1.0, 5e-10]) == 1
    assert observer.numerical_rank([0.0, 0.0]) == 0
