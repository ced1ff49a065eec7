"""Fixtures of the shape tests: a toy category (see shape_toys) and its shape space, built once."""

from __future__ import annotations

import pytest
from shape_toys import TOY_CONFIG, ToyCategory, make_category

from regrasp.shape.space import ShapeSpace


@pytest.fixture(scope="session")
def toy_category() -> ToyCategory:
    return make_category()


@pytest.fixture(scope="session")
def toy_space(toy_category: ToyCategory) -> ShapeSpace:
    return ShapeSpace.build(toy_category, config=TOY_CONFIG)
