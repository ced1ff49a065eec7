"""Procedural spray bottles: body, shoulder, neck, trigger-sprayer head with nozzle, hinged trigger.

Layout in the object frame: the body stands on z = 0; the neck rises on the z axis into the sprayer
head, which reaches forward (+x) to the nozzle; the trigger hangs below the head on the +x side of the
neck, hinged about +y near its top, and a positive angle pulls its lower end back toward the neck.
The body scales with ``scale``; the sprayer (neck, head, trigger) with sqrt(scale), because sprayers
are made for a hand and vary far less than bottles do.

The functional grasp (index fingertip on the trigger): the palm behind the neck on its -x side,
approach +x_obj, index finger on top, so the grasp frame's axes are x_g = -y_obj, y_g = -z_obj,
z_g = +x_obj; its origin lies on the neck's axis at the height of the trigger contact point.
"""

from __future__ import annotations

import numpy as np
import trimesh

from regrasp.objects.generator import GeneratedShape, frame_from_axes
from regrasp.objects.instance import HingedPart
from regrasp.objects.params import Choice, Params, ParamSpace, Uniform
from regrasp.objects.shapes import loft, planar_frames, superellipse, sweep, unite, z_loft

__all__ = ["PARAMS", "TRIGGER_RANGE_RAD", "build"]

#: Trigger travel: rest (0) to fully pulled.
TRIGGER_RANGE_RAD = (0.0, 0.35)
#: Free space kept between trigger and bottle, at rest and fully pulled (m).
_CLEARANCE = 0.003

PARAMS: ParamSpace = {
    "scale": Uniform(0.7, 1.4, canonical=1.0),
    "body_shape": Choice(("round", "oval", "rounded_box"), canonical="oval"),
    "body_height": Uniform(0.13, 0.17),
    "body_width": Uniform(0.08, 0.10),  # front-back (x) extent at scale 1
    "body_aspect": Uniform(0.55, 0.85),  # side (y) / front-back width; round bodies use 1
    "body_squareness": Uniform(3.5, 6.0),  # superellipse exponent of rounded-box bodies
    "body_taper": Uniform(-0.12, 0.12),  # relative width change from bottom to top
    "waist": Uniform(0.0, 0.08),  # relative inward waist at mid height
    "shoulder_height": Uniform(0.02, 0.045),
    "neck_radius": Uniform(0.012, 0.016),
    "neck_extra": Uniform(0.008, 0.018),  # neck length beyond the trigger's
    "head_length": Uniform(0.055, 0.075),  # from the neck axis to the head's front
    "head_height": Uniform(0.026, 0.036),
    "head_width": Uniform(0.026, 0.034),
    "head_slope": Uniform(0.0, 0.35),  # relative drop of the head's top toward the front
    "nozzle_radius": Uniform(0.004, 0.007),
    "nozzle_length": Uniform(0.006, 0.014),
    "trigger_length": Uniform(0.035, 0.05),
    "trigger_curve": Uniform(0.05, 0.3),  # forward sweep of the trigger's lower end, per length
    "trigger_thickness": Uniform(0.005, 0.008),
    "trigger_width": Uniform(0.012, 0.018),
    "finger_at": Uniform(0.3, 0.45),  # index fingertip position down the trigger, per length
}

_SECTIONS = 48


def _f(params: Params, name: str) -> float:
    return float(params[name])


