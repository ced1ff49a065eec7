"""Synthetic RGB-D training scenes (paper IV-A, VI), rendered offscreen from the robot's head camera.

The paper rendered object meshes over real background photographs. With no photographs to use, the
background is procedural here: a table and a back wall with random colours and image-space textures
(stripes, checks, blotches), random primitive distractors, random lighting. On top, one to five
category instances, half of them lying on the table in a settled pose and half in uniformly random
orientations anywhere in the camera frustum (the paper's protocol), so that the network sees both the
pipeline's situation and the variety it needs to generalise.

Each scene holds exact ground truth: an instance map, the class of each instance and the pose of each
instance's *centre frame* (the object frame moved to the centre of the mesh's bounding box) in the
camera frame, from which :func:`regrasp.perception.targets.dense_targets` derives the training targets.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.config import option
from regrasp.errors import ArtifactError, ConfigError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.perception.noise import DepthNoiseConfig, apply_depth_noise

__all__ = ["SynthConfig", "SynthScene", "HeadCamera", "render_scene", "save_scene", "load_scene",
           "centre_offset", "DEFAULT_HEAD_CAMERA"]


@dataclass(frozen=True)
class HeadCamera:
    """Where the robot's head camera is: position, downward pitch of the optical axis, intrinsics."""

    position: tuple[float, float, float]
    pitch_deg: float
    intrinsics: CameraIntrinsics
    table_height: float
    table_front_x: float

    def T_world_cam(self) -> np.ndarray:
        """Return the camera pose (OpenCV axes) looking forward (+x) and down by ``pitch_deg``."""
        phi = math.radians(self.pitch_deg)
        z = np.array([math.cos(phi), 0.0, -math.sin(phi)])
        x = np.array([0.0, -1.0, 0.0])
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, self.position
        return T


#: The default robot's head camera (regrasp.robot's MJCF builder places it at the same pose).
DEFAULT_HEAD_CAMERA = HeadCamera(
    position=(0.09, 0.0, 1.40), pitch_deg=55.0, intrinsics=CameraIntrinsics.kinect_v2(0.25),
    table_height=0.75, table_front_x=0.28,
)


@dataclass(frozen=True)
class SynthConfig:
    """Randomisation of the synthetic scenes."""

    min_objects: int = option(1, "Fewest category instances per scene.")
    max_objects: int = option(5, "Most category instances per scene.")
    max_distractors: int = option(4, "Most primitive distractor objects per scene.")
    on_table_fraction: float = option(0.5, "Fraction of instances lying on the table (the rest float).")
    camera_jitter_m: float = option(0.04, "Random offset of the camera position, metres (per axis).")
    camera_jitter_deg: float = option(4.0, "Random tilt of the camera, degrees.")
    noise: bool = option(True, "Apply the Kinect v2 time-of-flight depth noise.")

    def __post_init__(self) -> None:
        if not 1 <= self.min_objects <= self.max_objects:
            raise ConfigError("SynthConfig objects", expected="1 <= min_objects <= max_objects",
                              got=f"{self.min_objects}..{self.max_objects}")
        if not 0.0 <= self.on_table_fraction <= 1.0:
            raise ConfigError("SynthConfig.on_table_fraction", expected="in [0, 1]", got=str(self.on_table_fraction))


@dataclass(frozen=True)
class SynthScene:
    """One rendered scene with ground truth.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metres (noisy unless the config turned noise off), 0 = no reading.
        instance_map: (H, W) int16 instance index per pixel, -1 elsewhere.
        class_ids: (K,) int64 class index of each instance (index into ``class_names``).
        T_cam_centre: (K, 4, 4) pose of each instance's centre frame in the camera frame.
        T_centre_obj: (K, 4, 4) the object frame in the centre frame (a pure translation).
        T_world_cam: (4, 4) camera pose.
        intrinsics: the camera.
        class_names: names of the classes, index 0 = background.
        instance_ids: (K,) object instance names.
    """

    rgb: np.ndarray
    depth: np.ndarray
    instance_map: np.ndarray
    class_ids: np.ndarray
    T_cam_centre: np.ndarray
    T_centre_obj: np.ndarray
    T_world_cam: np.ndarray
    intrinsics: CameraIntrinsics
    class_names: tuple[str, ...]
    instance_ids: tuple[str, ...]


