"""Shape space: Coherent Point Drift, deformation fields, the category shape space and latent registration.

Paper V-A: a canonical model is deformed by a dense field (CPD, Myronenko & Song 2010) towards every
training instance; PCA over those fields spans the category's shape space; a novel instance is registered
by searching that space, and the same field carries the canonical functional grasp onto it.
"""

from regrasp.shape.cpd import NonRigidCpdConfig, NonRigidCpdResult, cpd_nonrigid
from regrasp.shape.field import DeformationField, gaussian_kernel, polar_rotation
from regrasp.shape.registration import (
    FunctionalTransfer,
    RegistrationConfig,
    ShapeFit,
    register,
    register_first_good,
)
from regrasp.shape.rigid_cpd import AffineCpdResult, RigidCpdResult, cpd_affine, cpd_rigid
from regrasp.shape.space import SHAPE_SPACE_VERSION, ShapeSpace, ShapeSpaceConfig, cache_dir

__all__ = [
    "SHAPE_SPACE_VERSION",
    "AffineCpdResult",
    "DeformationField",
    "FunctionalTransfer",
    "NonRigidCpdConfig",
    "NonRigidCpdResult",
    "RegistrationConfig",
    "RigidCpdResult",
    "ShapeFit",
    "ShapeSpace",
    "ShapeSpaceConfig",
    "cache_dir",
    "cpd_affine",
    "cpd_nonrigid",
    "cpd_rigid",
    "gaussian_kernel",
    "polar_rotation",
    "register",
    "register_first_good",
]
