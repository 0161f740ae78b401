"""ROS parameter files (`--params-file`): what one node reads of one."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from piezo_ros.core.model.params import (ParameterError, StageParams, joint_params,
                                         validate_joint_names)

# the sections a node named `node` (no namespace) takes, later ones winning, as rcl merges
# them: the wildcard that reusable files use, then the node's own
WILDCARD = '/**'


def node_parameters(document: Any, node: str) -> dict[str, Any]:
    """The parameters the node named `node` reads from a parsed parameter file.

    Raises:
        TypeError: If the document is not a mapping of sections with `ros__parameters`.
    """
    if not isinstance(document, dict):
        raise TypeError(f'a parameter file is a mapping of node names, got {type(document)}')
    values: dict[str, Any] = {}
    for key in (WILDCARD, node, f'/{node}'):
        section = document.get(key, {})
        if not isinstance(section, dict) or not isinstance(
                section.get('ros__parameters', {}), dict):
            raise TypeError(f'section {key!r} has no ros__parameters mapping')
        values.update(section.get('ros__parameters', {}))
    return values


STAGE = 'piezo_stage'  # the node whose parameters a stage's file gives


def stage_joints(path: str | Path) -> tuple[list[str], tuple[StageParams, ...]]:
    """The joint names and the model of each joint that a piezo_stage parameter file gives
    (piezo_identify's output, say); Table 1 where it is silent.

    Raises:
        ParameterError: Naming the file, if it is missing, damaged or not a valid model.
    """
    import yaml

    path = Path(path)
    try:
        values = node_parameters(yaml.safe_load(path.read_text()), STAGE)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ParameterError(f'{path}: not a parameter file piezo_stage reads ({reason})') \
            from None
    try:
        names = validate_joint_names(values.get('joint_names', ['piezo']))
        return names, joint_params(values, names)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def compensator_joints(path: str | Path, joint_names: list[str]) -> tuple[StageParams, ...]:
    """The model of each of joint_names from a stage's parameter file: by name, or the
    file's one joint for all of them.

    Raises:
        ParameterError: If the file cannot be read or lacks one of the joints.
    """
    names, joints = stage_joints(path)
    if len(names) == 1:
        return joints * len(joint_names)
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise ParameterError(f'{path}: no joint {missing[0]!r} (the file has '
                             f'{", ".join(names)})')
    return tuple(joints[names.index(n)] for n in joint_names)
