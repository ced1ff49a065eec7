"""Categories: cached, paper-sized training sets, seeds disjoint from test seeds, reproducible draws."""

from __future__ import annotations

import numpy as np
import pytest

import regrasp.objects as objects
from regrasp.errors import ConfigError, InputError, UnknownNameError
from regrasp.objects import CATEGORY_NAMES, TRAINING_SEED_BASE, Category, generate_instance, get_category
from regrasp.objects.category import _module
from regrasp.objects.params import Choice, Uniform, canonical_params

PUBLIC = [
    "CATEGORY_NAMES", "TRAINING_SEED_BASE", "TRAINING_SIZES", "Category", "HingedPart", "ObjectInstance",
    "clean_mesh", "generate_instance", "get_category", "has_functional_grasp", "load_instance", "load_instances",
    "load_mesh", "parse_annotation", "prepare_mesh", "save_instance", "save_mesh", "load_user_category",
]


def test_public_api_is_there():
    for name in PUBLIC:
        assert hasattr(objects, name), name
        assert name in objects.__all__


def test_training_sets_have_the_papers_sizes_and_disjoint_seeds():
    sizes = {"spray_bottle": 16, "watering_can": 8, "mug": 8}
    for name in CATEGORY_NAMES:
        cat = get_category(name)
        assert get_category(name) is cat  # cached
        assert len(cat.training) == sizes[name]
        assert cat.training[0] is cat.canonical and cat.canonical.seed is None
        seeds = [inst.seed for inst in cat.training[1:]]
        assert all(s is not None and s >= TRAINING_SEED_BASE for s in seeds)
        assert len({inst.id for inst in cat.training}) == len(cat.training)
        volumes = [inst.mesh.volume for inst in cat.training]
        assert len(set(np.round(volumes, 12))) == len(volumes)  # all different shapes


def test_test_seeds_outside_the_test_range_are_refused():
    cat = get_category("mug")
    for bad in (-1, TRAINING_SEED_BASE, TRAINING_SEED_BASE + 3, True, 1.5, "3"):
        with pytest.raises(ConfigError):
            cat.generate(bad)  # type: ignore[arg-type]


def test_generation_is_reproducible_and_seed_dependent():
    a, b, c = generate_instance("mug", 5), generate_instance("mug", 5), generate_instance("mug", 6)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.params == b.params and a.params != c.params
    assert a.id == "mug_000005" and a.seed == 5


def test_canonical_takes_mid_range_parameters():
    for name in CATEGORY_NAMES:
        space = _module(name).PARAMS
        params = get_category(name).canonical.params
        assert params == canonical_params(space)
        for key, spec in space.items():
            if isinstance(spec, Uniform) and spec.canonical is None:
                assert params[key] == pytest.approx(0.5 * (spec.lo + spec.hi))
            elif isinstance(spec, Choice):
                assert params[key] in spec.options
        assert params["scale"] == 1.0


def test_unknown_category_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as info:
        get_category("teapot")
    for name in CATEGORY_NAMES:
        assert name in str(info.value)
    with pytest.raises(UnknownNameError):
        generate_instance("teapot", 0)


def test_user_category_cannot_generate():
    canonical = get_category("mug").canonical
    cat = Category("mine", canonical, [canonical])
    with pytest.raises(InputError):
        cat.generate(0)
