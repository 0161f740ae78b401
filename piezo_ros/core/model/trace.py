"""The linear stage over a whole sampled force trace, at C speed (two 2nd-order filters)."""
from __future__ import annotations

import numpy as np

from piezo_ros.core.model.discretize import Zoh


def linear_response(force: np.ndarray, c: Zoh, x0: np.ndarray,
                    v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x_k, v_k of s_{k+1} = Phi s_k + Gamma F_k from s_0 = (x0, v0), for samples x joints
    of force sharing the coefficients c."""
    from scipy.signal import lfilter  # 0.7 s to import: only where whole traces are computed

    n = force.shape[0]
    x, v = np.empty(force.shape), np.empty(force.shape)
    if n == 0:
        return x, v
    x[0], v[0] = x0, v0
    if n == 1:
        return x, v
    x[1] = c.p00 * x0 + c.p01 * v0 + c.g0 * force[0]
    v[1] = c.p10 * x0 + c.p11 * v0 + c.g1 * force[0]
    a1, a2 = -(c.p00 + c.p11), c.p00 * c.p11 - c.p01 * c.p10
    for out, b in ((x, (c.g0, c.p01 * c.g1 - c.p11 * c.g0)),
                   (v, (c.g1, c.p10 * c.g0 - c.p00 * c.g1))):
        if n > 2:
            # the filter's state after out[0], out[1] with force[0] in (transposed direct form)
            zi = np.stack([b[1] * force[0] - a1 * out[1] - a2 * out[0], -a2 * out[1]])
            # along the last axis of the transposed view: 4x faster than axis=0 here
            filtered, _ = lfilter(b, (1.0, a1, a2), force[1:n - 1].T, axis=-1, zi=zi.T)
            out[2:] = filtered.T
    return x, v
