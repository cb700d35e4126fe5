"""Fast standard-normal samples for sensor noise: 16 random bits through a table of normal quantiles.

A frame needs about half a million normal samples; numpy's ziggurat takes ~9 ns each on this class of
machine, which alone would hold the simulator under 100 frames per second. Here each sample is a uniform
16-bit integer ``k`` (four per 64-bit word of the same PCG64 stream) mapped to the quantile
``ndtri((k + 0.5) / 65536)``, rescaled so the table's variance is exactly 1. The result is a discretised
normal: mean 0, variance 1, symmetric, resolution ~4e-5 sigma near the centre, tails cut at +-4.3 sigma
(probability 1.7e-5 of a sample beyond that in a true normal). For sensor noise that is rounded to whole
digital numbers this is indistinguishable from the normal (tests/plugins/virtual_stage/test_determinism.py).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

LEVELS = 1 << 16


@cache
def quantile_table() -> NDArray[np.float32]:
    """The 65536 quantiles, float32, variance exactly 1 (in float64 before rounding)."""
    table = ndtri((np.arange(LEVELS, dtype=np.float64) + 0.5) / LEVELS)
    table /= np.sqrt(np.mean(table**2))
    return np.asarray(table, dtype=np.float32)


def standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> NDArray[np.float32]:
    """Samples of shape ``shape`` as described in the module docstring, float32."""
    count = int(np.prod(shape))
    words = (count + 3) // 4
    bits = rng.bit_generator.random_raw(words).view(np.uint16)[:count]
    return quantile_table()[bits].reshape(shape)
