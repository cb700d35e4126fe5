"""What the preview's selection ranks a coefficient by, compiled: ``|c|^2 2^(-w j)`` summed over RGB.

``weighted_energy`` is ``np.einsum("bkc,bkc->bk", c, c) * weight`` in one pass, without the ``(b, K)``
temporary of the product and at the same float32 arithmetic (the three squares summed in order, then
the weight): bit for bit the einsum's (tested). On a 384 px camera (``K = 512^2``) the einsum and the
product were a sixth of the preview's time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray


def weighted_energy(coefficients: NDArray[np.float32], weight: NDArray[np.float32]) -> NDArray[np.float32]:
    """``(b, K)`` float32: ``sum_c coefficients[b, k, c]^2 * weight[k]`` for ``coefficients`` ``(b, K, 3)``
    float32 and ``weight`` ``(K,)`` float32."""
    values = np.ascontiguousarray(coefficients, dtype=np.float32)
    out = np.empty(values.shape[:2], np.float32)
    _energy(values, np.ascontiguousarray(weight, dtype=np.float32), out)
    return out


@njit(nogil=True, cache=True)
def _energy(values: Any, weight: Any, out: Any) -> None:
    for b in range(values.shape[0]):
        for k in range(values.shape[1]):
            total = values[b, k, 0] * values[b, k, 0]
            for c in range(1, values.shape[2]):
                total += values[b, k, c] * values[b, k, c]
            out[b, k] = total * weight[k]
