"""Joint-limit proximity cost of the paper's handover search, eqs. (1)-(2), batched.

Eq. (1): ``delta_i = min(|upper_i - theta_i|, |theta_i - lower_i|)``, the distance of joint i to its
nearest limit. Eq. (2): ``c = mean_i (delta_i^2 / eps^2 - 2 delta_i / eps + 1) = mean_i (1 - delta_i / eps)^2``.

Two deliberate readings of the paper, which states that ``c`` lies in [0, 1] and that ``eps`` is "the
maximum proximity to the joint limits":

* As printed, the per-joint term is a parabola that grows again past ``delta = eps`` (it is 1 again at
  ``delta = 2 eps``). We clip ``delta`` at ``eps``: a joint farther than ``eps`` from both limits costs 0,
  so every term, and ``c``, stays in [0, 1] as the paper says.
* A joint outside its limits has ``delta`` = 0 (cost 1, as at the limit), not its distance to the limit
  it passed, which would make configurations far outside the limits look cheap.
"""

from __future__ import annotations

import numpy as np

from regrasp.errors import ConfigError, ShapeError
from regrasp.typing import FloatArray, check_array

__all__ = ["joint_limit_proximity", "joint_limit_cost"]


def _limits(lower: object, upper: object, n: int) -> tuple[FloatArray, FloatArray]:
    lo = check_array("lower", lower, (n,))
    hi = check_array("upper", upper, (n,))
    if np.any(hi < lo):
        raise ShapeError("joint limits", expected="lower <= upper for every joint", got=f"{lo} > {hi}")
    return lo, hi


def joint_limit_proximity(q: object, lower: object, upper: object) -> FloatArray:
    """Return (B, n) ``delta``, eq. (1): each joint's distance to its nearest limit (0 outside the limits).

    Args:
        q: (B, n) joint configurations.
        lower, upper: (n,) joint limits.
    """
    theta = check_array("q", q, ("B", None))
    lo, hi = _limits(lower, upper, theta.shape[1])
    delta = np.minimum(np.abs(hi - theta), np.abs(theta - lo))
    inside = (theta >= lo) & (theta <= hi)
    return np.where(inside, delta, 0.0)


def joint_limit_cost(q: object, lower: object, upper: object, *, epsilon: float) -> FloatArray:
    """Return (B,) joint-limit proximity costs in [0, 1], eq. (2) with ``delta`` clipped at ``epsilon``.

    1 means every joint at (or beyond) a limit, 0 every joint at least ``epsilon`` from both limits.

    Args:
        q: (B, n) joint configurations.
        lower, upper: (n,) joint limits.
        epsilon: the proximity (rad, or m for slide joints) from which a joint stops costing.

    Raises:
        ConfigError: ``epsilon`` not > 0.
        ShapeError, NonFiniteError: malformed arrays.
    """
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise ConfigError("epsilon", expected="a finite value > 0", got=repr(epsilon))
    delta = np.minimum(joint_limit_proximity(q, lower, upper), epsilon)
    ratio = delta / epsilon
    terms = ratio * ratio - 2.0 * ratio + 1.0  # eq. (2) term by term, == (1 - ratio)^2
    if terms.shape[1] == 0:
        return np.zeros(terms.shape[0])
    return np.mean(terms, axis=1)
