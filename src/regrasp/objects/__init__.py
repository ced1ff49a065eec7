"""Object categories: instances with functional-grasp ground truth, procedural generators, mesh IO.

Built-in categories (:data:`CATEGORY_NAMES`): ``spray_bottle``, ``watering_can``, ``mug``. Each has
a canonical instance, a training set and a generator of novel instances (see :mod:`.category` for
the seed scheme); user categories are folders of meshes (:func:`load_user_category`). Instances are
saved and loaded in the objects JSON format (:mod:`.annotation`).
"""

from regrasp.objects.annotation import load_instance, load_instances, parse_annotation, save_instance
from regrasp.objects.category import (
    CATEGORY_NAMES,
    TRAINING_SEED_BASE,
    TRAINING_SIZES,
    Category,
    generate_instance,
    get_category,
)
from regrasp.objects.instance import HingedPart, ObjectInstance
from regrasp.objects.meshio import clean_mesh, load_mesh, save_mesh
from regrasp.objects.prepare import prepare_mesh
from regrasp.objects.user_category import has_functional_grasp, load_user_category

__all__ = [
    "CATEGORY_NAMES",
    "TRAINING_SEED_BASE",
    "TRAINING_SIZES",
    "Category",
    "HingedPart",
    "ObjectInstance",
    "clean_mesh",
    "generate_instance",
    "get_category",
    "has_functional_grasp",
    "load_instance",
    "load_instances",
    "load_mesh",
    "parse_annotation",
    "prepare_mesh",
    "save_instance",
    "save_mesh",
    "load_user_category",
]
