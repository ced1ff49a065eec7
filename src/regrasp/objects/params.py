"""Parameter spaces of the procedural generators: continuous ranges and discrete choices.

A generator declares its parameters once, as a mapping name -> :class:`Uniform` or :class:`Choice`;
the same declaration gives a random draw (a novel or training instance) and the canonical values
(the "expert-chosen" mid-range instance). Parameters are drawn in declaration order, so a seed keeps
giving the same instance as long as the declaration does not change.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["Uniform", "Choice", "ParamSpace", "Params", "sample_params", "canonical_params"]

#: Generator parameters: floats (metres, radians, ratios) and strings (shape styles).
Params = dict[str, float | str]


@dataclass(frozen=True)
class Uniform:
    """A parameter drawn uniformly from [lo, hi]; ``canonical`` defaults to the midpoint."""

    lo: float
    hi: float
    canonical: float | None = None

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi))

    def centre(self) -> float:
        return 0.5 * (self.lo + self.hi) if self.canonical is None else self.canonical


@dataclass(frozen=True)
class Choice:
    """A style drawn uniformly from ``options``; ``canonical`` is the expert's pick."""

    options: tuple[str, ...]
    canonical: str

    def sample(self, rng: np.random.Generator) -> str:
        return self.options[int(rng.integers(len(self.options)))]

    def centre(self) -> str:
        return self.canonical


ParamSpace = Mapping[str, Uniform | Choice]


def sample_params(space: ParamSpace, rng: np.random.Generator) -> Params:
    """Return one random draw of every parameter of ``space`` (in declaration order)."""
    return {name: spec.sample(rng) for name, spec in space.items()}


def canonical_params(space: ParamSpace) -> Params:
    """Return the canonical (mid-range / expert-chosen) value of every parameter of ``space``."""
    return {name: spec.centre() for name, spec in space.items()}
