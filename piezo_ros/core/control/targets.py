"""Validation of position targets, for the stage's servo and the controller node alike."""
from __future__ import annotations

from collections.abc import Container, Sequence

import numpy as np

from piezo_ros.core.model.params import STROKE_MAX_M


def target_fault(joint_names: Sequence[str], position: np.ndarray, known: Container[str]) -> str:
    """Why position targets [m] for the named joints cannot be taken, or '' if they can.

    A target is refused whole, never clamped here: a servo clamps what is out of its reach,
    but no stage moves beyond STROKE_MAX_M, so such a number is an error of the sender.
    """
    if len(joint_names) != position.size:
        return f'{len(joint_names)} names but {position.size} positions'
    if not np.isfinite(position).all():
        return f'a non-finite position target in {position.tolist()}'
    unknown = [n for n in joint_names if n not in known]
    if unknown:
        return f'unknown joint(s) {unknown}'
    if (np.abs(position) > STROKE_MAX_M).any():
        return f'a position target beyond {STROKE_MAX_M:g} m: {position.tolist()}'
    return ''
