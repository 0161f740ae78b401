"""Whole sampled traces, worked joint by joint: each joint's samples contiguous (joint-major),
so the hysteresis runs along its segments and the linear stage block by block."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from piezo_ros.core.model.discretize import Zoh

TRANSPOSE_ROWS = 64  # samples moved at once into joint-major: cheaper than one strided copy
BLOCK = 32  # samples of a joint advanced by one matrix product
CHUNK = 1 << 17  # samples (of whole joints) worked on at once, to stay in cache


def joint_major(u: np.ndarray) -> np.ndarray:
    """u (samples x joints) as a C-contiguous (joints x samples) array; a view where u is
    already laid out so (a transposed joint-major array, or one joint)."""
    if u.T.flags.c_contiguous:
        return u.T
    out = np.empty(u.shape[::-1])
    for k in range(0, u.shape[0], TRANSPOSE_ROWS):
        out[:, k:k + TRANSPOSE_ROWS] = u[k:k + TRANSPOSE_ROWS].T
    return out


@lru_cache(maxsize=64)
def block_response(c: Zoh) -> BlockResponse:
    """The BlockResponse of these coefficients, built once (traces repeat their step)."""
    return BlockResponse(c)


class BlockResponse:
    """x_k, v_k of s_{k+1} = Phi s_k + Gamma F_k for joint-major force sharing the
    coefficients c, BLOCK samples at a time.

    Within a block, s_{b+i} = Phi^i s_b + sum_{j<i} Phi^(i-1-j) Gamma F_{b+j}: one matrix
    product for all blocks of all joints. Only the blocks' start states follow in sequence,
    a 2nd-order filter of the forcing summed over each block. x keeps within 2e-15 of its
    peak of the exact sums over 20 000 samples, where filtering every sample drifts to
    3-5e-14 (tested), and it takes half the time.
    """

    def __init__(self, c: Zoh) -> None:
        power = [(1.0, 0.0, 0.0, 1.0)]  # Phi^i, on floats: 2x2 products cost more in numpy
        for _ in range(BLOCK):
            a, b, d, e = power[-1]
            power.append((c.p00 * a + c.p01 * d, c.p00 * b + c.p01 * e,
                          c.p10 * a + c.p11 * d, c.p10 * b + c.p11 * e))
        powers = np.array(power).reshape(-1, 2, 2)
        impulse = powers[:BLOCK] @ np.array([c.g0, c.g1])  # (BLOCK, 2)
        lag = np.arange(BLOCK)[None, :] - 1 - np.arange(BLOCK)[:, None]  # i - 1 - j at [j, i]
        # C order: BLAS takes them as they are
        self._of_force = np.ascontiguousarray(np.where(
            (lag >= 0)[None], impulse[np.maximum(lag, 0)].transpose(2, 0, 1), 0.0))  # [x|v, j, i]
        self._of_start = np.ascontiguousarray(
            powers[:BLOCK].transpose(1, 2, 0))  # [x|v, start x|v, i]
        self._to_next = impulse[::-1].copy()  # forcing of a block, summed to its end state
        a = powers[BLOCK]
        # r_b = A r_(b-1) + E_b: transfer functions of E_x, E_v to x and to v
        self._den = (1.0, -(a[0, 0] + a[1, 1]), a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
        self._num = (((1.0, -a[1, 1]), (0.0, a[0, 1])), ((0.0, a[1, 0]), (1.0, -a[0, 0])))

    def __call__(self, force: np.ndarray, x0: np.ndarray, v0: np.ndarray, x: np.ndarray,
                 v: np.ndarray) -> None:
        """Fill x and v (rows x samples, C-contiguous, a whole number of blocks) from the
        rows of force, from the states (x0, v0) at sample 0."""
        from scipy.signal import lfilter  # 0.7 s to import: only where whole traces are

        rows, m = force.shape
        blocks = m // BLOCK
        f = force.reshape(rows * blocks, BLOCK)
        drive = np.empty((2, rows, blocks))  # E_0 = s_0, E_b = forcing of block b - 1
        drive[0, :, 0], drive[1, :, 0] = x0, v0
        drive[:, :, 1:] = (f @ self._to_next).reshape(rows, blocks, 2)[:, :-1].transpose(2, 0, 1)
        start = np.empty((rows * blocks, 2))
        for k, num in enumerate(self._num):
            start[:, k] = (lfilter(num[0], self._den, drive[0], axis=-1)
                           + lfilter(num[1], self._den, drive[1], axis=-1)).reshape(-1)
        for k, out in enumerate((x, v)):
            o = out.reshape(rows * blocks, BLOCK)
            np.matmul(f, self._of_force[k], out=o)
            o += start @ self._of_start[k]