def build(params: Params) -> GeneratedShape:
    """Return the spray bottle of ``params`` (see PARAMS) with its trigger and functional grasp."""
    s = _f(params, "scale")
    sh = float(np.sqrt(s))
    shape = str(params["body_shape"])
    aspect = 1.0 if shape == "round" else _f(params, "body_aspect")
    exponent = _f(params, "body_squareness") if shape == "rounded_box" else 2.0

    height = _f(params, "body_height") * s
    half_x = 0.5 * _f(params, "body_width") * s
    half_y = half_x * aspect
    taper, waist = _f(params, "body_taper"), _f(params, "waist")
    fillet = 0.008 * s
    r_neck = _f(params, "neck_radius") * sh
    h_shoulder = _f(params, "shoulder_height") * s

    t_len = _f(params, "trigger_length") * sh
    t_thick = _f(params, "trigger_thickness") * sh
    t_width = _f(params, "trigger_width") * sh
    neck_len = t_len + _f(params, "neck_extra") * sh
    z_shoulder_top = height + h_shoulder
    z_head = z_shoulder_top + neck_len  # bottom of the sprayer head

    def body_scale(z: np.ndarray) -> np.ndarray:
        u = np.clip(z / height, 0.0, 1.0)
        return (1.0 + taper * (u - 0.5)) * (1.0 - waist * np.sin(np.pi * u) ** 2)

    # Body rings: rounded bottom edge (quarter circle), the body, an elliptic shoulder into the neck.
    z_fillet = fillet * (1.0 - np.cos(np.linspace(0.0, 0.5 * np.pi, 4)))
    inset = fillet - np.sqrt(np.maximum(fillet**2 - (fillet - z_fillet) ** 2, 0.0))
    z_body = np.linspace(fillet, height, 13)[1:]
    u_sh = np.linspace(0.0, 1.0, 9)[1:]
    top = body_scale(np.array([height]))[0]
    ax_top, ay_top = half_x * top, half_y * top
    round_off = np.sqrt(1.0 - u_sh**2)
    z = np.concatenate([z_fillet, z_body, height + h_shoulder * u_sh, [z_head + 0.004]])
    ax = np.concatenate([
        half_x * body_scale(z_fillet) - inset, half_x * body_scale(z_body),
        r_neck + (ax_top - r_neck) * round_off, [r_neck],
    ])
    ay = np.concatenate([
        half_y * body_scale(z_fillet) - inset, half_y * body_scale(z_body),
        r_neck + (ay_top - r_neck) * round_off, [r_neck],
    ])
    ex = np.concatenate([
        np.full(len(z_fillet) + len(z_body), exponent), exponent + (2.0 - exponent) * u_sh, [2.0],
    ])
    body = z_loft(z, ax, ay, ex, sections=_SECTIONS)

    # Hinge far enough forward that the fully pulled trigger still clears the neck.
    hinge_x = r_neck + 0.5 * t_thick + t_len * np.sin(TRIGGER_RANGE_RAD[1]) + _CLEARANCE
    x_back = -(r_neck + 0.004 * sh)
    x_front = max(_f(params, "head_length") * sh, hinge_x + 0.5 * t_thick + 0.012)
    head_h = _f(params, "head_height") * sh
    head_w = 0.5 * _f(params, "head_width") * sh
    slope = _f(params, "head_slope")
    bevel = 0.003 * sh
    xs = np.concatenate([[x_back, x_back + bevel], np.linspace(x_back + 2 * bevel, x_front - bevel, 6), [x_front]])
    shrink = np.array([0.85] + [1.0] * (len(xs) - 2) + [0.85])
    hs = head_h * (1.0 - slope * np.clip(xs / x_front, 0.0, 1.0)) * shrink
    ws = head_w * shrink
    sec = superellipse(32, 4.0)
    rings = np.stack([
        np.column_stack([np.full(len(sec), x), w * sec[:, 0], z_head + 0.5 * h + 0.5 * h * sec[:, 1]])
        for x, w, h in zip(xs, ws, hs)
    ])
    head = loft(
        rings,
        start=np.array([xs[0], 0.0, z_head + 0.5 * hs[0]]),
        end=np.array([xs[-1], 0.0, z_head + 0.5 * hs[-1]]),
    )

    h_front = hs[-1]
    r_noz = min(_f(params, "nozzle_radius") * sh, 0.35 * h_front)
    l_noz = _f(params, "nozzle_length") * sh
    T_noz = trimesh.transformations.rotation_matrix(0.5 * np.pi, [0.0, 1.0, 0.0])
    T_noz[:3, 3] = [x_front + 0.5 * l_noz - 0.002, 0.0, z_head + 0.5 * h_front]
    nozzle = trimesh.creation.cylinder(radius=r_noz, height=l_noz + 0.004, sections=16, transform=T_noz)

    mesh = unite([body, head, nozzle], "spray bottle")

    # Trigger: a curved, rounded-rectangle bar hanging below the head; its front face is the +normal side.
    z_top = z_head - _CLEARANCE
    s_fp = _f(params, "finger_at") * t_len
    s_path = np.unique(np.concatenate([np.linspace(0.0, t_len, 12), [s_fp]]))
    curve = _f(params, "trigger_curve")
    path = np.column_stack([
        hinge_x + t_len * curve * (s_path / t_len) ** 2, np.zeros_like(s_path), z_top - s_path,
    ])
    trigger_mesh = sweep(path, 0.5 * t_thick, 0.5 * t_width, sections=16, exponent=4.0)
    _, normals, _ = planar_frames(path)
    i_fp = int(np.searchsorted(s_path, s_fp))
    functional_point = path[i_fp] + 0.5 * t_thick * normals[i_fp]
    trigger = HingedPart(
        mesh=trigger_mesh,
        hinge_point=np.array([hinge_x, 0.0, z_top - 0.003]),
        hinge_axis=np.array([0.0, 1.0, 0.0]),
        range_rad=TRIGGER_RANGE_RAD,
    )

    T_obj_functional = frame_from_axes(
        y=np.array([0.0, 0.0, -1.0]), z=np.array([1.0, 0.0, 0.0]),
        origin=np.array([0.0, 0.0, functional_point[2]]),
    )
    return GeneratedShape(mesh, trigger, T_obj_functional, functional_point)
