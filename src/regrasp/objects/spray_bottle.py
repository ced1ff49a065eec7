"""Procedural spray bottles: body, shoulder, grip, neck, trigger-sprayer head with nozzle, hinged trigger.

Layout in the object frame: the body stands on z = 0; above its shoulder rises the sprayer's grip (the
shroud a hand wraps), then a narrower neck into the sprayer head, which reaches forward (+x) to the
nozzle; the trigger hangs below the head in front of the neck (+x side), hinged about +y at its top,
and a positive angle pulls its lower end back toward the neck. The body scales with ``scale``; the
head and nozzle with sqrt(scale). Grip, neck and trigger do not scale: sprayers are made for a hand,
and the hand sets their proportions (below).

The functional grasp: palm behind the grip (-x side), approach +x_obj, index finger on top, so the
grasp frame's axes are x_g = -y_obj, y_g = -z_obj, z_g = +x_obj. Its origin is the centre of the circle
the curled index finger wraps, at the height of the fingertip's contact (``functional_point``):
``WRAP_DEPTH`` (21 mm) in front of the neck's back on the symmetry plane -- 9.5-11 mm in front of the
neck's axis, not on it, because the wrap circle (about 42 mm across) is wider than the neck at the
trigger. What fits the hand, measured in MuJoCo with the default robot's five-finger hand
(tests/sim/test_functional_grasp_fit.py):

* Closing pulls the grip 32-37 mm along the fingers (+y_obj of the hand, toward the thumb) until it
  sits against the thumb and the palm's edge; the object comes to rest there, not at the wrap centre.
  The trigger is placed for that pose: its front face ``trigger_reach`` (54.5-56.5 mm) in front of the
  neck's back, where the index fingertip lands when the index is at 55% of its range, and
  ``functional_point`` is on the face's -y half (the right index wraps in from the -y side and meets
  the face there, 6-7 mm from the centre line).
* The trigger is short: its lower end 5-6.5 mm below the index line, so that the middle finger (22 mm
  lower, wrapping the grip) does not block its travel; one finger pulls it.
* Below the trigger the grip is 34-40 mm wide and deep, its back flush with the neck's, and long
  (86-96 mm below the index line) so that the little finger and the heel of the palm stay clear of
  the shoulder (a shoulder within reach pushed the palm 22 mm into the bottle before).
* The shoulder is a cone. Contacts use CoACD convex parts: with a rounded (dome) shoulder, CoACD cut
  some grips 20-30 mm above their bottom, where the little finger closes, and the finger pushed the
  bottle along the seam by ~9 mm (the index then met the trigger too near its hinge); a cone's parts
  end at the grip's bottom.
* The head's back is flush with the neck's, so the palm's top edge passes under nothing.
* Bottles lighter than ~0.3 kg were thrown about by the closing fingers (a free object, no gravity):
  ``scale`` is kept at 0.9-1.25.
"""

from __future__ import annotations

import numpy as np
import trimesh

from regrasp.objects.generator import GeneratedShape, frame_from_axes
from regrasp.objects.instance import HingedPart
from regrasp.objects.params import Choice, Params, ParamSpace, Uniform
from regrasp.objects.shapes import loft, planar_frames, superellipse, sweep, unite

__all__ = ["PARAMS", "TRIGGER_RANGE_RAD", "WRAP_DEPTH", "build"]

#: Trigger travel: rest (0) to fully pulled.
TRIGGER_RANGE_RAD = (0.0, 0.35)
#: From the neck's back to the centre of the index finger's wrap circle, along +x_obj (m): the hand's
#: palm side 1 mm behind the neck, its index wrapping a ~42 mm circle round neck and trigger.
WRAP_DEPTH = 0.021
#: Free space kept between the trigger and the head above it (m).
_CLEARANCE = 0.003
#: The grip starts this far below the index finger's line (m): below the trigger's lower end, above
#: the next finger.
_GRIP_TOP = 0.0145
#: The trigger's front-face vertex the fingertip pulls: index of the cross-section vertex (of
#: ``_TRIGGER_SECTIONS``) on the front face's -y half (superellipse angle -22.5 degrees).
_TRIGGER_SECTIONS = 16
_FP_VERTEX = _TRIGGER_SECTIONS - 1

