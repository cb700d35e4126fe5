"""Compressing a reflectance field into the preview's ``PreviewTransport``, streamed block by block.

Each scan pixel's reflectance function is placed on the ``S x S`` Haar domain (``preview_transport``),
transformed (``haar.haar2``), and a subset of its coefficients is kept. Which subset is the
``selection`` rule, at a total of ``round(budget * P)`` terms over ``P`` pixels:

- ``"global"`` (the default): the largest coefficients of the whole field, one global threshold on
  ``|c|^2`` (summed over RGB), each pixel holding at most ``max_terms``. It minimises the summed squared
  error of every transport row, so it spends terms where a row has energy left: a glossy lobe gets
  hundreds, a wall spot a few dozen.
- ``"count"``: the ``budget`` largest of every pixel.
- ``"relative"``: one global threshold on ``|c|^2 / |row|^2`` (each row's share of its own energy).

``coarse`` keeps the whole ``coarse x coarse`` top-left block of every pixel whatever the rule. Values
are stored as float32 (``dtype="float16"`` halves them, at a cost near bright lights: ``dtype`` below).
The measurements behind the defaults are in docs/preview.md.

A field is far larger than memory (40 000 pixels of 51 000 texels is 12 GB), so ``TransportCompressor``
takes it a block at a time and holds only candidate terms: for the global rules the best ``2 T`` seen so
far (the ``T``-th largest key of a subset can only be below the final threshold, so nothing pruned by it
is ever needed again).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .haar import haar2
from .preview_transport import PreviewTransport
from .relight import FieldLike

SELECTIONS = ("global", "count", "relative")
VALUE_DTYPES = ("float32", "float16")
#: ``max_terms`` when not given: four times the average.
DEFAULT_CAP = 4
#: Largest finite float16.
FLOAT16_MAX = float(np.finfo(np.float16).max)
#: Bound on the float32 Haar images of one batch of pixels, bytes.
BATCH_BYTES = 48 * 2**20


class TransportCompressor:
    """Takes the field block by block (``add``) and returns its ``PreviewTransport`` (``finish``).

    Parameters
    ----------
    rows, cols : int
        The scan's shape.
    texels : array_like of int, shape (N, 2)
        Fisheye ``(row, col)`` of each of the field's texels, inside the ``size x size`` domain.
    size : int
        ``S``, a power of two (``haar.haar_size`` of the fisheye image).
    budget : float or None
        Average terms per pixel (``round(budget * P)`` in all); None keeps every non-zero coefficient
        (small fields only).
    selection : {"global", "count", "relative"}
        The rule (module docstring).
    max_terms : int, optional
        Most terms of one pixel; default ``DEFAULT_CAP * budget`` (``"count"``: ``budget``).
    coarse : int
        Side of the top-left block kept in every pixel (0: none; a power of two).
    dtype : {"float32", "float16"}
        The stored values. float16 (beyond 65504: float32) rounds each coefficient by up to 2^-11 of
        itself, and a wall spot's large coefficients then leak a ghost of ~2^-11 of its peak over the
        directions near it: a sun there adds up to ~10 % to the pixel (docs/preview.md).
    """

    def __init__(
        self,
        rows: int,
        cols: int,
        texels: ArrayLike,
        size: int,
        *,
        budget: float | None,
        selection: str = "global",
        max_terms: int | None = None,
        coarse: int = 0,
        dtype: str = "float32",
    ) -> None:
        if dtype not in VALUE_DTYPES:
            raise InputError(f"dtype: expected one of {', '.join(VALUE_DTYPES)}, got {dtype!r}")
        self.dtype = dtype
        self.rows, self.cols, self.size = int(rows), int(cols), int(size)
        self._texels = np.asarray(texels, dtype=np.int64)
        self._pixels = self.rows * self.cols
        self.selection = selection
        _check_geometry(self.rows, self.cols, self._texels, self.size)
        self.budget, self.max_terms, self.total = _check_budget(
            budget, selection, max_terms=max_terms, coarse=coarse, size=self.size, pixels=self._pixels
        )
        self.coarse = int(coarse)
        side = np.arange(self.size * self.size)
        self._coarse = np.flatnonzero((side // self.size < coarse) & (side % self.size < coarse))
        self._seen = np.zeros((self.rows, self.cols), dtype=bool)
        self._pool: list[tuple[NDArray[Any], ...]] = []
        self._pooled = 0
        self._floor = 0.0  # candidates below it can never be kept

    def add(self, block: ArrayLike, row: int, col: int) -> None:
        """Compress scan pixels ``[row:row + h, col:col + w]``: ``block`` (h, w, N, 3), 1/sr (worked on
        as float32: a float16 field converts exactly)."""
        data = np.asarray(block, dtype=np.float32)
        n = self._texels.shape[0]
        if data.ndim != 4 or data.shape[2:] != (n, 3):
            raise InputError(f"field block: expected shape (h, w, {n}, 3), got {data.shape}")
        h, w = data.shape[:2]
        if not (row >= 0 and col >= 0 and row + h <= self.rows and col + w <= self.cols):
            raise InputError(f"field block at ({row}, {col}) of {h} x {w} is outside the {self.rows} x "
                             f"{self.cols} scan")  # fmt: skip
        if self._seen[row : row + h, col : col + w].any():
            raise InputError(f"field block at ({row}, {col}): some of its pixels were added before")
        if not np.isfinite(data).all():
            raise InputError(f"field block at ({row}, {col}): reflectance must be finite")
        self._seen[row : row + h, col : col + w] = True
        pixel = ((row + np.arange(h))[:, None] * self.cols + (col + np.arange(w))[None, :]).ravel()
        flat = data.reshape(h * w, n, 3)
        batch = max(1, BATCH_BYTES // (self.size * self.size * 3 * 4))
        for start in range(0, h * w, batch):
            self._candidates(flat[start : start + batch], pixel[start : start + batch])

    def _candidates(self, rows: NDArray[np.float32], pixel: NDArray[np.int64]) -> None:
        s = self.size
        image = np.zeros((rows.shape[0], s, s, 3), dtype=np.float32)
        image[:, self._texels[:, 0], self._texels[:, 1]] = rows
        coefficients = haar2(image, axes=(1, 2), dtype=np.float32).reshape(rows.shape[0], s * s, 3)
        del image
        key = np.einsum("bkc,bkc->bk", coefficients, coefficients)
        if self.selection == "relative":
            energy = key.sum(axis=1, keepdims=True)
            key = np.divide(key, energy, out=np.zeros_like(key), where=energy > 0)
        if self._coarse.size:
            forced = key[:, self._coarse]
            key[:, self._coarse] = np.where(forced > 0, np.inf, 0.0)
        # Candidates: above the pool's floor (nothing below it can be kept) and, in a pixel with more
        # than max_terms of those, its max_terms largest.
        keep = (key > 0) & (key >= self._floor)
        over = np.flatnonzero(keep.sum(axis=1) > self.max_terms)
        if over.size:
            crowded = key[over]
            top = np.argpartition(-crowded, self.max_terms - 1, axis=1)[:, : self.max_terms]
            best = np.zeros(crowded.shape, dtype=bool)
            np.put_along_axis(best, top, True, axis=1)
            keep[over] &= best
        which, index = np.nonzero(keep)
        values, keys = coefficients[which, index], key[which, index]
        self._pool.append((pixel[which].astype(np.int32), index.astype(np.uint32), values, keys))
        self._pooled += int(index.size)
        if self.selection != "count" and self.total is not None and self._pooled > 2 * self.total:
            self._prune(self.total)

    def _prune(self, total: int) -> None:
        pixel, index, values, key = (np.concatenate(part) for part in zip(*self._pool, strict=True))
        if key.size > total:
            best = np.argpartition(-key, total - 1)[:total]
            self._floor = max(self._floor, float(key[best].min()))
            pixel, index, values, key = pixel[best], index[best], values[best], key[best]
        self._pool = [(pixel, index, values, key)]
        self._pooled = int(key.size)

    def finish(self) -> PreviewTransport:
        """The transport; within a pixel, terms are in decreasing order of ``|c|^2`` (forced coarse terms
        first), so any prefix of a pixel's terms is its best shorter approximation by the same rule."""
        if not self._seen.all():
            missing = int((~self._seen).sum())
            raise InputError(f"field: {missing} of {self._pixels} scan pixels were never added")
        if self._pool:
            self._prune(self.total if self.total is not None and self.selection != "count" else self._pooled)
            pixel, index, values, key = self._pool[0]
        else:
            pixel, index = np.zeros(0, np.int32), np.zeros(0, np.uint32)
            values, key = np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
        order = np.lexsort((index, -key, pixel))
        counts = np.bincount(pixel[order], minlength=self._pixels)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        peak = float(np.abs(values).max(initial=0.0))
        dtype = np.float16 if self.dtype == "float16" and peak <= FLOAT16_MAX else np.float32
        return PreviewTransport(
            self.rows, self.cols, self.size, offsets, index[order], values[order].astype(dtype)
        )


