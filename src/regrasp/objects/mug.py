"""Procedural mugs: an open cup (a revolved profile with a real wall and floor) and a handle on +x.

The cup is one closed solid: outer wall, rounded lip, inner wall, floor -- so the cavity is open to
the top and the mesh is still watertight (its volume is the ceramic's). The handle is a tube along a
superelliptic loop in the x-z plane whose ends run horizontally into the middle of the wall. The cup
scales with ``scale``; the handle tube and the finger space with sqrt(scale).

Functional grasp: a power grasp around the handle bar from the +x side, palm toward the cup, index
finger on top: x_g = +y_obj, y_g = -z_obj (about; along the bar), z_g = -x_obj; the origin is on the
bar's centreline at its middle.
"""

from __future__ import annotations

import numpy as np

from regrasp.objects.generator import GeneratedShape, handle_grasp_frame
from regrasp.objects.params import Params, ParamSpace, Uniform
from regrasp.objects.shapes import loft, resample_path, superellipse, sweep, unite

__all__ = ["PARAMS", "build"]

PARAMS: ParamSpace = {
    "scale": Uniform(0.7, 1.4, canonical=1.0),
    "height": Uniform(0.085, 0.105),
    "radius": Uniform(0.036, 0.045),  # outer radius at the bottom
    "taper": Uniform(-0.08, 0.15),  # relative radius change from bottom to rim
    "wall": Uniform(0.003, 0.006),
    "floor": Uniform(0.006, 0.01),
    "handle_radius": Uniform(0.005, 0.008),
    "handle_gap": Uniform(0.018, 0.03),  # free space between wall and bar (for the fingers)
    "handle_height": Uniform(0.45, 0.75),  # per cup height
    "handle_offset": Uniform(-0.04, 0.06),  # handle centre above mid height, per cup height
    "handle_squareness": Uniform(2.0, 3.2),
}

_SECTIONS = 48


def _f(params: Params, name: str) -> float:
    return float(params[name])


def build(params: Params) -> GeneratedShape:
    """Return the mug of ``params`` (see PARAMS) with its functional (handle) grasp."""
    s = _f(params, "scale")
    sh = float(np.sqrt(s))
    height = _f(params, "height") * s
    r_bottom = _f(params, "radius") * s
    r_rim = r_bottom * (1.0 + _f(params, "taper"))
    wall = _f(params, "wall") * sh
    floor = _f(params, "floor") * sh
    foot = 0.003 * s

    def outer(z: np.ndarray) -> np.ndarray:
        return r_bottom + (r_rim - r_bottom) * z / height

    # Profile (radius, z) from the outer bottom edge over the lip down to the floor's inner edge.
    a = np.linspace(0.0, 0.5 * np.pi, 4)
    z_foot = foot * (1.0 - np.cos(a))
    r_foot = outer(z_foot) - foot + foot * np.sin(a)
    z_out = np.linspace(foot, height - 0.5 * wall, 8)[1:]
    lip = np.linspace(0.0, np.pi, 7)[1:-1]
    lip_centre = outer(np.array([height - 0.5 * wall]))[0] - 0.5 * wall
    r_lip = lip_centre + 0.5 * wall * np.cos(lip)
    z_lip = height - 0.5 * wall + 0.5 * wall * np.sin(lip)
    z_in = np.linspace(height - 0.5 * wall, floor, 8)
    profile_r = np.concatenate([r_foot, outer(z_out), r_lip, outer(z_in) - wall])
    profile_z = np.concatenate([z_foot, z_out, z_lip, z_in])
    circle = superellipse(_SECTIONS, 2.0)
    rings = np.stack([np.column_stack([r * circle, np.full(_SECTIONS, zz)]) for r, zz in zip(profile_r, profile_z)])
    cup = loft(rings, start=np.zeros(3), end=np.array([0.0, 0.0, floor]))

    r_handle = _f(params, "handle_radius") * sh
    gap = _f(params, "handle_gap") * sh
    n = _f(params, "handle_squareness")
    zc = height * (0.5 + _f(params, "handle_offset"))
    hh = 0.5 * _f(params, "handle_height") * height
    hh = min(hh, height - 0.5 * wall - r_handle - 0.006 - zc, zc - floor - r_handle - 0.003)
    tt = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 80)
    zz = zc + hh * np.sign(np.sin(tt)) * np.abs(np.sin(tt)) ** (2.0 / n)
    reach = (0.5 * wall + gap + r_handle) * np.abs(np.cos(tt)) ** (2.0 / n)
    xx = outer(zz) - 0.5 * wall + reach  # ends in the middle of the wall, clear of the cavity
    path, _ = resample_path(np.column_stack([xx, np.zeros_like(xx), zz]), 41)
    handle = sweep(path, r_handle, r_handle, sections=20)

    mesh = unite([cup, handle], "mug")
    T = handle_grasp_frame(path, toward_body=np.array([-1.0, 0.0, 0.0]), bar_down=np.array([0.0, 0.0, -1.0]))
    return GeneratedShape(mesh, None, T, T[:3, 3].copy())
