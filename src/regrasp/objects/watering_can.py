"""Procedural watering cans: a closed body, an arched handle, a long tapered spout, optionally a rose.

Layout in the object frame: the body stands on z = 0 around the z axis; the spout leaves the lower
front of the body and rises toward +x; the handle is a loop at the back (-x side), an arch over the
top as well (the back loop is always there and is the one held). Body and spout scale with
``scale``; the handle's tube and the free space for the fingers inside it with sqrt(scale), since
they are made for a hand.

The functional grasp is a power grasp around the handle bar, the bar along the grasp +y axis, the
approach (+z) toward the bar from outside, the origin on the bar's centreline at its middle:

* the back loop, always: palm toward +x_obj, index finger on top: x_g = -y_obj, y_g = -z_obj,
  z_g = +x_obj (as for the spray bottle).
"""

from __future__ import annotations

import numpy as np

from regrasp.objects.generator import GeneratedShape, handle_grasp_frame
from regrasp.objects.params import Choice, Params, ParamSpace, Uniform
from regrasp.objects.shapes import resample_path, sweep, unite, z_loft

__all__ = ["PARAMS", "build"]

PARAMS: ParamSpace = {
    "scale": Uniform(0.7, 1.4, canonical=1.0),
    "body_shape": Choice(("cylinder", "oval", "tapered"), canonical="cylinder"),
    "body_height": Uniform(0.15, 0.21),
    "body_radius": Uniform(0.055, 0.075),  # front-back (x) half width at the bottom
    "body_aspect": Uniform(0.6, 0.85),  # side / front-back width of oval bodies
    "body_taper": Uniform(0.15, 0.35),  # relative narrowing to the top of tapered bodies
    # Every can has the back loop that the functional hand holds; some add a carrying arch over the top.
    # (A category whose held handle sits in different places is not one shape space: a deformation field
    # from a back-handled canonical model cannot carry the grasp onto a top arch.)
    "handle_style": Choice(("back", "both"), canonical="back"),
    "handle_radius": Uniform(0.008, 0.012),  # tube radius of the handle bar
    "handle_gap": Uniform(0.03, 0.045),  # free space between body and bar (for the fingers)
    "handle_height": Uniform(0.45, 0.7),  # back loop's vertical extent per body height
    "handle_squareness": Uniform(2.0, 3.2),  # superellipse exponent of the handle's arc
    "arch_height": Uniform(0.05, 0.08),  # top arch's rise above the body
    "arch_span": Uniform(0.6, 0.9),  # top arch's span per available top width
    "spout_height": Uniform(0.1, 0.3),  # spout root per body height
    "spout_angle": Uniform(np.radians(30.0), np.radians(55.0)),
    "spout_length": Uniform(0.14, 0.22),  # outside the body
    "spout_root_radius": Uniform(0.012, 0.02),
    "spout_tip_radius": Uniform(0.005, 0.009),
    "spout_bend": Uniform(-0.05, 0.12),  # upward bow of the spout per length
    "rose": Choice(("none", "rose"), canonical="none"),
    "rose_radius": Uniform(0.02, 0.035),
    "rose_length": Uniform(0.015, 0.03),
}

_SECTIONS = 48
_EMBED = 0.012  # how deep attached tubes reach into the solid body (m)


def _f(params: Params, name: str) -> float:
    return float(params[name])


