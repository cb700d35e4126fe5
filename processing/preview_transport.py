"""The preview's compressed light transport: each scan pixel's reflectance function as its largest 2-D Haar
coefficients over the fisheye image (the contract between the compressor, the preview cache and the GPU).

A relit pixel is ``sum_n R_p(n) L(n) dOmega_n`` over the field's texels ``n``. Put both factors on the
``S x S`` Haar domain (``haar.haar_size`` of the fisheye image; the fisheye image at the top-left, zero
elsewhere): the transport image ``T_p[row, col] = R_p`` at each texel's ``(row, col)``, and the lighting
image ``l[row, col] = L dOmega``. The transform is orthonormal, so the relit pixel is ``sum_k T^_p[k]
l^[k]``; the transport keeps a few of the ``S^2`` coefficients per pixel and the lighting is transformed
exactly every frame (on the GPU), so the only error is the transport's truncation, fixed when the cache
is built: nothing changes with the rotation but the lighting, and the image cannot flicker by term
selection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .haar import haar2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PreviewTransport:
    """Per scan pixel, a variable number of Haar coefficients of its reflectance function.

    Attributes
    ----------
    rows, cols : int
        The scan's shape; pixel ``p = row * cols + col`` (row 0 at the top, as relit images).
    size : int
        ``S``, the Haar domain's side (a power of two covering the fisheye image).
    offsets : ndarray of int64, shape (P + 1,)
        Pixel ``p``'s terms are ``index[offsets[p]:offsets[p + 1]]``; ``offsets[0] == 0``.
    index : ndarray of uint32, shape (T,)
        Flat coefficient index ``row * S + col`` in ``haar``'s Mallat layout.
    values : ndarray of float16 or float32, shape (T, 3)
        The coefficients, RGB, in the field's units (1/sr).
    """

    rows: int
    cols: int
    size: int
    offsets: NDArray[np.int64]
    index: NDArray[np.uint32]
    values: NDArray[np.floating]

    def __post_init__(self) -> None:
        p = self.rows * self.cols
        if self.offsets.shape != (p + 1,) or int(self.offsets[0]) != 0:
            raise InputError(
                f"preview transport: offsets must be ({p + 1},) from 0, got {self.offsets.shape}"
            )
        t = int(self.offsets[-1])
        if self.index.shape != (t,) or self.values.shape != (t, 3):
            raise InputError(
                f"preview transport: {t} terms need index ({t},) and values ({t}, 3), "
                f"got {self.index.shape} and {self.values.shape}"
            )
        if t and int(self.index.max()) >= self.size * self.size:
            raise InputError(f"preview transport: an index is outside the {self.size} x {self.size} domain")

    @property
    def terms(self) -> int:
        """Total stored coefficients."""
        return int(self.offsets[-1])

    @property
    def nbytes(self) -> int:
        return int(self.offsets.nbytes + self.index.nbytes + self.values.nbytes)


def lighting_image(lighting: ArrayLike, texels: ArrayLike, size: int) -> FloatArray:
    """The ``S x S x 3`` lighting image: ``lighting`` (N, 3), radiance times solid angle per field texel,
    placed at each texel's ``(row, col)`` (``texels``, (N, 2)); zero elsewhere."""
    light = np.asarray(lighting, dtype=np.float64)
    where = np.asarray(texels, dtype=np.int64)
    if light.ndim != 2 or light.shape[1] != 3 or where.shape != (light.shape[0], 2):
        raise InputError(f"lighting (N, 3) and texels (N, 2) must match, got {light.shape} and {where.shape}")
    image = np.zeros((size, size, 3))
    image[where[:, 0], where[:, 1]] = light
    return image


def relight_transport(transport: PreviewTransport, lighting: ArrayLike, texels: ArrayLike) -> FloatArray:
    """The relit image (R, C, 3) from the compressed transport on the CPU (the GPU's reference).

    ``lighting`` (N, 3) is radiance times solid angle per field texel (``relight_dataset``'s lighting),
    ``texels`` (N, 2) their fisheye ``(row, col)``.
    """
    coefficients = haar2(lighting_image(lighting, texels, transport.size), axes=(0, 1)).reshape(-1, 3)
    pixels = transport.rows * transport.cols
    pixel = np.repeat(np.arange(pixels), np.diff(transport.offsets))
    index = transport.index.astype(np.int64)
    out = np.empty((pixels, 3))
    for c in range(3):  # a channel at a time: a third of the temporaries for a many-million-term transport
        terms = transport.values[:, c].astype(np.float64) * coefficients[index, c]
        out[:, c] = np.bincount(pixel, weights=terms, minlength=pixels)
    return out.reshape(transport.rows, transport.cols, 3)
