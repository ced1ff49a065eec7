"""Shared instances for the object tests: a few seeds per category, built once per session."""

from __future__ import annotations

import pytest

from regrasp.objects import CATEGORY_NAMES, ObjectInstance, generate_instance, get_category

SEEDS = (0, 1, 7, 123)


@pytest.fixture(scope="session")
def instances() -> dict[str, list[ObjectInstance]]:
    """Canonical plus a few novel instances per built-in category."""
    out = {}
    for name in CATEGORY_NAMES:
        canonical = get_category(name).canonical
        out[name] = [canonical] + [generate_instance(name, seed) for seed in SEEDS]
    return out


def all_instances() -> list[tuple[str, int]]:
    """(category, index) pairs to parametrise tests over the ``instances`` fixture."""
    return [(name, i) for name in CATEGORY_NAMES for i in range(len(SEEDS) + 1)]