def build(params: Params) -> GeneratedShape:
    """Return the watering can of ``params`` (see PARAMS) with its functional (handle) grasp."""
    s = _f(params, "scale")
    sh = float(np.sqrt(s))
    shape = str(params["body_shape"])
    aspect = _f(params, "body_aspect") if shape == "oval" else 1.0
    taper = _f(params, "body_taper") if shape == "tapered" else 0.0
    height = _f(params, "body_height") * s
    radius = _f(params, "body_radius") * s
    r_bottom, r_top = 0.01 * s, 0.02 * s

    def inset(z: np.ndarray) -> np.ndarray:
        low = np.where(z < r_bottom, r_bottom - np.sqrt(np.maximum(r_bottom**2 - (r_bottom - z) ** 2, 0.0)), 0.0)
        zt = z - (height - r_top)
        high = np.where(zt > 0, r_top - np.sqrt(np.maximum(r_top**2 - zt**2, 0.0)), 0.0)
        return low + high

    def half_x(z: np.ndarray) -> np.ndarray:
        return radius * (1.0 - taper * np.clip(z / height, 0.0, 1.0)) - inset(z)

    def half_y(z: np.ndarray) -> np.ndarray:
        return aspect * radius * (1.0 - taper * np.clip(z / height, 0.0, 1.0)) - inset(z)

    z = np.concatenate([
        r_bottom * (1.0 - np.cos(np.linspace(0.0, 0.5 * np.pi, 4))),
        np.linspace(r_bottom, height - r_top, 10)[1:-1],
        height - r_top + r_top * np.sin(np.linspace(0.0, 0.5 * np.pi, 6)),
    ])
    parts = [z_loft(z, half_x, half_y, 2.0, sections=_SECTIONS)]

    # Spout: a tapered tube from inside the lower front body, rising toward +x along a gentle bow.
    angle = _f(params, "spout_angle")
    r0, r1 = _f(params, "spout_root_radius") * s, _f(params, "spout_tip_radius") * s
    z_root = max(_f(params, "spout_height") * height, r_bottom + r0 + 0.005)
    x_root = 0.5 * float(half_x(np.array([z_root]))[0])
    inside = x_root / np.cos(angle)  # length until the axis leaves the body (about)
    total = inside + _f(params, "spout_length") * s
    d = np.array([np.cos(angle), 0.0, np.sin(angle)])
    up = np.array([-np.sin(angle), 0.0, np.cos(angle)])
    p0 = np.array([x_root, 0.0, z_root])
    p1 = p0 + 0.5 * total * d + _f(params, "spout_bend") * total * up
    p2 = p0 + total * d
    t = np.linspace(0.0, 1.0, 40)[:, None]
    bezier = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2
    spout_path, arc = resample_path(bezier, 24)
    frac = np.clip((arc - inside) / max(arc[-1] - inside, 1e-9), 0.0, 1.0)
    r_spout = r0 + (r1 - r0) * frac
    parts.append(sweep(spout_path, r_spout, r_spout, sections=20))
    if params["rose"] == "rose":
        tip_dir = spout_path[-1] - spout_path[-2]
        tip_dir /= np.linalg.norm(tip_dir)
        r_rose, l_rose = _f(params, "rose_radius") * s, _f(params, "rose_length") * s
        steps = np.linspace(-0.004, l_rose, 6)
        rose_path = spout_path[-1] + steps[:, None] * tip_dir
        r_rose_path = np.interp(steps, [0.0, l_rose], [r1, r_rose])
        parts.append(sweep(rose_path, r_rose_path, r_rose_path, sections=32))

    # Handles: tubes whose ends run straight into the body, so the union closes cleanly.
    r_handle = _f(params, "handle_radius") * sh
    gap = _f(params, "handle_gap") * sh
    n = _f(params, "handle_squareness")
    style = str(params["handle_style"])
    # The back loop (the functional handle) is always built.
    z_hi = height - r_top - r_handle - 0.01
    z_lo = max(z_hi - _f(params, "handle_height") * height, r_bottom + r_handle + 0.01)
    zc, hh = 0.5 * (z_hi + z_lo), 0.5 * (z_hi - z_lo)
    tt = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 80)
    zz = zc + hh * np.sign(np.sin(tt)) * np.abs(np.sin(tt)) ** (2.0 / n)
    reach = (_EMBED + gap + r_handle) * np.abs(np.cos(tt)) ** (2.0 / n)
    xx = -(half_x(zz) - _EMBED) - reach
    back_path, _ = resample_path(np.column_stack([xx, np.zeros_like(xx), zz]), 41)
    parts.append(sweep(back_path, r_handle, r_handle, sections=20))
    if style == "both":
        # The arch may stand on the rounded top edge: its ends sink into the surface wherever they land.
        a_mid = float(half_x(np.array([height - r_top]))[0]) - r_handle
        centre = -0.1 * a_mid
        half_span = _f(params, "arch_span") * 0.85 * a_mid
        z_edge = np.linspace(height, height - r_top, 20)
        widest = abs(centre) + half_span + r_handle + 0.001
        z_end = float(np.interp(widest, half_x(z_edge), z_edge)) - 0.008
        rise = height + _f(params, "arch_height") * sh - z_end
        tt = np.linspace(0.0, np.pi, 80)
        xx = centre + half_span * np.sign(np.cos(tt)) * np.abs(np.cos(tt)) ** (2.0 / n)
        zz = z_end + rise * np.abs(np.sin(tt)) ** (2.0 / n)
        top_path, _ = resample_path(np.column_stack([xx, np.zeros_like(xx), zz]), 41)
        parts.append(sweep(top_path, r_handle, r_handle, sections=20))

    mesh = unite(parts, "watering can")
    T = handle_grasp_frame(back_path, toward_body=np.array([1.0, 0.0, 0.0]), bar_down=np.array([0.0, 0.0, -1.0]))
    return GeneratedShape(mesh, None, T, T[:3, 3].copy())
