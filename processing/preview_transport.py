"""The preview's compressed light transport: the reflectance field as its largest 4-D Haar coefficients, a 2-D
Haar transform over the fisheye image times one over the scan's pixels (the contract between the
compressor, the preview cache and the GPU).

A relit pixel is ``sum_n R_p(n) L(n) dOmega_n`` over the field's texels ``n``. Put both factors on the
``S x S`` Haar domain (``haar.haar_size`` of the fisheye image; the fisheye image at the top-left, zero
elsewhere): the transport image ``T_p[row, col] = R_p`` at each texel's ``(row, col)``, and the lighting
image ``l[row, col] = L dOmega``. The transform is orthonormal, so the relit pixel is ``sum_k T^_p[k]
l^[k]``; the transport keeps a few of the ``S^2`` coefficients per pixel and the lighting is transformed
exactly every frame (on the GPU), so the only error is the transport's truncation, fixed when the cache
is built: nothing changes with the rotation but the lighting, and the image cannot flicker by term
selection.

**Across pixels too** (``pixel_size`` Q > 0): neighbouring scan pixels see nearly the same reflectance
function (a glossy lobe moves a little from one pixel to the next), so the field is also transformed over
the scan's pixels, on the ``Q x Q`` domain (``haar.haar_size(rows, cols)``; the scan at the top-left,
zero elsewhere). The transport's rows are then those pixel-domain coefficients ``a`` (Mallat layout, flat
``row * Q + col``), not pixels: ``sum_k T^[a, k] l^[k]`` is the pixel-domain transform of the relit
image, and one inverse 2-D Haar transform over ``Q x Q`` gives the image. At the same number of terms
this is 3-15 x more accurate on a glossy ball than per-pixel rows (docs/preview.md). With ``pixel_size``
0 the rows are the scan pixels ``p = row * cols + col`` themselves (the per-pixel scheme, kept for
comparison).

**Support bits** (``support``, optional): per scan pixel, where its reflectance function is non-zero
(``preview_support``); the relit image is then gated so that a pixel none of whose support is lit stays
black, as it is exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .haar import haar2, inverse_haar2
from .preview_support import gate, lit_cells, support_words, texel_cells

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PreviewTransport:
    """Per transport row, a variable number of Haar coefficients over the fisheye domain.

    Attributes
    ----------
    rows, cols : int
        The scan's shape; pixel ``p = row * cols + col`` (row 0 at the top, as relit images).
    size : int
        ``S``, the Haar domain's side (a power of two covering the fisheye image).
    offsets : ndarray of int64, shape (M + 1,)
        Row ``m``'s terms are ``index[offsets[m]:offsets[m + 1]]``; ``offsets[0] == 0``. ``M = Q * Q``
        pixel-domain coefficients when ``pixel_size`` is Q, else ``M = rows * cols`` pixels.
    index : ndarray of uint32, shape (T,)
        Flat coefficient index ``row * S + col`` in ``haar``'s Mallat layout.
    values : ndarray of float16 or float32, shape (T, 3)
        The coefficients, RGB, in the field's units (1/sr).
    pixel_size : int
        ``Q``, the pixel domain's side (``haar.haar_size(rows, cols)``) when the rows are transformed over
        the scan's pixels; 0 when they are the pixels themselves.
    support : ndarray of uint32, shape (rows * cols, W), optional
        Each scan pixel's support bits (``preview_support.support_bits``,
        ``W = support_words(S, rows * cols)``); None: no gate.
    nonnegative : bool
        Every reflectance value it was compressed from is >= 0 (the virtual stage's truth; not a measured
        field, whose noise is negative as often as positive). Lighting is radiance, never negative, so the
        exact relight is then >= 0 too, and the relit image is clamped at zero: that can only bring it
        closer.
    """

    rows: int
    cols: int
    size: int
    offsets: NDArray[np.int64]
    index: NDArray[np.uint32]
    values: NDArray[np.floating]
    pixel_size: int = 0
    support: NDArray[np.uint32] | None = None
    nonnegative: bool = False

    def __post_init__(self) -> None:
        q = self.pixel_size
        if q and (q & (q - 1) or q < max(self.rows, self.cols) or q >= 2 * max(self.rows, self.cols, 1)):
            raise InputError(
                f"preview transport: pixel_size must be the power of two covering the {self.rows} x "
                f"{self.cols} scan, got {q}"
            )
        p = self.row_count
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
        shape = (self.rows * self.cols, support_words(self.size, self.rows * self.cols))
        if self.support is not None and (self.support.shape != shape or self.support.dtype != np.uint32):
            raise InputError(
                f"preview transport: support must be uint32 {shape}, got {self.support.dtype} "
                f"{self.support.shape}"
            )

    @property
    def row_count(self) -> int:
        """``M``: pixel-domain coefficients ``Q * Q``, or scan pixels ``rows * cols``."""
        return self.pixel_size**2 if self.pixel_size else self.rows * self.cols

    @property
    def terms(self) -> int:
        """Total stored coefficients."""
        return int(self.offsets[-1])

    @property
    def nbytes(self) -> int:
        support = 0 if self.support is None else self.support.nbytes
        return int(self.offsets.nbytes + self.index.nbytes + self.values.nbytes + support)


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
    ``texels`` (N, 2) their fisheye ``(row, col)``. Gated by the transport's ``support`` when it has
    one (``preview_support.gate``), clamped at zero when it is ``nonnegative``.
    """
    coefficients = haar2(lighting_image(lighting, texels, transport.size), axes=(0, 1)).reshape(-1, 3)
    count = transport.row_count
    row = np.repeat(np.arange(count), np.diff(transport.offsets))
    index = transport.index.astype(np.int64)
    out = np.empty((count, 3))
    for c in range(3):  # a channel at a time: a third of the temporaries for a many-million-term transport
        terms = transport.values[:, c].astype(np.float64) * coefficients[index, c]
        out[:, c] = np.bincount(row, weights=terms, minlength=count)
    if transport.pixel_size:
        q = transport.pixel_size
        out = inverse_haar2(out.reshape(q, q, 3), axes=(0, 1))[: transport.rows, : transport.cols]
    image = out.reshape(transport.rows, transport.cols, 3)
    if transport.nonnegative:
        image = np.maximum(image, 0.0)
    if transport.support is None:
        return image
    cells = texel_cells(texels, transport.size, transport.rows * transport.cols)
    return gate(image, transport.support, lit_cells(lighting, cells))