PARAMS: ParamSpace = {
    "scale": Uniform(0.9, 1.25, canonical=1.0),
    "body_shape": Choice(("round", "oval", "rounded_box"), canonical="oval"),
    "body_height": Uniform(0.11, 0.17),
    "body_width": Uniform(0.075, 0.10),  # front-back (x) extent at scale 1
    "body_aspect": Uniform(0.55, 0.85),  # side (y) / front-back width; round bodies use 1
    "body_squareness": Uniform(3.5, 6.0),  # superellipse exponent of rounded-box bodies
    "body_taper": Uniform(-0.12, 0.12),  # relative width change from bottom to top
    "waist": Uniform(0.0, 0.08),  # relative inward waist at mid height
    "shoulder_height": Uniform(0.02, 0.04),
    "neck_radius": Uniform(0.010, 0.0115),  # at the trigger (not scaled)
    "grip_depth": Uniform(0.017, 0.020),  # half front-back extent of the grip below the trigger
    "grip_width": Uniform(0.017, 0.020),  # half side extent
    "grip_squareness": Uniform(2.0, 3.0),  # superellipse exponent of the grip's section
    "grip_length": Uniform(0.086, 0.096),  # from the grip's bottom (shoulder top) up to the index line
    "head_length": Uniform(0.055, 0.075),  # from the neck axis to the head's front
    "head_height": Uniform(0.026, 0.036),
    "head_width": Uniform(0.026, 0.034),
    "head_slope": Uniform(0.0, 0.35),  # relative drop of the head's top toward the front
    "nozzle_radius": Uniform(0.004, 0.007),
    "nozzle_length": Uniform(0.006, 0.014),
    "trigger_above": Uniform(0.012, 0.014),  # hinge above the index line
    "trigger_below": Uniform(0.005, 0.0065),  # lower end below the index line
    "trigger_reach": Uniform(0.0545, 0.0565),  # from the neck's back to the trigger's face at the index line
    "trigger_tilt": Uniform(0.15, 0.3),  # rad; the lower end leans forward
    "trigger_curve": Uniform(0.0, 0.12),  # extra forward sweep of the lower end, per length
    "trigger_thickness": Uniform(0.005, 0.007),
    "trigger_width": Uniform(0.016, 0.020),
}

_SECTIONS = 48


def _f(params: Params, name: str) -> float:
    return float(params[name])


