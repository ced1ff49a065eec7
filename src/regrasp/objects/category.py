"""Object categories: a canonical instance, a training set and a generator of novel test instances.

Seeds. Every generated instance comes from one integer seed (``numpy.random.default_rng(seed)`` draws
its parameters). Test / novel instances use seeds in ``[0, TRAINING_SEED_BASE)``; training instance
``i`` of a category uses ``TRAINING_SEED_BASE + i``, and :meth:`Category.generate` refuses seeds
outside the test range -- so a test instance can never be a training instance (up to a parameter
draw repeating, which continuous parameters make impossible in practice). The canonical instance is
not drawn at all: it takes the mid-range ("expert-chosen") value of every parameter and has seed None.

Training sets follow the paper's sizes (16 spray bottles, 8 watering cans; 8 mugs): the canonical
instance first, then ``count - 1`` drawn ones, since the paper's canonical model is one of the
training meshes.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from regrasp.errors import ConfigError, InputError, UnknownNameError
from regrasp.objects import mug, spray_bottle, watering_can
from regrasp.objects.instance import ObjectInstance
from regrasp.objects.params import Params, canonical_params, sample_params

__all__ = [
    "CATEGORY_NAMES",
    "TRAINING_SEED_BASE",
    "TRAINING_SIZES",
    "Category",
    "get_category",
    "build_instance",
    "generate_instance",
    "check_test_seed",
]

#: First seed of the training instances; test seeds lie below it.
TRAINING_SEED_BASE = 2**31
_GENERATORS: dict[str, ModuleType] = {
    "spray_bottle": spray_bottle,
    "watering_can": watering_can,
    "mug": mug,
}
#: Names of the built-in (generated) categories.
CATEGORY_NAMES: tuple[str, ...] = tuple(_GENERATORS)
#: Training-set size per built-in category (canonical included), as in the paper (mugs: as cans).
TRAINING_SIZES: dict[str, int] = {"spray_bottle": 16, "watering_can": 8, "mug": 8}


@dataclass(frozen=True, eq=False)
class Category:
    """A category of objects sharing geometry and usage.

    Attributes:
        name: category name.
        canonical: the canonical instance (its functional grasp is the one transferred to novel ones).
        training: the training instances (shape space, perception), ``training[0]`` is the canonical.
        generator: seed -> novel instance, or None for user categories made of meshes only.
    """

    name: str
    canonical: ObjectInstance
    training: list[ObjectInstance]
    generator: Callable[[int], ObjectInstance] | None = None

    def generate(self, seed: int) -> ObjectInstance:
        """Return the novel (test) instance of ``seed``, 0 <= seed < TRAINING_SEED_BASE.

        Raises:
            ConfigError: the seed is negative, too large or in the training range.
            InputError: the category has no generator (a user category).
        """
        if self.generator is None:
            raise InputError(f"category {self.name!r}", expected="a generated category to draw instances from",
                             got="a user category (meshes only)")
        return self.generator(seed)


def build_instance(name: str, params: Params, *, id: str, seed: int | None) -> ObjectInstance:
    """Return the instance of built-in category ``name`` built from generator ``params``."""
    shape = _module(name).build(params)
    return ObjectInstance(
        id=id, category=name, mesh=shape.mesh, T_obj_functional=shape.T_obj_functional,
        functional_point=shape.functional_point, trigger=shape.trigger, params=dict(params), seed=seed,
    )


def _module(name: str) -> ModuleType:
    try:
        return _GENERATORS[name]
    except KeyError:
        raise UnknownNameError(f"category {name!r}", expected="one of " + ", ".join(CATEGORY_NAMES)) from None


def _drawn(name: str, seed: int, id: str) -> ObjectInstance:
    params = sample_params(_module(name).PARAMS, np.random.default_rng(seed))
    return build_instance(name, params, id=id, seed=seed)


def check_test_seed(seed: object) -> None:
    """Raise ConfigError unless ``seed`` is an integer in the test range [0, TRAINING_SEED_BASE)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= int(seed) < TRAINING_SEED_BASE:
        raise ConfigError(
            "test instance seed", expected=f"an integer in [0, {TRAINING_SEED_BASE})",
            got=repr(seed), hint="seeds from TRAINING_SEED_BASE on are reserved for the training set",
        )


def generate_instance(name: str, seed: int) -> ObjectInstance:
    """Return the novel (test) instance ``seed`` of built-in category ``name`` (no training set is built).

    Raises:
        UnknownNameError: unknown category.
        ConfigError: the seed is not an integer in [0, TRAINING_SEED_BASE).
    """
    _module(name)
    check_test_seed(seed)
    return _drawn(name, int(seed), f"{name}_{int(seed):06d}")


@functools.cache
def get_category(name: str) -> Category:
    """Return the built-in category ``name`` (built once per process, then cached).

    Raises:
        UnknownNameError: ``name`` is not one of :data:`CATEGORY_NAMES`.
    """
    module = _module(name)
    canonical = build_instance(name, canonical_params(module.PARAMS), id=f"{name}_canonical", seed=None)
    training = [canonical] + [
        _drawn(name, TRAINING_SEED_BASE + i, f"{name}_train_{i:02d}") for i in range(1, TRAINING_SIZES[name])
    ]
    return Category(name=name, canonical=canonical, training=training,
                    generator=functools.partial(generate_instance, name))
