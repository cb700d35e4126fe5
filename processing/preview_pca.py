"""Truncated PCA of a reflectance field: the alternative the preview's Haar transport is measured against.

Every colour channel of every pixel is one row of a ``(3P, N)`` matrix over texels; its best rank-``r``
approximation (a truncated SVD, not mean-centred) is ``r`` orthonormal basis functions over texels and
``3r`` coefficients a pixel. Relighting projects the lighting on the basis once a frame (``3 r N``
multiply-adds) and then costs ``3 r`` a pixel, with no index to fetch: at ``r`` equal to the Haar budget
the per-pixel cost is the same, and ``r = 4/3`` budget stores as much per pixel (float32: 12 bytes a rank
against 16 a Haar term). The SVD needs the field in memory: this is for comparisons on small fields.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PCATransport:
    """A rank-``r`` field: ``F[p, n, c] ~ sum_j coefficients[p, c, j] * basis[j, n]``.

    Attributes
    ----------
    rows, cols : int
        The scan's shape (pixel ``p = row * cols + col``).
    basis : ndarray of float32, shape (r, N)
        Orthonormal rows over the field's texels.
    coefficients : ndarray of float32, shape (P, 3, r)
        Per pixel and channel, 1/sr.
    """

    rows: int
    cols: int
    basis: NDArray[np.float32]
    coefficients: NDArray[np.floating]

    @property
    def rank(self) -> int:
        return int(self.basis.shape[0])

    @property
    def nbytes(self) -> int:
        return int(self.basis.nbytes + self.coefficients.nbytes)


def pca_transport(field: ArrayLike, rank: int) -> PCATransport:
    """The rank-``rank`` truncated SVD of ``field`` (R, C, N, 3), 1/sr (held in memory as float64)."""
    data = np.asarray(field, dtype=np.float64)
    if data.ndim != 4 or data.shape[3] != 3:
        raise InputError(f"field: expected shape (R, C, N, 3), got {data.shape}")
    rows, cols, n, _ = data.shape
    matrix = data.transpose(0, 1, 3, 2).reshape(rows * cols * 3, n)
    if not 1 <= rank <= min(matrix.shape):
        raise InputError(f"rank: expected 1 to {min(matrix.shape)}, got {rank}")
    if matrix.shape[0] <= n:  # the smaller Gram matrix: pixels x pixels
        values, vectors = np.linalg.eigh(matrix @ matrix.T)
        top = vectors[:, np.argsort(values)[::-1][:rank]]
        basis = top.T @ matrix
    else:
        values, vectors = np.linalg.eigh(matrix.T @ matrix)
        basis = vectors[:, np.argsort(values)[::-1][:rank]].T
    orthonormal = np.linalg.qr(basis.T)[0].T  # the Gram route loses orthogonality in small components
    coefficients = (matrix @ orthonormal.T).reshape(rows * cols, 3, rank)
    return PCATransport(rows, cols, orthonormal.astype(np.float32), coefficients.astype(np.float32))


def relight_pca(pca: PCATransport, lighting: ArrayLike) -> FloatArray:
    """The relit image (R, C, 3) under ``lighting`` (N, 3), radiance times solid angle per texel."""
    light = np.asarray(lighting, dtype=np.float64)
    if light.shape != (pca.basis.shape[1], 3):
        raise InputError(f"lighting: expected shape ({pca.basis.shape[1]}, 3), got {light.shape}")
    projected = pca.basis.astype(np.float64) @ light  # (r, 3): once a frame
    out: FloatArray = np.einsum("pcj,jc->pc", pca.coefficients.astype(np.float64), projected)
    return out.reshape(pca.rows, pca.cols, 3)