def compress_transport(
    field: FieldLike | ArrayLike,
    texels: ArrayLike,
    size: int,
    *,
    budget: float | None = 160,
    selection: str = "global",
    max_terms: int | None = None,
    coarse: int = 0,
    dtype: str = "float32",
) -> PreviewTransport:
    """The preview transport of a whole field, read a chunk at a time.

    Parameters
    ----------
    field : array-like, shape (R, C, N, 3)
        Reflectance functions, 1/sr: a numpy array, or anything sliced lazily (a Zarr array is read
        chunk by chunk along its ``chunks``, each chunk once).
    texels : array_like of int, shape (N, 2)
        Fisheye ``(row, col)`` of each texel (``field/texels``).
    size : int
        ``S``, the Haar domain's side (``haar.haar_size(height, width)`` of the fisheye image).
    budget, selection, max_terms, coarse, dtype
        As ``TransportCompressor``.

    Examples
    --------
    >>> field = np.zeros((1, 2, 3, 3)); field[0, 1, 2] = 1.0
    >>> t = compress_transport(field, [[0, 0], [0, 1], [1, 1]], 2, budget=2)
    >>> t.terms, t.offsets.tolist()
    (4, [0, 0, 4])
    """
    shape = tuple(int(v) for v in getattr(field, "shape", np.shape(field)))
    if len(shape) != 4 or shape[3] != 3:
        raise InputError(f"field: expected shape (R, C, N, 3), got {shape}")
    rows, cols = shape[:2]
    compressor = TransportCompressor(
        rows, cols, texels, size, budget=budget, selection=selection, max_terms=max_terms, coarse=coarse,
        dtype=dtype,
    )  # fmt: skip
    source = field if hasattr(field, "shape") else np.asarray(field)
    for r, c, h, w in field_blocks(shape, getattr(field, "chunks", None)):
        compressor.add(np.asarray(source[r : r + h, c : c + w]), r, c)  # type: ignore[index]
    return compressor.finish()