def centre_offset(mesh: trimesh.Trimesh) -> np.ndarray:
    """Return the object-frame centre of the mesh's axis-aligned bounding box (the voting target)."""
    lo, hi = mesh.bounds
    return (np.asarray(lo) + np.asarray(hi)) / 2.0


def _tilted(T: np.ndarray, rng: np.random.Generator, jitter_m: float, jitter_deg: float) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += rng.uniform(-jitter_m, jitter_m, 3)
    tilt = np.radians(jitter_deg) * rng.normal(size=3) / math.sqrt(3)
    out[:3, :3] = Rotation.from_rotvec(tilt).as_matrix() @ T[:3, :3]
    return out


def _random_colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    hsv = np.array([rng.uniform(), rng.uniform(0.1, 0.9), rng.uniform(0.25, 1.0)])
    i = int(hsv[0] * 6) % 6
    f = hsv[0] * 6 - int(hsv[0] * 6)
    v, s = hsv[2], hsv[1]
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _distractor(rng: np.random.Generator) -> trimesh.Trimesh:
    kind = rng.integers(4)
    size = rng.uniform(0.03, 0.12, 3)
    if kind == 0:
        return trimesh.creation.box(extents=size)
    if kind == 1:
        return trimesh.creation.cylinder(radius=size[0] / 2, height=size[1], sections=24)
    if kind == 2:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0] / 2)
    return trimesh.creation.capsule(radius=size[0] / 3, height=size[1], count=[12, 12])


def _settle_on_table(mesh: trimesh.Trimesh, R: np.ndarray, xy: np.ndarray, table_height: float) -> np.ndarray:
    """Return T_world_obj placing the rotated mesh with its lowest point on the table at ``xy``."""
    z_min = float((mesh.vertices @ R.T)[:, 2].min())
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [xy[0], xy[1], table_height - z_min + 1e-4]
    return T


def _lying_rotation(rng: np.random.Generator) -> np.ndarray:
    """An object on its side (long axis horizontal) at a random yaw and roll about that axis."""
    roll = rng.uniform(-math.pi, math.pi)
    yaw = rng.uniform(-math.pi, math.pi)
    R_side = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    return (Rotation.from_euler("z", yaw).as_matrix() @ R_side @ Rotation.from_euler("z", roll).as_matrix())


