"""The trial list of an evaluation run: instances x yaws x repetitions, each with its own derived seed.

Instances are either the first N test seeds of a generated category, or every annotated object file
(objects JSON format, :mod:`regrasp.objects.annotation`) in a folder. A file in that folder whose
annotation or mesh is broken does not stop the run: it becomes an :class:`InvalidInstance` with the
reason, and the other instances run.

Per-trial seeds are hashed from (run seed, instance name, yaw, repetition), not drawn in sequence, so
a trial's seed does not depend on which other trials are in the run: adding instances, yaws or
repetitions keeps every existing trial (and its results line) as it was.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from regrasp.episode.outcome import TrialSpec
from regrasp.errors import AnnotationError, ConfigError, MeshError, UnknownNameError

__all__ = ["InvalidInstance", "TrialPlan", "plan_trials", "make_specs", "trial_seed", "instance_name",
           "PROTOCOL_YAWS_DEG"]

#: The paper's placements (VI): the bottle lying on its side at these yaws, 0 = perpendicular to the torso.
PROTOCOL_YAWS_DEG = (-45.0, 0.0, 45.0)
#: Trial seeds lie in [0, 2^31) so that every consumer (numpy, MuJoCo, torch) accepts them.
_SEED_BITS = 31


class InvalidInstance(NamedTuple):
    """An instance file that cannot be run: its name (file stem), path and the reason."""

    instance: str
    path: str
    reason: str

    def to_json(self) -> dict[str, str]:
        return self._asdict()


class TrialPlan(NamedTuple):
    """The trials of a run (in instance, yaw, repetition order), the invalid instances and the run's settings."""

    specs: list[TrialSpec]
    invalid: list[InvalidInstance]
    config: dict[str, Any]


def trial_seed(seed: int, instance: str, yaw_deg: float, k: int) -> int:
    """Return the seed of repetition ``k`` of ``instance`` at ``yaw_deg`` in a run seeded ``seed``, in [0, 2^31)."""
    text = f"regrasp-eval|{int(seed)}|{instance}|{float(yaw_deg)!r}|{int(k)}"
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "little") >> (64 - _SEED_BITS)


def instance_name(spec: TrialSpec) -> str:
    """Return the name of the trial's instance: the annotation file's stem, or ``<category>_<seed:06d>``."""
    if spec.instance_path:
        return Path(spec.instance_path).stem
    return f"{spec.category}_{spec.instance_seed:06d}"


def _check_int(name: str, value: object, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(name, expected=f"an integer >= {lo}", got=repr(value))
    return value


def _scan_folder(folder: Path, category: str) -> tuple[list[Path], list[InvalidInstance]]:
    # Imported here: loading meshes pulls in trimesh, which a seed-only plan does not need.
    from regrasp.objects.annotation import CATEGORY_FILE, load_instance

    if not folder.is_dir():
        raise ConfigError(f"instances folder {folder}", expected="an existing folder of <id>.json files",
                          got="no such folder")
    files = sorted(p for p in folder.glob("*.json") if p.name != CATEGORY_FILE)
    if not files:
        raise ConfigError(f"instances folder {folder}", expected="at least one <id>.json annotation file",
                          got="none", hint="make some with `regrasp objects generate`")
    valid: list[Path] = []
    invalid: list[InvalidInstance] = []
    for file in files:
        try:
            instance = load_instance(file)
        except (AnnotationError, MeshError) as exc:
            invalid.append(InvalidInstance(file.stem, str(file), str(exc)))
            continue
        if instance.category != category:
            invalid.append(InvalidInstance(file.stem, str(file),
                                           f"category {instance.category!r}, not the evaluated {category!r}"))
            continue
        valid.append(file.resolve())
    if not valid:
        first = invalid[0]
        raise AnnotationError(f"instances folder {folder}", expected="at least one valid instance file",
                              got=f"{len(invalid)} broken, first {first.instance}: {first.reason}")
    return valid, invalid


def plan_trials(
    category: str,
    instances: int | Path,
    yaws: Sequence[float] = PROTOCOL_YAWS_DEG,
    trials_per: int = 1,
    seed: int = 0,
) -> TrialPlan:
    """Return the trials of ``trials_per`` repetitions per instance and yaw, and the invalid instances.

    Args:
        category: the evaluated category; generated instances need a built-in one, and files in an
            instances folder must carry this category.
        instances: N (the test seeds 0..N-1 of the category's generator) or a folder of annotated
            object files (every ``*.json`` but ``category.json``).
        yaws: placement yaws in degrees (distinct after rounding to whole degrees, as trial keys use).
        trials_per: repetitions per instance and yaw.
        seed: the run's seed; each trial's seed derives from it (:func:`trial_seed`).

    Raises:
        ConfigError: bad counts, yaws or seed, a missing or empty folder.
        UnknownNameError: seed instances of a category without a generator.
        AnnotationError: a folder in which no instance file is valid.
    """
    from regrasp.objects.category import CATEGORY_NAMES, TRAINING_SEED_BASE

    if not isinstance(category, str) or not category:
        raise ConfigError("category", expected="a category name", got=repr(category))
    trials_per = _check_int("trials per instance and yaw", trials_per, 1)
    seed = _check_int("seed", seed, 0)
    yaw_list = [float(y) for y in yaws]
    if not yaw_list or not all(math.isfinite(y) for y in yaw_list):
        raise ConfigError("yaws", expected="one or more finite angles in degrees", got=repr(list(yaws)))
    rounded = [f"{y:+.0f}" for y in yaw_list]
    if len(set(rounded)) != len(rounded):
        raise ConfigError("yaws", expected="distinct angles (whole degrees name the trials)", got=repr(yaw_list))

    invalid: list[InvalidInstance] = []
    entries: list[tuple[str, dict[str, Any]]]  # (instance name, TrialSpec fields)
    if isinstance(instances, Path):
        files, invalid = _scan_folder(instances, category)
        entries = [(f.stem, {"instance_path": str(f)}) for f in files]
        instances_config: Any = str(instances)
    else:
        count = _check_int("number of instances", instances, 1)
        if category not in CATEGORY_NAMES:
            raise UnknownNameError(f"category {category!r}", expected="one of " + ", ".join(CATEGORY_NAMES),
                                   hint="other categories take a folder of instance files (--instances DIR)")
        if count > TRAINING_SEED_BASE:
            raise ConfigError("number of instances", expected=f"at most {TRAINING_SEED_BASE} test seeds",
                              got=str(count))
        entries = [(f"{category}_{i:06d}", {"instance_seed": i}) for i in range(count)]
        instances_config = count

    specs = [
        TrialSpec(category=category, yaw_deg=yaw, seed=trial_seed(seed, name, yaw, k), **fields)
        for name, fields in entries for yaw in yaw_list for k in range(trials_per)
    ]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):  # two repetitions hashed to one seed: astronomically rare, but fatal to resume
        raise ConfigError("trial seeds", expected="distinct trial keys", got="a seed collision",
                          hint="use another --seed")
    config = {"category": category, "instances": instances_config, "yaws": yaw_list, "trials_per": trials_per,
              "seed": seed}
    return TrialPlan(specs, invalid, config)


def make_specs(
    category: str,
    instances: int | Path,
    yaws: Sequence[float] = PROTOCOL_YAWS_DEG,
    trials_per: int = 1,
    seed: int = 0,
) -> list[TrialSpec]:
    """Return the trials of :func:`plan_trials` (without the invalid instances)."""
    return plan_trials(category, instances, yaws, trials_per, seed).specs