def _ring_stack(z: np.ndarray, cx: np.ndarray, ax: np.ndarray, ay: np.ndarray, ex: np.ndarray) -> trimesh.Trimesh:
    """Closed solid through superellipse rings at heights ``z`` centred at (cx, 0), half-axes ax, ay."""
    rings = np.stack([
        np.column_stack([c + a * sec[:, 0], b * sec[:, 1], np.full(len(sec), h)])
        for h, c, a, b, sec in zip(z, cx, ax, ay, (superellipse(_SECTIONS, float(e)) for e in ex))
    ])
    return loft(rings, start=np.array([cx[0], 0.0, z[0]]), end=np.array([cx[-1], 0.0, z[-1]]))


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
    h_shoulder = _f(params, "shoulder_height") * s
    r_neck = _f(params, "neck_radius")
    grip_a, grip_b = _f(params, "grip_depth"), _f(params, "grip_width")
    grip_x = grip_a - r_neck  # the grip's centre: its back flush with the neck's
    grip_e = _f(params, "grip_squareness")

    t_above, t_below = _f(params, "trigger_above"), _f(params, "trigger_below")
    t_thick = _f(params, "trigger_thickness")
    t_width = _f(params, "trigger_width")
    z_grip = height + h_shoulder  # the grip's bottom
    z_index = z_grip + _f(params, "grip_length")  # the index finger's line
    z_hinge = z_index + t_above
    z_head = z_hinge + _CLEARANCE  # bottom of the sprayer head

    def body_scale(z: np.ndarray) -> np.ndarray:
        u = np.clip(z / height, 0.0, 1.0)
        return (1.0 + taper * (u - 0.5)) * (1.0 - waist * np.sin(np.pi * u) ** 2)

    # Rings: rounded bottom edge (quarter circle), the body, a conical shoulder into the grip, the
    # grip, a short step in to the neck below the trigger, the neck up into the head.
    z_fillet = fillet * (1.0 - np.cos(np.linspace(0.0, 0.5 * np.pi, 4)))
    inset = fillet - np.sqrt(np.maximum(fillet**2 - (fillet - z_fillet) ** 2, 0.0))
    z_body = np.linspace(fillet, height, 13)[1:]
    u_sh = np.linspace(0.0, 1.0, 9)[1:]
    top = body_scale(np.array([height]))[0]
    ax_top, ay_top = half_x * top, half_y * top
    round_off = 1.0 - u_sh  # a cone: a rounded (dome) shoulder let CoACD cut the grip where the fingers are
    z_grip_top = z_index - _GRIP_TOP
    z_g = np.linspace(z_grip, z_grip_top, 6)[1:]
    n_lower = len(z_fillet) + len(z_body)
    z = np.concatenate([z_fillet, z_body, height + h_shoulder * u_sh, z_g, [z_grip_top + 0.0015, z_head + 0.004]])
    cx = np.concatenate([np.zeros(n_lower), grip_x * u_sh, np.full(len(z_g), grip_x), [0.0, 0.0]])
    ax = np.concatenate([
        half_x * body_scale(z_fillet) - inset, half_x * body_scale(z_body),
        grip_a + (ax_top - grip_a) * round_off, np.full(len(z_g), grip_a), [r_neck, r_neck],
    ])
    ay = np.concatenate([
        half_y * body_scale(z_fillet) - inset, half_y * body_scale(z_body),
        grip_b + (ay_top - grip_b) * round_off, np.full(len(z_g), grip_b), [r_neck, r_neck],
    ])
    ex = np.concatenate([
        np.full(n_lower, exponent), exponent + (grip_e - exponent) * u_sh, np.full(len(z_g), grip_e), [2.0, 2.0],
    ])
    body = _ring_stack(z, cx, ax, ay, ex)

    # Trigger: a rounded-rectangle bar from the hinge (its top, in front of the neck) down past the
    # index line, leaning forward; its front face is the +normal side.
    t_len = t_above + t_below
    tilt, curve = _f(params, "trigger_tilt"), _f(params, "trigger_curve")
    s_path = np.unique(np.concatenate([np.linspace(0.0, t_len, 10), [t_above]]))
    path = np.column_stack([
        s_path * np.tan(tilt) + t_len * curve * (s_path / t_len) ** 2, np.zeros_like(s_path), z_hinge - s_path,
    ])
    # Placed so that the fingertip's vertex lies ``trigger_reach`` in front of the neck's back.
    i_fp = int(np.searchsorted(s_path, t_above))
    k_fp = i_fp * _TRIGGER_SECTIONS + _FP_VERTEX
    shift = _f(params, "trigger_reach") - r_neck - sweep(path, 0.5 * t_thick, 0.5 * t_width,
                                                            sections=_TRIGGER_SECTIONS, exponent=4.0).vertices[k_fp, 0]
    path[:, 0] += shift
    hinge_x = float(shift)
    trigger_mesh = sweep(path, 0.5 * t_thick, 0.5 * t_width, sections=_TRIGGER_SECTIONS, exponent=4.0)
    functional_point = np.array(trigger_mesh.vertices[k_fp], dtype=np.float64)
    trigger = HingedPart(
        mesh=trigger_mesh,
        hinge_point=np.array([hinge_x, 0.0, z_hinge]),
        hinge_axis=np.array([0.0, 1.0, 0.0]),
        range_rad=TRIGGER_RANGE_RAD,
    )

    # Head: from the neck's back (flush, so the palm's top edge passes under nothing) to the front.
    _, normals, _ = planar_frames(path)
    x_back = -r_neck
    x_front = max(_f(params, "head_length") * sh, float(path[0, 0] + 0.5 * t_thick * normals[0, 0]) + 0.012)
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

    T_obj_functional = frame_from_axes(
        y=np.array([0.0, 0.0, -1.0]), z=np.array([1.0, 0.0, 0.0]),
        origin=np.array([WRAP_DEPTH - r_neck, 0.0, functional_point[2]]),
    )
    return GeneratedShape(mesh, trigger, T_obj_functional, functional_point)
