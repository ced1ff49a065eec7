"""The direct L-BFGS-B driver against scipy.optimize.minimize: the same iterates, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.shape import lbfgs


def _problem(seed: int, n: int):
    rng = np.random.default_rng(seed)
    A, b, c = rng.normal(size=(40, n)), rng.normal(size=40), rng.uniform(0.1, 2.0)

    def f(x):  # a smooth robust (pseudo-Huber) least squares with a quartic term: not a quadratic
        r = A @ x - b
        h = np.sqrt(1.0 + (c * r) ** 2)
        return float(np.sum(h)) + 0.01 * float(x @ x) ** 2, A.T @ (c * c * r / h) + 0.04 * float(x @ x) * x

    return f, rng.normal(size=n)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 24), maxiter=st.sampled_from([1, 2, 5, 30]))
def test_same_iterate_and_value_as_scipy(seed, n, maxiter):
    f, x0 = _problem(seed, n)
    x, value = lbfgs.minimize_lbfgsb(f, x0, maxiter=maxiter)
    ref = scipy.optimize.minimize(f, x0, jac=True, method="L-BFGS-B", options={"maxiter": maxiter})
    np.testing.assert_array_equal(x, ref.x)
    assert value == ref.fun


def test_the_direct_driver_is_used_and_minimises():
    assert lbfgs._DIRECT  # SciPy's compiled step has the arguments the driver passes (else it falls back)
    f, x0 = _problem(1, 6)
    x, value = lbfgs.minimize_lbfgsb(f, x0, maxiter=200)
    assert value < f(x0)[0] and np.linalg.norm(f(x)[1]) < 1e-2 * np.linalg.norm(f(x0)[1])
    np.testing.assert_array_equal(x0, _problem(1, 6)[1])  # x0 left as it was


@pytest.mark.parametrize("maxiter", [1, 5])
def test_the_fallback_gives_the_same(monkeypatch, maxiter):
    f, x0 = _problem(7, 9)
    direct = lbfgs.minimize_lbfgsb(f, x0, maxiter=maxiter)
    monkeypatch.setattr(lbfgs, "_DIRECT", False)
    fallback = lbfgs.minimize_lbfgsb(f, x0, maxiter=maxiter)
    np.testing.assert_array_equal(direct[0], fallback[0])
    assert direct[1] == fallback[1]
