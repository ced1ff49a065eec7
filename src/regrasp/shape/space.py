"""The shape space of a category (paper V-A): PCA over CPD deformation fields of one canonical model.

Training: the canonical mesh is prepared (subdivision, then quadric decimation to a few hundred vertices).
Non-rigid CPD (pre-aligned by a per-axis scaling, kept in the field) moves an area-uniform sample of the
canonical surface onto an area-uniform sample of every training instance (the category's training set,
extended to ``training_size`` by the next instances of its training seed range: 8 instances left the
watering can's space too narrow for novel cans, see TRAINING_SIZE): CPD fits mixture centroids to
the data density, so the decimated vertices themselves (dense where the surface bends) would drag the fit
out of shape. The samples are evenly spaced (farthest-point subsets of a dense random sample), not
independent random draws: a random draw leaves gaps and clumps wider than CPD's final sigma, and CPD then
spends the deformation on evening them out. On the watering can (1000 model samples, about 11 mm apart)
CPD of the canonical model onto itself moved its functional grasp by 11 mm with random samples, 1.1 mm
with even ones. The field is dense, so it moves the prepared vertices as well as it moves the samples.
Every field lives on the same Nystrom landmarks (farthest-point sampling of the same sample is
deterministic), so the fields are directly comparable. PCA runs over the fields measured by what they do,
the displacements of the canonical vertices (metres, a meaningful explained variance), and every
principal direction is carried back to field coefficients exactly: a principal direction is a linear
combination of the centred training displacements, and the same combination of the centred field
parameters (affine part and W) is its field. Latent codes are in units of each component's standard deviation.

Inference uses :meth:`ShapeSpace.field`: latent code -> dense field, evaluable at any point (mesh vertices,
grasp poses).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import logging
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh
from threadpoolctl import threadpool_limits

from regrasp.config import option
from regrasp.errors import ArtifactError, ConfigError, InputError
from regrasp.objects.category import CATEGORY_NAMES, TRAINING_SEED_BASE, build_instance
from regrasp.objects.params import sample_params
from regrasp.shape.cpd import NonRigidCpdConfig, cpd_nonrigid, farthest_point_indices
from regrasp.shape.field import DeformationField
from regrasp.typing import check_array

__all__ = [
    "SHAPE_SPACE_VERSION",
    "ShapeSpaceConfig",
    "ShapeSpace",
    "cache_dir",
    "model_mesh",
]

_log = logging.getLogger(__name__)

#: Default number of instances a built-in category's space is built from (see ShapeSpaceConfig.training_size).
#: The spray bottle has 16 training instances, the can and the mug 8. With 8 the can's space lay 4.3 mm
#: (median chamfer) from 12 held-out cans at its best (each one's own CPD field projected onto it; the
#: field itself 2.4 mm), with 16 3.3 mm. On the rendered views of bench shape, 16 against 8: can 5.1 ->
#: 4.5 mm chamfer, 9.8 -> 8.6 mm functional error; on 12 other held-out cans (seeds 200-211) 6.0 -> 5.4 mm and
#: 10.4 -> 8.8 mm; mug 5.1 -> 3.0 mm functional error, chamfer 1.40 -> 1.44 mm. 24 and 32 were not better.
TRAINING_SIZE = 16

#: Version of the npz layout; files of another version are refused (rebuild them).
SHAPE_SPACE_VERSION = 2  # 2: evenly spaced CPD samples, outliers per 0.1 m (every built field changed)


@dataclass(frozen=True)
class ShapeSpaceConfig:
    """How a shape space is built."""

    max_edge: float = option(0.01, "Subdivide canonical faces until no edge is longer than this (m).")
    target_vertices: int = option(800, "Canonical model vertices after quadric decimation.")
    mesh_vertices: int = option(
        1600, "Vertices of the output mesh, the canonical surface prepared once more (0: the PCA's mesh): the mesh "
        "a fit returns (ShapeFit.mesh, ShapeSpace.mesh). The field bends the long edges of the PCA's 800-vertex "
        "mesh, whose flat triangles then cut across the warped surface: on 24 held-out rendered watering cans the "
        "same fits gave a median chamfer of 4.2 mm with the 800-vertex mesh, 3.8 with 1600 and 3200.",
    )
    model_samples: int = option(1000, "Area-uniform samples of the canonical surface (the CPD moving set).")
    samples: int = option(2000, "Area-uniform samples of each training instance (the CPD target).")
    beta: float = option(0.07, "CPD kernel width (m).")
    lam: float = option(10.0, "CPD regularisation (dimensionless).")
    w: float = option(
        0.05, "CPD outlier weight (per outlier_unit): parts a training instance has and the canonical model "
        "lacks (a top arch, a rose) are explained as outliers instead of dragging the handle onto them.",
    )
    outlier_unit: float = option(0.1, "Length (m) per which CPD's outlier density is 1/N (about an object's size).")
    landmarks: int = option(300, "Nystrom landmarks of the fields (kernel centres).")
    max_iterations: int = option(150, "CPD iterations at most.")
    tolerance: float = option(1e-5, "CPD relative objective change that ends the iterations.")
    prealign: str = option(
        "scale", "CPD pre-alignment kept in the field.", choices=("none", "rigid", "scale", "affine")
    )
    explained_variance: float = option(
        0.999, "Keep the fewest components explaining this variance fraction (size alone explains ~98 %)."
    )
    max_components: int = option(12, "Latent size cap.")
    training_size: int = option(
        TRAINING_SIZE, "Instances the space is built from at least: a built-in category's training set is extended "
        "with the next instances of its training seed range (never a test seed) where it has fewer.",
    )
    seed: int = option(0, "Seed of the surface sampling.")
    oversample: int = option(
        10, "Even samples are a farthest-point subset of this many times as many random ones (1: random)."
    )

    def __post_init__(self) -> None:
        if not 0.0 < self.explained_variance <= 1.0:
            raise ConfigError("explained_variance", expected="in (0, 1]", got=repr(self.explained_variance))
        if self.oversample < 1:
            raise ConfigError("oversample", expected=">= 1", got=repr(self.oversample))
        if self.training_size < 2:
            raise ConfigError("training_size", expected=">= 2", got=repr(self.training_size))
        if self.mesh_vertices < 0:
            raise ConfigError("mesh_vertices", expected=">= 0", got=repr(self.mesh_vertices))
        if self.max_components < 1 or min(self.samples, self.model_samples) < 10:
            raise ConfigError("max_components / samples / model_samples", expected=">= 1 / >= 10 / >= 10",
                              got=f"{self.max_components} / {self.samples} / {self.model_samples}")

    def cpd(self) -> NonRigidCpdConfig:
        """Return the CPD parameters of this config."""
        return NonRigidCpdConfig(
            w=self.w, outlier_unit=self.outlier_unit, beta=self.beta, lam=self.lam, tolerance=self.tolerance,
            max_iterations=self.max_iterations, landmarks=self.landmarks, prealign=self.prealign,
        )


def model_mesh(instance: Any) -> trimesh.Trimesh:
    """Return the instance's full surface as one mesh (body plus a hinged trigger at rest, if any)."""
    meshes = instance.meshes() if hasattr(instance, "meshes") else [instance.mesh]
    if len(meshes) == 1:
        return meshes[0]
    out = trimesh.util.concatenate(meshes)
    if not isinstance(out, trimesh.Trimesh):
        raise InputError(f"instance {instance.id!r}", expected="meshes that concatenate to one mesh")
    return out


