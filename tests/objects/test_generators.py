"""Generated instances: closed solids of plausible size with exact, geometrically meaningful grasps."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.objects import get_category
from regrasp.objects.spray_bottle import TRIGGER_RANGE_RAD, WRAP_DEPTH

from .conftest import all_instances

#: (min, max) of the largest bounding-box extent (m) per category over the size factor 0.7-1.4.
SIZE_RANGES = {"spray_bottle": (0.15, 0.45), "watering_can": (0.18, 0.6), "mug": (0.06, 0.2)}

CASES = all_instances()


def _inside(mesh: trimesh.Trimesh, point: np.ndarray) -> bool:
    return bool(mesh.contains(np.asarray(point)[None])[0])


def _distance(mesh: trimesh.Trimesh, point: np.ndarray) -> float:
    _, dist, _ = trimesh.proximity.closest_point(mesh, np.asarray(point)[None])
    return float(dist[0])


@pytest.mark.parametrize("name, i", CASES)
def test_mesh_is_a_closed_solid_of_plausible_size(instances, name, i):
    inst = instances[name][i]
    mesh = inst.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    assert np.isclose(mesh.volume, mesh.convex_hull.volume, rtol=0.9)  # sanity: not a sliver
    lo, hi = SIZE_RANGES[name]
    assert lo <= mesh.extents.max() <= hi
    assert abs(mesh.bounds[0, 2]) < 1e-6  # stands on z = 0
    assert 1000 <= len(mesh.faces) <= 8000  # moderate: rendered, simulated and registered many times
    for part in inst.meshes():
        assert part.is_watertight and part.volume > 0


@pytest.mark.parametrize("name, i", CASES)
def test_grasp_frame_is_a_rigid_transform(instances, name, i):
    T = instances[name][i].T_obj_functional
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("i", range(5))
def test_spray_bottle_trigger_grasp(instances, i):
    inst = instances["spray_bottle"][i]
    T, fp, trigger, mesh = inst.T_obj_functional, inst.functional_point, inst.trigger, inst.mesh
    assert trigger is not None
    # Convention: x_g = -y_obj, y_g = -z_obj, z_g = +x_obj; the origin is the centre of the index finger's
    # wrap circle: on the symmetry plane at the fingertip's height, WRAP_DEPTH in front of the neck's back.
    np.testing.assert_allclose(T[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)
    r_neck = float(inst.params["neck_radius"])
    np.testing.assert_allclose(T[:3, 3], [WRAP_DEPTH - r_neck, 0.0, fp[2]], atol=1e-12)
    origin, y_g, z_g = T[:3, 3], T[:3, 1], T[:3, 2]
    axis = np.array([0.0, 0.0, fp[2]])
    assert _inside(mesh, axis) and not _inside(trigger.mesh, origin)  # the origin: between neck axis and trigger
    assert 0.0 < origin[0] < fp[0]
    assert not _inside(mesh, axis - (r_neck + 0.001) * z_g)  # the neck's back, where the knuckles rest
    # The contact point lies on the trigger's front face (a vertex of it), on the -y half the right index
    # finger reaches, trigger_reach in front of the neck's back.
    assert _distance(trigger.mesh, fp) < 1e-6
    assert _distance(trigger.mesh, fp + 0.002 * np.array([1.0, 0, 0])) > 1e-4  # outward: the front side
    assert -0.5 * float(inst.params["trigger_width"]) < fp[1] < 0.0
    assert fp[0] == pytest.approx(float(inst.params["trigger_reach"]) - r_neck, abs=1e-9)
    # The lower fingers (22, 44, 65 mm below the index line) wrap the grip: solid on the neck's axis line,
    # free at the palm's side; the palm's plane behind the grip is free from above the index finger down
    # past the little finger (no shoulder or head in the way).
    for dy in (0.022, 0.044, 0.065, 0.075):
        assert _inside(mesh, axis + dy * y_g)
    palm_x = -r_neck - 0.002
    for dy in np.linspace(-0.015, 0.075, 10):
        for side in np.linspace(0.0, 0.09, 10):
            assert not _inside(mesh, np.array([palm_x, side, fp[2] - dy]))
    # The trigger hangs free of the bottle at rest and fully pulled, and pulling moves it toward the grip.
    np.testing.assert_allclose(np.linalg.norm(trigger.hinge_axis), 1.0)
    assert trigger.range_rad == TRIGGER_RANGE_RAD
    for angle in trigger.range_rad:
        overlap = trimesh.boolean.intersection([mesh, trigger.mesh_at(angle)], engine="manifold")
        assert overlap.volume < 1e-9
    pulled = trigger.transform_at(trigger.range_rad[1]) @ np.append(fp, 1.0)
    assert pulled[0] < fp[0] - 0.003
    # Short enough that the middle finger (its top 13.5 mm below the index line) passes under it.
    assert trigger.mesh.bounds[0, 2] > fp[2] - 0.010


@pytest.mark.parametrize("name", ["watering_can", "mug"])
@pytest.mark.parametrize("i", range(5))
def test_handle_grasp_surrounds_the_bar(instances, name, i):
    inst = instances[name][i]
    T, mesh = inst.T_obj_functional, inst.mesh
    origin, y_g, z_g = T[:3, 3], T[:3, 1], T[:3, 2]
    np.testing.assert_array_equal(inst.functional_point, origin)
    r = float(inst.params["handle_radius"]) * np.sqrt(float(inst.params["scale"]))
    # On the bar's centreline: inside the tube, the nearest surface one tube radius away.
    assert _inside(mesh, origin)
    assert _distance(mesh, origin) == pytest.approx(r, abs=0.0015)
    # Free space on both sides of the bar along the approach: the palm's side and the fingers' side.
    assert not _inside(mesh, origin - (r + 0.005) * z_g)
    assert not _inside(mesh, origin + (r + 0.005) * z_g)
    # The bar runs in the x-z plane; the fingers close around it along +-y_obj.
    assert abs(y_g[1]) < 1e-9 and abs(abs(T[1, 0]) - 1.0) < 1e-9
    if name == "mug":
        assert origin[0] > 0 and z_g[0] < -0.9  # handle on +x, approach toward the cup
    else:
        assert origin[0] < 0 and z_g[0] > 0.9  # back handle, approach toward the body


def test_spout_points_forward_and_handle_back():
    can = get_category("watering_can").canonical
    tip = can.mesh.vertices[np.argmax(can.mesh.vertices[:, 0])]
    assert tip[0] > 0.1 and tip[2] > 0.5 * can.mesh.extents[2]  # long spout rising toward +x


@pytest.mark.parametrize("name", ["spray_bottle", "watering_can", "mug"])
def test_instances_differ(name):
    group = get_category(name).training  # 16 / 8 / 8 draws
    volumes = np.array([inst.mesh.volume for inst in group])
    extents = np.array([inst.mesh.extents for inst in group])
    assert volumes.max() / volumes.min() > 2.0  # size factor 0.7-1.4 and proportions
    assert np.all(extents.max(axis=0) / extents.min(axis=0) > 1.25)
    # Proportions vary, not only the scale: height / largest width spreads too.
    ratio = extents[:, 2] / extents[:, :2].max(axis=1)
    assert ratio.max() / ratio.min() > 1.15
