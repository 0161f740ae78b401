"""Whole sampled traces are worked joint by joint: each joint's samples contiguous
(joint-major)."""
from __future__ import annotations

import numpy as np

TRANSPOSE_ROWS = 64  # samples moved at once into joint-major: cheaper than one strided copy


def joint_major(u: np.ndarray) -> np.ndarray:
    """u (samples x joints) as a C-contiguous (joints x samples) array; a view where u is
    already laid out so (a transposed joint-major array, or one joint)."""
    if u.T.flags.c_contiguous:
        return u.T
    out = np.empty(u.shape[::-1])
    for k in range(0, u.shape[0], TRANSPOSE_ROWS):
        out[:, k:k + TRANSPOSE_ROWS] = u[k:k + TRANSPOSE_ROWS].T
    return out