def field_blocks(shape: tuple[int, ...], chunks: Any = None) -> Iterator[tuple[int, int, int, int]]:
    """``(row, col, h, w)`` of the blocks a field of ``shape`` (R, C, N, 3) is read in: its ``chunks`` when
    it has them (each chunk read once), else bands of whole rows of about 64 MB as float64."""
    rows, cols, n = shape[:3]
    if chunks is not None and len(chunks) >= 2:
        br, bc = int(chunks[0]), int(chunks[1])
    else:  # about 64 MB of float64 a block
        br, bc = max(1, (64 * 2**20) // max(1, cols * n * 3 * 8)), cols
    for r in range(0, rows, br):
        for c in range(0, cols, bc):
            yield r, c, min(br, rows - r), min(bc, cols - c)


def _check_geometry(rows: int, cols: int, texels: NDArray[np.int64], size: int) -> None:
    if rows < 1 or cols < 1:
        raise InputError(f"scan: expected at least 1 x 1 pixels, got {rows} x {cols}")
    if size < 1 or size & (size - 1):
        raise InputError(f"size: the Haar domain's side must be a power of two, got {size}")
    if texels.ndim != 2 or texels.shape[1] != 2:
        raise InputError(f"texels: expected shape (N, 2), got {texels.shape}")
    if texels.size and (texels.min() < 0 or texels.max() >= size):
        raise InputError(f"texels: every (row, col) must be inside the {size} x {size} domain")


def _check_budget(
    budget: float | None, selection: str, *, max_terms: int | None, coarse: int, size: int, pixels: int
) -> tuple[float | None, int, int | None]:
    if selection not in SELECTIONS:
        raise InputError(f"selection: expected one of {', '.join(SELECTIONS)}, got {selection!r}")
    domain = size * size
    if coarse < 0 or (coarse and coarse & (coarse - 1)) or coarse > size:
        raise InputError(f"coarse: expected 0 or a power of two up to {size}, got {coarse}")
    if budget is None:
        if max_terms is not None:
            raise InputError("max_terms: give a budget too (None keeps every coefficient)")
        return None, domain, None
    if not (math.isfinite(budget) and budget > 0):
        raise InputError(f"budget: expected a positive number of terms per pixel, got {budget}")
    if selection == "count":
        if max_terms is not None or budget != round(budget):
            raise InputError("budget: the count rule keeps a whole number of terms per pixel (no max_terms)")
        cap = int(budget)
    else:
        cap = math.ceil(DEFAULT_CAP * budget) if max_terms is None else int(max_terms)
    if cap < max(1, budget):
        raise InputError(f"max_terms: must be at least the budget ({budget}), got {cap}")
    if coarse * coarse > min(budget, cap):
        raise InputError(f"coarse: its {coarse * coarse} terms a pixel do not fit a budget of {budget}")
    return float(budget), min(cap, domain), max(1, round(budget * pixels))
