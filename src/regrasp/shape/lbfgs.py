"""Unbounded L-BFGS-B: SciPy's routine driven without :func:`scipy.optimize.minimize`'s wrappers.

Shape registration solves a few dozen small problems per view (7 to 20 parameters, 5 iterations each).
There ``scipy.optimize.minimize(method="L-BFGS-B")`` spent more time in its Python set-up and function
wrappers (about 0.5 ms a call) than in the cost. :func:`minimize_lbfgsb` calls the same compiled
``setulb`` step with the same settings and the same sequence of function values, so it returns the same
iterate bit for bit (tests compare the two); where SciPy's private step routine is missing or its
signature differs (another SciPy version), it falls back to ``scipy.optimize.minimize`` itself.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import scipy.optimize

__all__ = ["minimize_lbfgsb"]

#: SciPy's L-BFGS-B defaults (``scipy.optimize.minimize``'s options): memory, ftol, gtol, line-search steps.
_MAXCOR, _FTOL, _GTOL, _MAXLS = 10, 2.2204460492503131e-09, 1e-5, 20

try:  # the compiled step SciPy's own driver calls (SciPy >= 1.15: the C translation, task as two ints)
    from scipy.optimize import _lbfgsb as _compiled

    _SETULB: Callable[..., None] | None = getattr(_compiled, "setulb", None)
except ImportError:  # pragma: no cover - another SciPy layout
    _SETULB = None

FunAndGrad = Callable[[npt.NDArray[np.float64]], tuple[float, npt.NDArray[np.float64]]]


def _scipy(fun_and_grad: FunAndGrad, x0: npt.NDArray[np.float64], maxiter: int) -> tuple[npt.NDArray[np.float64],
                                                                                          float]:
    res = scipy.optimize.minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B", options={"maxiter": maxiter})
    return res.x, float(res.fun)


def _direct(fun_and_grad: FunAndGrad, x0: npt.NDArray[np.float64], maxiter: int) -> tuple[npt.NDArray[np.float64],
                                                                                           float]:
    """SciPy's ``_minimize_lbfgsb`` loop without bounds, callback or function-count limit (15000)."""
    assert _SETULB is not None
    m = _MAXCOR
    x = np.array(x0, dtype=np.float64).ravel()
    n = x.shape[0]
    factr = _FTOL / np.finfo(float).eps
    nbd = np.zeros(n, np.int32)
    low, high = np.zeros(n, np.float64), np.zeros(n, np.float64)
    f: float | npt.NDArray[np.float64] = np.array(0.0, dtype=np.float64)
    g = np.zeros((n,), dtype=np.float64)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task = np.zeros(2, dtype=np.int32)
    ln_task = np.zeros(2, dtype=np.int32)
    lsave = np.zeros(4, dtype=np.int32)
    isave = np.zeros(44, dtype=np.int32)
    dsave = np.zeros(29, dtype=np.float64)
    iterations = 0
    last_x: npt.NDArray[np.float64] | None = None
    while True:
        g = g.astype(np.float64)
        _SETULB(m, x, low, high, nbd, f, g, factr, _GTOL, wa, iwa, task, lsave, isave, dsave, _MAXLS, ln_task)
        if task[0] == 3:  # f and g at the current x (SciPy's wrapper re-uses them where x did not move)
            if last_x is None or not np.array_equal(x, last_x):
                last_x = x.copy()
                value, grad = fun_and_grad(x.copy())
                f, g = float(value), np.atleast_1d(grad)
        elif task[0] == 1:  # a new iterate
            iterations += 1
            if iterations >= maxiter:
                task[0], task[1] = 5, 504
        else:
            break
    return x, float(f)


def _signature_ok() -> bool:
    """Whether the compiled step takes SciPy 1.15+'s arguments: checked once on a 2-parameter quadratic."""
    if _SETULB is None:
        return False

    def quad(x: npt.NDArray[np.float64]) -> tuple[float, npt.NDArray[np.float64]]:
        return float(x @ x + x[0]), 2.0 * x + np.array([1.0, 0.0])

    try:
        x, f = _direct(quad, np.array([1.0, -2.0]), 5)
    except (TypeError, ValueError, IndexError):
        return False
    xs, fs = _scipy(quad, np.array([1.0, -2.0]), 5)
    return bool(np.array_equal(x, xs) and f == fs)


_DIRECT = _signature_ok()


def minimize_lbfgsb(fun_and_grad: FunAndGrad, x0: npt.NDArray[np.float64], *,
                    maxiter: int) -> tuple[npt.NDArray[np.float64], float]:
    """Return (x, f(x)): what ``scipy.optimize.minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B",
    options={"maxiter": maxiter})`` returns as ``res.x`` and ``res.fun``, unbounded.

    fun_and_grad: x (n,) -> (cost, gradient (n,)); called with a copy of the iterate.
    """
    if _DIRECT:
        return _direct(fun_and_grad, x0, maxiter)
    return _scipy(fun_and_grad, x0, maxiter)
