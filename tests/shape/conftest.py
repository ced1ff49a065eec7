"""Fixtures of the shape tests: a toy category (see shape_toys) and its shape space, built once."""

from __future__ import annotations

import pytest
from shape_toys import TOY_CONFIG, ToyCategory, make_category

from regrasp.shape.space import ShapeSpace


@pytest.fixture(scope="module", autouse=True)
def _single_blas_thread():
    # The shape tests multiply small matrices, where BLAS threads only cost synchronisation; on a shared
    # two-core machine multi-threaded BLAS made them ~6x slower (90 s instead of 14 s).
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is in the test extra
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="session")
def toy_category() -> ToyCategory:
    return make_category()


@pytest.fixture(scope="session")
def toy_space(toy_category: ToyCategory) -> ShapeSpace:
    return ShapeSpace.build(toy_category, config=TOY_CONFIG)
