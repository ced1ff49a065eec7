"""Generators over their whole parameter space, corners included (hypothesis draws the parameters)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.objects.category import CATEGORY_NAMES, _module
from regrasp.objects.params import Choice
from regrasp.objects.spray_bottle import WRAP_DEPTH


def _params(name: str):
    space = _module(name).PARAMS
    entries = {}
    for key, spec in space.items():
        if isinstance(spec, Choice):
            entries[key] = st.sampled_from(spec.options)
        else:  # the range's ends are where generators break, so draw them often
            entries[key] = st.one_of(st.sampled_from([spec.lo, spec.hi]), st.floats(spec.lo, spec.hi))
    return st.fixed_dictionaries(entries)


@pytest.mark.parametrize("name", CATEGORY_NAMES)
def test_every_parameter_draw_builds_a_closed_solid_with_a_valid_grasp(name):
    module = _module(name)

    @settings(max_examples=8, deadline=None, derandomize=True)
    @given(params=_params(name))
    def check(params):
        shape = module.build(params)
        assert shape.mesh.is_watertight and shape.mesh.volume > 0
        R = shape.T_obj_functional[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        origin = shape.T_obj_functional[:3, 3]
        if shape.trigger is None:
            assert shape.mesh.contains(origin[None])[0]  # inside the handle bar
        else:  # the index finger's wrap centre: in front of the neck's axis, behind the trigger
            assert shape.mesh.contains((origin - WRAP_DEPTH * 0.5 * shape.T_obj_functional[:3, 2])[None])[0]
            assert not shape.trigger.mesh.contains(origin[None])[0]
            assert shape.functional_point[0] > origin[0]
            pulled = shape.trigger.mesh_at(shape.trigger.range_rad[1])
            overlap = trimesh.boolean.intersection([shape.mesh, pulled], engine="manifold")
            assert overlap.volume < 1e-9

    check()