def _texture(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """A procedural (H, W, 3) float texture in [-1, 1]: stripes, checks or smooth blotches."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    kind = rng.integers(3)
    angle = rng.uniform(0, math.pi)
    period = rng.uniform(6, 40)
    a = (u * math.cos(angle) + v * math.sin(angle)) / period
    if kind == 0:
        base = np.sign(np.sin(2 * math.pi * a))
    elif kind == 1:
        b = (-u * math.sin(angle) + v * math.cos(angle)) / period
        base = np.sign(np.sin(2 * math.pi * a) * np.sin(2 * math.pi * b))
    else:
        base = np.sin(2 * math.pi * a + 3 * np.sin(v / period)) * np.cos(u / (1.7 * period))
    return base[..., None] * rng.uniform(-1, 1, 3)[None, None, :]


def render_scene(
    rng: np.random.Generator,
    instances: Sequence[Any],
    class_names: Sequence[str],
    *,
    camera: HeadCamera = DEFAULT_HEAD_CAMERA,
    config: SynthConfig | None = None,
    renderer_factory: Callable[..., Any] | None = None,
) -> SynthScene:
    """Render one random scene with the given category instances.

    Args:
        rng: all randomness of the scene.
        instances: the :class:`regrasp.objects.ObjectInstance` objects to place (their ``category``
            must be in ``class_names``).
        class_names: class names, index 0 = "background".
        camera: the head camera the scene is seen from.
        config: randomisation parameters.
        renderer_factory: builds the renderer (``MeshRenderer`` by default; tests may swap it).
    """
    from regrasp.sim.render import MeshRenderer, RenderMesh

    config = config or SynthConfig()
    factory = renderer_factory or MeshRenderer
    names = list(class_names)
    K = camera.intrinsics
    T_world_cam = _tilted(camera.T_world_cam(), rng, config.camera_jitter_m, config.camera_jitter_deg)

    table = trimesh.creation.box(extents=(1.4, 2.0, 0.04))
    T_table = np.eye(4)
    T_table[:3, 3] = [camera.table_front_x + 0.7, 0.0, camera.table_height - 0.02]
    wall = trimesh.creation.box(extents=(0.05, 4.0, 3.0))
    T_wall = np.eye(4)
    T_wall[:3, 3] = [camera.table_front_x + rng.uniform(1.6, 2.6), 0.0, 1.0]
    floor = trimesh.creation.box(extents=(6.0, 6.0, 0.02))
    T_floor = np.eye(4)
    T_floor[:3, 3] = [0.0, 0.0, -0.01]
    items = [RenderMesh(table, T_table, _random_colour(rng)), RenderMesh(wall, T_wall, _random_colour(rng)),
             RenderMesh(floor, T_floor, _random_colour(rng))]
    n_background = len(items)

    # Visible table region: where rays through the image hit the table plane, shrunk a little.
    def table_point() -> np.ndarray:
        for _ in range(100):
            px = rng.uniform([0.1 * K.width, 0.25 * K.height], [0.9 * K.width, 0.95 * K.height])
            ray = T_world_cam[:3, :3] @ np.array([(px[0] - K.cx) / K.fx, (px[1] - K.cy) / K.fy, 1.0])
            if ray[2] < -1e-3:
                t = (camera.table_height - T_world_cam[2, 3]) / ray[2]
                p = T_world_cam[:3, 3] + t * ray
                if p[0] > camera.table_front_x + 0.03:
                    return p[:2]
        return np.array([camera.table_front_x + 0.3, 0.0])

    for _ in range(int(rng.integers(0, config.max_distractors + 1))):
        mesh = _distractor(rng)
        R = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        T_world_d = _settle_on_table(mesh, R, table_point(), camera.table_height)
        items.append(RenderMesh(mesh, T_world_d, _random_colour(rng)))

    n_obj = int(rng.integers(config.min_objects, config.max_objects + 1))
    # Category first, then an instance of it: every class is equally frequent whatever the set sizes.
    by_category: dict[str, list[int]] = {}
    for i, inst in enumerate(instances):
        by_category.setdefault(inst.category, []).append(i)
    groups = list(by_category.values())
    picked_groups = [groups[int(rng.integers(len(groups)))] for _ in range(n_obj)]
    chosen = [g[int(rng.integers(len(g)))] for g in picked_groups]
    class_ids, T_cam_centre, T_centre_obj, inst_names, owners = [], [], [], [], []
    first_part = len(items)  # render-mesh index of the first instance part
    for k, idx in enumerate(chosen):
        inst = instances[int(idx)]
        if inst.category not in names:
            raise ConfigError("instance category", expected=f"one of {names[1:]}", got=repr(inst.category))
        if rng.uniform() < config.on_table_fraction:
            upright = Rotation.from_euler("z", rng.uniform(-math.pi, math.pi)).as_matrix()
            R = _lying_rotation(rng) if rng.uniform() < 0.7 else upright
            T_world_obj = _settle_on_table(inst.mesh, R, table_point(), camera.table_height)
        else:
            R = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
            px = rng.uniform([0.15 * K.width, 0.15 * K.height], [0.85 * K.width, 0.85 * K.height])
            ray_cam = np.array([(px[0] - K.cx) / K.fx, (px[1] - K.cy) / K.fy, 1.0])
            # In front of the table surface along that ray, so that the table does not hide it.
            ray = T_world_cam[:3, :3] @ ray_cam
            radius = float(np.linalg.norm(inst.mesh.extents)) / 2.0
            far = 1.3
            if ray[2] < -1e-3:
                far = min(far, (camera.table_height - T_world_cam[2, 3]) / ray[2] * ray_cam[2] - radius)
            distance = rng.uniform(0.65, max(far, 0.66))
            p_cam = ray_cam * distance
            centre = T_world_cam[:3, :3] @ p_cam + T_world_cam[:3, 3]
            T_world_obj = np.eye(4)
            T_world_obj[:3, :3] = R
            T_world_obj[:3, 3] = centre - R @ centre_offset(inst.mesh)
        colour = _random_colour(rng)
        for part in inst.meshes():
            items.append(RenderMesh(part, T_world_obj, colour if part is inst.mesh else _random_colour(rng)))
            owners.append(k)
        off = centre_offset(inst.mesh)
        T_obj_centre = np.eye(4)
        T_obj_centre[:3, 3] = off
        T_c = np.linalg.inv(T_world_cam) @ T_world_obj @ T_obj_centre
        T_co = np.eye(4)
        T_co[:3, 3] = -off
        class_ids.append(names.index(inst.category))
        T_cam_centre.append(T_c)
        T_centre_obj.append(T_co)
        inst_names.append(inst.id)

    renderer = factory(K, meshes=items)
    try:
        _randomise_lights(renderer, rng)
        out = renderer.render(T_world_cam)
    finally:
        renderer.close()
    seg = out.segmentation
    instance_map = np.full(seg.shape, -1, dtype=np.int16)
    for mesh_index, k in enumerate(owners):
        instance_map[seg == first_part + mesh_index] = k
    rgb = out.rgb.astype(np.float64)
    for b in range(n_background):
        region = seg == b
        if region.any():
            rgb[region] += 40.0 * rng.uniform(0.2, 1.0) * _texture(rng, seg.shape)[region]
    rgb *= rng.uniform(0.75, 1.25)  # exposure
    rgb += rng.normal(0.0, rng.uniform(1.0, 6.0), rgb.shape)  # sensor noise
    depth = out.depth
    if config.noise:
        depth = apply_depth_noise(depth, K, rng, DepthNoiseConfig())
    return SynthScene(
        rgb=np.clip(rgb, 0, 255).astype(np.uint8),
        depth=depth.astype(np.float32),
        instance_map=instance_map,
        class_ids=np.asarray(class_ids, dtype=np.int64),
        T_cam_centre=np.asarray(T_cam_centre).reshape(-1, 4, 4),
        T_centre_obj=np.asarray(T_centre_obj).reshape(-1, 4, 4),
        T_world_cam=T_world_cam,
        intrinsics=K,
        class_names=tuple(names),
        instance_ids=tuple(inst_names),
    )


def _randomise_lights(renderer: Any, rng: np.random.Generator) -> None:
    model = getattr(renderer, "model", None)
    if model is None:
        return
    model.vis.headlight.ambient[:] = rng.uniform(0.15, 0.5)
    model.vis.headlight.diffuse[:] = rng.uniform(0.3, 0.7)
    for i in range(model.nlight):
        model.light_diffuse[i] = rng.uniform(0.1, 0.6) * rng.uniform(0.8, 1.0, 3)
        model.light_pos[i] += rng.uniform(-1.0, 1.0, 3)


_SCENE_KEYS = ("rgb", "depth", "instance_map", "class_ids", "T_cam_centre", "T_centre_obj", "T_world_cam")


def save_scene(scene: SynthScene, path: str | Path) -> Path:
    """Write a scene as a compressed npz (no pickles), atomically."""
    path = Path(path)
    meta = {
        "intrinsics": [scene.intrinsics.width, scene.intrinsics.height, scene.intrinsics.fx, scene.intrinsics.fy,
                       scene.intrinsics.cx, scene.intrinsics.cy],
        "class_names": list(scene.class_names),
        "instance_ids": list(scene.instance_ids),
    }
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), **{k: getattr(scene, k) for k in _SCENE_KEYS})
    tmp.replace(path)
    return path


def load_scene(path: str | Path) -> SynthScene:
    """Read a scene written by :func:`save_scene`.

    Raises:
        ArtifactError: missing, unreadable or incomplete file.
    """
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in _SCENE_KEYS}
            meta = json.loads(str(f["meta"]))
        w, h, fx, fy, cx, cy = meta["intrinsics"]
        intr = CameraIntrinsics(width=int(w), height=int(h), fx=fx, fy=fy, cx=cx, cy=cy)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ArtifactError(f"synthetic scene {path}", expected="an npz written by save_scene", got=str(exc)) from None
    return SynthScene(intrinsics=intr, class_names=tuple(meta["class_names"]),
                      instance_ids=tuple(meta["instance_ids"]), **arrays)