def training_instances(category: Any, size: int) -> list[Any]:
    """Return ``category``'s training instances, extended to ``size`` for a built-in generated category.

    Instance i of the extension is the one the category itself would draw as training instance i (seed
    ``TRAINING_SEED_BASE + i``, id ``<name>_train_<i>``): the training set as if it were that large, and
    disjoint from every test seed. User categories (no generator) keep their own training set.
    """
    training = list(category.training)
    name = getattr(category, "name", None)
    if len(training) >= size or getattr(category, "generator", None) is None or name not in CATEGORY_NAMES:
        return training
    return training + list(_extension(str(name), len(training), size))


@functools.lru_cache(maxsize=8)
def _extension(name: str, start: int, stop: int) -> tuple[Any, ...]:
    module = importlib.import_module(f"regrasp.objects.{name}")
    out = []
    for i in range(start, stop):
        seed = TRAINING_SEED_BASE + i
        params = sample_params(module.PARAMS, np.random.default_rng(seed))
        out.append(build_instance(name, params, id=f"{name}_train_{i:02d}", seed=seed))
    return tuple(out)


def cache_dir() -> Path:
    """Return the user cache directory of regrasp ($REGRASP_CACHE, else $XDG_CACHE_HOME/regrasp, ~/.cache)."""
    env = os.environ.get("REGRASP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "regrasp"


@dataclass(frozen=True, eq=False)
class ShapeSpace:
    """A category's latent space of deformations of its canonical model.

    Attributes:
        category: category name.
        vertices: (M, 3) float64 canonical model vertices (object frame, metres).
        faces: (F, 3) int64 canonical model triangles.
        beta: kernel width of the fields (m).
        centres: (L, 3) float64 kernel centres shared by every field.
        mean: (12 + 3L,) float64 parameters of the mean field (:meth:`DeformationField.parameters`).
        basis: (K, 12 + 3L) float64 parameters of each principal direction, scaled to one standard deviation.
        explained: (K,) float64 fraction of the training variance each component explains.
        training_codes: (n, K) float64 latent codes of the training instances.
        training_ids: the training instances' ids, in the order of ``training_codes``.
        T_obj_functional: (4, 4) canonical functional grasp pose.
        functional_point: (3,) canonical functional point.
        config: the build parameters (JSON text).
        surface_vertices: (S, 3) float64 vertices of the output mesh (a finer preparation of the canonical
            surface, :attr:`ShapeSpaceConfig.mesh_vertices`), or None: the output mesh is ``vertices``/``faces``.
        surface_faces: (G, 3) int64 its triangles (None with ``surface_vertices``).
    """

    category: str
    vertices: npt.NDArray[np.float64]
    faces: npt.NDArray[np.int64]
    beta: float
    centres: npt.NDArray[np.float64]
    mean: npt.NDArray[np.float64]
    basis: npt.NDArray[np.float64]
    explained: npt.NDArray[np.float64]
    training_codes: npt.NDArray[np.float64]
    training_ids: tuple[str, ...]
    T_obj_functional: npt.NDArray[np.float64]
    functional_point: npt.NDArray[np.float64]
    config: str = "{}"
    surface_vertices: npt.NDArray[np.float64] | None = None
    surface_faces: npt.NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        if (self.surface_vertices is None) != (self.surface_faces is None):
            raise InputError("output mesh", expected="surface_vertices and surface_faces both or neither")

    @property
    def latent_size(self) -> int:
        """Number K of latent dimensions."""
        return int(self.basis.shape[0])

    def _code(self, code: npt.NDArray[np.float64] | None) -> npt.NDArray[np.float64]:
        if code is None:
            return np.zeros(self.latent_size)
        return check_array("code", code, (self.latent_size,))

    def parameters(self, code: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
        """Return the field parameters (12 + 3L,) of latent ``code`` (K,) (None: the mean shape)."""
        return self.mean + self._code(code) @ self.basis

    def field(self, code: npt.NDArray[np.float64] | None = None) -> DeformationField:
        """Return the deformation field of latent ``code`` (K,): canonical object frame -> instance."""
        return DeformationField.identity(self.centres, self.beta).from_parameters(self.parameters(code))

    def deformed_vertices(self, code: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
        """Return the canonical vertices moved by the field of ``code``: (M, 3) float64."""
        return self.field(code).apply(self.vertices)

    def surface(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Return the canonical output mesh (vertices (S, 3), faces (G, 3)): the finer surface, else the PCA's."""
        if self.surface_vertices is None or self.surface_faces is None:
            return self.vertices, self.faces
        return self.surface_vertices, self.surface_faces

    def mesh(self, code: npt.NDArray[np.float64] | None = None) -> trimesh.Trimesh:
        """Return the canonical output mesh (:meth:`surface`) deformed by ``code`` (same faces, same topology)."""
        vertices, faces = self.surface()
        return trimesh.Trimesh(self.field(code).apply(vertices), faces, process=False)

    def canonical_mesh(self) -> trimesh.Trimesh:
        """Return the prepared canonical mesh, undeformed."""
        return trimesh.Trimesh(self.vertices.copy(), self.faces, process=False)

    def linear_map(self, points: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return (offset (P, 3), jac (P, 3, K)) with deformed(points; z) = offset + jac @ z, exactly.

        The field is linear in its coefficients and they are linear in the code, so any fixed set of
        canonical points moves affinely with the latent code; registration uses this.
        """
        zero = DeformationField.identity(self.centres, self.beta)
        offset = zero.from_parameters(self.mean).apply(points)
        jac = np.stack([zero.from_parameters(b).displacement(points) for b in self.basis], axis=2)
        return offset, jac

    # ----------------------------------------------------------------------------------- building

    @classmethod
    def build(
        cls,
        category: Any,
        *,
        config: ShapeSpaceConfig | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> ShapeSpace:
        """Return the shape space of ``category`` (its ``canonical`` and ``training`` instances).

        Args:
            progress: called with (done, total) after each training instance (the CLI's progress bar).

        Raises:
            InputError: fewer than two training instances, or all of them the same shape.
            MeshError: the canonical mesh cannot be prepared.
        """
        from regrasp.objects.prepare import prepare_mesh

        cfg = config or ShapeSpaceConfig()
        training = training_instances(category, cfg.training_size)
        if len(training) < 2:
            raise InputError(
                f"training set of {category.name!r}", expected="at least 2 instances", got=str(len(training))
            )
        canonical = category.canonical
        prepared = prepare_mesh(model_mesh(canonical), max_edge=cfg.max_edge, target_vertices=cfg.target_vertices)
        vertices = np.asarray(prepared.vertices, dtype=np.float64)
        faces = np.asarray(prepared.faces, dtype=np.int64)
        surface = None
        if cfg.mesh_vertices and cfg.mesh_vertices != cfg.target_vertices:
            fine = prepare_mesh(model_mesh(canonical), max_edge=cfg.max_edge, target_vertices=cfg.mesh_vertices)
            surface = (np.asarray(fine.vertices, dtype=np.float64), np.asarray(fine.faces, dtype=np.int64))
        rng = np.random.default_rng(cfg.seed)
        moving = _surface_sample(model_mesh(canonical), cfg.model_samples, rng, oversample=cfg.oversample)
        fields = []
        # CPD's products are thin ((1000, 5) by (5, 512) chunks, (300, 300) solves): BLAS threads only wait
        # on each other, and on a loaded machine far worse (one CPD on 2 threads at load 4: 16.6 s wall,
        # 10.4 s CPU; on one thread 1.0 s, 0.65 s CPU; the same result).
        with threadpool_limits(limits=1, user_api="blas"):
            for i, instance in enumerate(training):
                target = _surface_sample(model_mesh(instance), cfg.samples, rng, oversample=cfg.oversample)
                result = cpd_nonrigid(moving, target, config=cfg.cpd())
                _log.info("CPD to %s: %d iterations, sigma %.2f mm", instance.id, result.iterations,
                          1000 * np.sqrt(result.sigma2))
                fields.append(result.field)
                if progress is not None:
                    progress(i + 1, len(training))
        return cls.from_fields(
            category.name, vertices, faces, fields, ids=[inst.id for inst in training],
            T_obj_functional=canonical.T_obj_functional, functional_point=canonical.functional_point,
            explained_variance=cfg.explained_variance, max_components=cfg.max_components,
            config=json.dumps(asdict(cfg)), surface=surface,
        )

    @classmethod
    def from_fields(
        cls,
        category: str,
        vertices: npt.NDArray[np.float64],
        faces: npt.NDArray[np.int64],
        fields: Sequence[DeformationField],
        *,
        ids: Sequence[str],
        T_obj_functional: npt.NDArray[np.float64],
        functional_point: npt.NDArray[np.float64],
        explained_variance: float = 0.95,
        max_components: int = 12,
        config: str = "{}",
        surface: tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]] | None = None,
    ) -> ShapeSpace:
        """Return the shape space spanned by ``fields`` (all on the same centres and width) by PCA.

        ``surface``: (vertices (S, 3), faces (G, 3)) of the output mesh, if other than ``vertices``/``faces``.

        Raises:
            InputError: fewer than two fields, fields on different centres, or no variation among them.
        """
        if len(fields) < 2:
            raise InputError("training fields", expected="at least 2", got=str(len(fields)))
        centres, beta = fields[0].centres, fields[0].beta
        for f in fields[1:]:
            if f.centres.shape != centres.shape or not np.array_equal(f.centres, centres) or f.beta != beta:
                raise InputError("training fields", expected="fields on the same centres and kernel width")
        n = len(fields)
        coeffs = np.stack([f.parameters() for f in fields])  # (n, 12 + 3L)
        disp = np.stack([f.displacement(vertices).ravel() for f in fields])  # (n, 3M)
        c_mean, d_mean = coeffs.mean(axis=0), disp.mean(axis=0)
        U, S, _ = np.linalg.svd(disp - d_mean, full_matrices=False)
        total = float(np.sum(S**2))
        scale = float(np.max(np.abs(disp))) if disp.size else 0.0
        if not total > (1e-9 * max(scale, 1e-3)) ** 2 * disp.shape[1]:
            raise InputError(
                "training set", expected="instances that differ in shape",
                got="identical deformation fields (a degenerate training set)",
            )
        ratio = S**2 / total
        k = int(np.searchsorted(np.cumsum(ratio), explained_variance - 1e-12) + 1)
        k = max(1, min(k, max_components, n - 1))
        # Principal direction k of the displacements = U[:, k]^T (D - mean) / S_k; the same combination of
        # the coefficient rows is its field. Scaled by the standard deviation S_k / sqrt(n - 1).
        basis = (U[:, :k].T @ (coeffs - c_mean)) / np.sqrt(n - 1)
        codes = U[:, :k] * np.sqrt(n - 1)
        return cls(
            category=category, vertices=np.asarray(vertices, dtype=np.float64), faces=np.asarray(faces, np.int64),
            beta=float(beta), centres=centres, mean=c_mean, basis=basis,
            explained=ratio[:k], training_codes=codes, training_ids=tuple(ids),
            T_obj_functional=check_array("T_obj_functional", T_obj_functional, (4, 4)),
            functional_point=check_array("functional_point", functional_point, (3,)), config=config,
            surface_vertices=None if surface is None else check_array("surface vertices", surface[0], ("S", 3)),
            surface_faces=None if surface is None else check_array("surface faces", surface[1], ("G", 3),
                                                                    dtype=np.int64),
        )

    # --------------------------------------------------------------------------------- save / load

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the shape space to ``path`` (npz, no pickled objects) atomically; returns the path."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp.npz")
        arrays: dict[str, Any] = dict(
            version=np.int64(SHAPE_SPACE_VERSION), category=np.str_(self.category), vertices=self.vertices,
            faces=self.faces, beta=np.float64(self.beta), centres=self.centres, mean=self.mean, basis=self.basis,
            explained=self.explained, training_codes=self.training_codes,
            training_ids=np.array(self.training_ids, dtype=np.str_), T_obj_functional=self.T_obj_functional,
            functional_point=self.functional_point, config=np.str_(self.config), **self._surface_arrays(),
        )
        np.savez_compressed(tmp, **arrays)
        tmp.replace(out)
        return out

    def _surface_arrays(self) -> dict[str, npt.NDArray[Any]]:
        if self.surface_vertices is None or self.surface_faces is None:
            return {}
        return {"surface_vertices": self.surface_vertices, "surface_faces": self.surface_faces}

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ShapeSpace:
        """Return the shape space saved at ``path``.

        Raises:
            ArtifactError: missing, unreadable or corrupted file, unknown version, inconsistent arrays.
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
        except FileNotFoundError:
            raise ArtifactError(f"shape space {str(p)!r}", expected="an existing npz file",
                                got="no such file") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise ArtifactError(f"shape space {str(p)!r}", expected="a readable npz file",
                                got=f"{type(exc).__name__}: {exc}",
                                hint="rebuild it with `regrasp shape build`") from None
        version = arrays.get("version")
        if version is None or version.shape != () or int(version) != SHAPE_SPACE_VERSION:
            raise ArtifactError(f"shape space {str(p)!r}", expected=f"version {SHAPE_SPACE_VERSION}",
                                got=repr(None if version is None else version.tolist()), hint="rebuild it")
        try:
            vertices = check_array("vertices", arrays["vertices"], ("M", 3))
            centres = check_array("centres", arrays["centres"], ("L", 3))
            n_params = 12 + 3 * centres.shape[0]
            basis = check_array("basis", arrays["basis"], ("K", n_params))
            k = basis.shape[0]
            space = cls(
                category=str(arrays["category"]), vertices=vertices,
                faces=check_array("faces", arrays["faces"], ("F", 3), dtype=np.int64), beta=float(arrays["beta"]),
                centres=centres, mean=check_array("mean", arrays["mean"], (n_params,)), basis=basis,
                explained=check_array("explained", arrays["explained"], (k,)),
                training_codes=check_array("training_codes", arrays["training_codes"], ("n", k)),
                training_ids=tuple(str(s) for s in arrays["training_ids"]),
                T_obj_functional=check_array("T_obj_functional", arrays["T_obj_functional"], (4, 4)),
                functional_point=check_array("functional_point", arrays["functional_point"], (3,)),
                config=str(arrays["config"]),
                surface_vertices=(check_array("surface_vertices", arrays["surface_vertices"], ("S", 3))
                                  if "surface_vertices" in arrays else None),
                surface_faces=(check_array("surface_faces", arrays["surface_faces"], ("G", 3), dtype=np.int64)
                               if "surface_faces" in arrays else None),
            )
        except (KeyError, InputError, TypeError, ValueError) as exc:
            raise ArtifactError(f"shape space {str(p)!r}", expected="complete, consistent arrays",
                                got=f"{type(exc).__name__}: {exc}", hint="rebuild it") from None
        for v, f in ((space.vertices, space.faces), space.surface()):
            if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
                raise ArtifactError(f"shape space {str(p)!r}", expected="faces indexing the vertices",
                                    got="out-of-range indices")
        return space

    @classmethod
    def for_category(
        cls, name: str, *, config: ShapeSpaceConfig | None = None, cache: Path | None = None, rebuild: bool = False
    ) -> ShapeSpace:
        """Return the shape space of built-in category ``name``, built on first use and cached.

        The cache file name holds a digest of the build config and the training meshes, so a change to
        either builds a new space instead of reusing a stale one. A corrupted cache file is rebuilt.
        """
        from regrasp.objects import get_category

        cfg = config or ShapeSpaceConfig()
        category = get_category(name)
        digest = hashlib.sha256(json.dumps(asdict(cfg), sort_keys=True).encode())
        digest.update(str(SHAPE_SPACE_VERSION).encode())
        for inst in training_instances(category, cfg.training_size):
            digest.update(np.ascontiguousarray(model_mesh(inst).vertices, dtype=np.float64).tobytes())
        path = (cache or cache_dir() / "shape") / f"{name}-{digest.hexdigest()[:16]}.npz"
        if path.exists() and not rebuild:
            try:
                return cls.load(path)
            except ArtifactError:
                _log.warning("cached shape space %s is unreadable; rebuilding it", path)
        space = cls.build(category, config=cfg)
        space.save(path)
        return space


def _surface_sample(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator, *, oversample: int = 1
) -> npt.NDArray[np.float64]:
    """Return ``count`` area-uniform surface points (count, 3), evenly spaced when ``oversample`` > 1."""
    points, _ = trimesh.sample.sample_surface(mesh, count * oversample, seed=int(rng.integers(2**31)))
    points = np.asarray(points, dtype=np.float64)
    if oversample == 1:
        return points
    return points[farthest_point_indices(points, count)]
