"""The compiled kernel's :class:`StepResult` (``engine._KernelResult``: fields sliced from the
kernel's output rows when first read) behaves as the numpy reference's: a frozen dataclass with
the same fields, shapes and dtypes, each step's arrays its own (a kept result is not changed by
the next step), pickled and replaced as a dataclass."""
from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

import config
from ftc_service.core import Core, StepResult
from ftc_service.core.design import design


@pytest.fixture(scope="module")
def cores():
    d = design(config.load(), 100.0)
    ker = Core(d, 3)
    if ker.backend != "numba":
        pytest.fail(f"the compiled kernel did not load here ({ker.backend}); "
                    "this test is about its results")
    return ker, Core(d, 3, backend="numpy")


def _ys(n: int) -> np.ndarray:
    return np.random.default_rng(4).standard_normal((n, 3, 5)) * 1e-3


def test_fields_shapes_and_dtypes_match_the_reference(cores):
    ker, ref = cores
    for y in _ys(3):
        a, b = ker.step(y), ref.step(y)
    assert isinstance(a, StepResult) and dataclasses.is_dataclass(a)
    assert [f.name for f in dataclasses.fields(a)] == [f.name for f in dataclasses.fields(b)]
    for f in dataclasses.fields(b):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        assert va.shape == vb.shape, f.name
        assert va.dtype.kind == np.asarray(vb).dtype.kind, f.name
        assert getattr(a, f.name) is va                     # read once, then kept


def test_a_kept_result_is_not_changed_by_the_next_step(cores):
    ker, _ = cores
    ys = _ys(6)
    first = ker.step(ys[0])
    u_read = first.u.copy()
    unread = first                                         # no field read before the next step
    ker.step(ys[1] + 0.01)
    np.testing.assert_array_equal(first.u, u_read)
    later = [ker.step(y) for y in ys[2:]]
    assert not np.shares_memory(unread.residual, later[-1].residual)
    assert not np.shares_memory(later[0].u, later[1].u)


def test_frozen_pickled_and_replaced(cores):
    ker, _ = cores
    res = ker.step(_ys(1)[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.u = np.zeros((3, 2))
    back = pickle.loads(pickle.dumps(res))
    for f in dataclasses.fields(res):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(res, f.name))
    new = dataclasses.replace(res, u=np.ones((3, 2)))
    np.testing.assert_array_equal(new.u, np.ones((3, 2)))
    np.testing.assert_array_equal(new.kind, res.kind)
