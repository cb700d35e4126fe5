"""Compressing a reflectance field into the preview's ``PreviewTransport``, streamed block by block.

Each scan pixel's reflectance function is placed on the ``S x S`` Haar domain (``preview_transport``) and
transformed (``haar.haar2``). With ``across_pixels`` the field is then transformed over the scan's pixels
too, a tile at a time (``pixel_tiles``): the transport's rows are the ``Q x Q`` pixel-domain
coefficients. By default both are tried on the same pass and the one that keeps more of the field's
energy is returned (``TransportCompressor``). A subset of all those coefficients is kept. Which subset
is the ``selection`` rule, at a total of ``round(budget * P)`` terms over ``P`` scan pixels:

- ``"global"`` (the default): the largest coefficients of the whole field, one global threshold on
  ``|c|^2 2^(-level_weight j)`` (summed over RGB; ``j`` the coefficient's level over the fisheye domain,
  ``haar.level_of``), each row holding at most ``max_terms``. The transforms are orthonormal, so with
  ``level_weight`` 0 it minimises the field's summed squared error: it spends terms where the field has
  energy left (per pixel, a glossy lobe gets hundreds, a wall spot a few dozen; across pixels, the coarse
  rows that hold what a region's pixels share get thousands). The relit image's error is the transport's
  error weighted by the lighting's coefficients, and a lighting image holds less at its finer levels (even
  a sun is spread over a texel or two by the lighting pass's footprint, and sky, softboxes and walls are
  smooth), so the default ``LEVEL_WEIGHT`` of 1 gives the coarser levels more of the budget (measured on
  the benchmark's glossy ball: docs/preview.md).
- ``"count"``: the ``budget`` largest of every row.
- ``"relative"``: one global threshold on ``|c|^2 / |row|^2`` (each row's share of its own energy).

``coarse`` keeps the whole ``coarse x coarse`` top-left block of every pixel whatever the rule. Values
are stored as float32 (``dtype="float16"`` halves them, at a cost near bright lights: ``dtype`` below).
Each pixel's support bits (``preview_support``) are kept on the same pass.
The measurements behind the defaults are in docs/preview.md.

A field is far larger than memory (40 000 pixels of 51 000 texels is 12 GB), so ``TransportCompressor``
takes it a block at a time and holds only candidate terms: for the global rules the best ``PRUNE_AT T``
seen so far (the ``T``-th largest key of a subset can only be below the final threshold, so nothing
pruned by it is ever needed again).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .haar import haar2, haar_size, level_of
from .haar_fast import haar2_inplace
from .pixel_tiles import tile_positions, tile_side
from .preview_rank import weighted_energy
from .preview_support import support_bits, support_words, texel_cells
from .preview_transport import PreviewTransport
from .relight import FieldLike

SELECTIONS = ("global", "count", "relative")
VALUE_DTYPES = ("float32", "float16")
#: ``max_terms`` when not given: four times the average.
DEFAULT_CAP = 4
#: Largest finite float16.
FLOAT16_MAX = float(np.finfo(np.float16).max)
#: ``level_weight`` when not given: a coefficient of fisheye level ``j`` competes with ``|c|^2 2^(-j)``.
LEVEL_WEIGHT = 1.0
#: A global rule's candidates are pruned back to the ``T`` best once there are this many times ``T``: the
#: pool of a scheme holds at most about ``PRUNE_AT * T`` terms of 24 bytes (docs/processing.md, memory).
PRUNE_AT = 1.5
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
        Average terms per scan pixel (``round(budget * P)`` in all); None keeps every non-zero
        coefficient (small fields only).
    selection : {"global", "count", "relative"}
        The rule (module docstring).
    max_terms : int, optional
        Most terms of one row; default ``DEFAULT_CAP * budget`` for pixel rows (``"count"``: ``budget``),
        no limit across pixels (the GPU splits long rows).
    coarse : int
        Side of the top-left block kept in every row (0: none; a power of two).
    across_pixels : bool or None
        Transform over the scan's pixels too (``preview_transport``); False keeps one row per pixel;
        None (the default) selects both ways on the same pass and keeps the one that keeps more of the
        field's energy (``kept_energy``): across pixels when neighbouring pixels see alike (a densely
        scanned object), per pixel when they do not (a coarse scan of mirror-like spots).
    level_weight : float
        ``w``: the rules rank a coefficient of fisheye level ``j`` by ``|c|^2 2^(-w j)`` (0: by its energy
        alone; the module docstring). ``kept_energy`` and the choice between the schemes are in the same
        weighted measure.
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
        across_pixels: bool | None = None,
        level_weight: float = LEVEL_WEIGHT,
    ) -> None:
        if dtype not in VALUE_DTYPES:
            raise InputError(f"dtype: expected one of {', '.join(VALUE_DTYPES)}, got {dtype!r}")
        self.dtype = dtype
        self.rows, self.cols, self.size = int(rows), int(cols), int(size)
        self.kept_energy: dict[str, float] = {}
        self._energy = 0.0  # the field's, summed over the per-pixel coefficients
        if not (math.isfinite(level_weight) and level_weight >= 0):
            raise InputError(f"level_weight: expected a number >= 0, got {level_weight!r}")
        self.level_weight = float(level_weight)
        # what each fisheye coefficient's energy is ranked by (the same for both schemes: the transform
        # over the pixels keeps each fisheye coefficient's weighted energy)
        levels = level_of(np.arange(size * size), size)
        self._weight = (2.0 ** (-self.level_weight * levels)).astype(np.float32)
        self._texels = np.asarray(texels, dtype=np.int64)
        self._pixels = self.rows * self.cols
        self.selection = selection
        _check_geometry(self.rows, self.cols, self._texels, self.size)
        # every pixel's support bits (preview_support): 2 KB a pixel at S = 256
        self._cells = texel_cells(self._texels, self.size, self._pixels)
        self._support = np.zeros((self._pixels, support_words(self.size, self._pixels)), dtype=np.uint32)
        self._nonnegative = True  # no reflectance value below zero so far (PreviewTransport.nonnegative)
        q = haar_size(self.rows, self.cols)
        self.coarse = int(coarse)
        side = np.arange(self.size * self.size)
        self._coarse = np.flatnonzero((side // self.size < coarse) & (side % self.size < coarse))
        self._seen = np.zeros((self.rows, self.cols), dtype=bool)
        # One selection a scheme tried: per pixel, across pixels, or both (the better one is kept).
        self._selections: dict[int, _Selection] = {}
        for pixel_size in (0, q) if across_pixels is None else (q,) if across_pixels else (0,):
            cap = max_terms
            if pixel_size and cap is None and selection != "count" and budget is not None:
                cap = self.size * self.size  # a coarse row shares what many pixels have: no cap
            self.budget, cap_terms, self.total = _check_budget(
                budget, selection, max_terms=cap, coarse=coarse, size=self.size, pixels=self._pixels
            )
            self._selections[pixel_size] = _Selection(cap_terms)
        self.pixel_size = q if across_pixels else 0  # the scheme chosen (``finish`` decides "auto")
        self.max_terms = self._selections[self.pixel_size if across_pixels is not None else 0].max_terms
        # Across pixels: tiles of the scan being filled (pixel-domain transform once complete), and the
        # coarse image of the tiles' scaling coefficients (pixel_tiles).
        self.tile = tile_side(q) if across_pixels is not False else 0
        self._grid = q // self.tile if self.tile else 0
        self._tiles: dict[tuple[int, int], tuple[NDArray[np.float32], list[int]]] = {}
        self._coarse_image: NDArray[np.float32] | None = None

    def add(self, block: ArrayLike, row: int, col: int) -> None:
        """Compress scan pixels ``[row:row + h, col:col + w]``: ``block`` (h, w, N, 3), 1/sr (worked on
        as float32: a float16 field converts exactly). The same as ``absorb(prepare(block, row, col))``."""
        self.absorb(self.prepare(block, row, col))

    def prepare(self, block: ArrayLike, row: int, col: int) -> Prepared:
        """The per-pixel work on a block, which changes nothing of the compressor's: its checks, each
        pixel's Haar coefficients, support bits and ranking keys. It may run in another thread while
        ``absorb`` takes the block before (``preview_cache.write_preview`` does so); ``absorb`` must then
        take the blocks in the order prepared."""
        data = np.asarray(block, dtype=np.float32)
        n = self._texels.shape[0]
        if data.ndim != 4 or data.shape[2:] != (n, 3):
            raise InputError(f"field block: expected shape (h, w, {n}, 3), got {data.shape}")
        h, w = data.shape[:2]
        if not (row >= 0 and col >= 0 and row + h <= self.rows and col + w <= self.cols):
            raise InputError(
                f"field block at ({row}, {col}) of {h} x {w} is outside the {self.rows} x {self.cols} scan"
            )
        if not np.isfinite(data).all():
            raise InputError(f"field block at ({row}, {col}): reflectance must be finite")
        pixel = ((row + np.arange(h))[:, None] * self.cols + (col + np.arange(w))[None, :]).ravel()
        flat = data.reshape(h * w, n, 3)
        batch = max(1, BATCH_BYTES // (self.size * self.size * 3 * 4))
        batches = []
        for start in range(0, h * w, batch):
            rows = flat[start : start + batch]
            coefficients = self._fisheye_transform(rows)
            support = support_bits(rows, self._cells, self._support.shape[1])
            key = self._key(coefficients) if 0 in self._selections else None
            batches.append((pixel[start : start + batch], coefficients, support, key))
        return Prepared(row, col, h, w, bool((data < 0).any()), batches)

    def absorb(self, prepared: Prepared) -> None:
        """Take a prepared block into the selections (and the tiles across pixels)."""
        row, col, h, w = prepared.row, prepared.col, prepared.height, prepared.width
        if self._seen[row : row + h, col : col + w].any():
            raise InputError(f"field block at ({row}, {col}): some of its pixels were added before")
        self._seen[row : row + h, col : col + w] = True
        self._nonnegative = self._nonnegative and not prepared.negative
        for pixel, coefficients, support, key in prepared.batches:
            self._support[pixel] = support
            if key is not None:
                self._offer(0, coefficients, key, pixel)
            if self.tile:
                self._into_tiles(coefficients, pixel)

    @property
    def energy(self) -> float:
        """The field's energy ``sum |R|^2 dtexel`` so far, weighted by level as the rules rank it
        (``level_weight``; over the per-pixel coefficients, 0 when only the scheme across pixels is tried)."""
        return self._energy

    def _fisheye_transform(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(b, N, 3)`` reflectance functions to their ``(b, S * S, 3)`` Haar coefficients."""
        s = self.size
        image = np.zeros((rows.shape[0], s, s, 3), dtype=np.float32)
        image[:, self._texels[:, 0], self._texels[:, 1]] = rows
        return haar2_inplace(image, axes=(1, 2)).reshape(rows.shape[0], s * s, 3)

    def _into_tiles(self, coefficients: NDArray[np.float32], pixel: NDArray[np.int64]) -> None:
        """Put pixels' coefficients in their tiles; transform each tile that is complete."""
        b, q = self.tile, self._grid * self.tile
        row, col = np.divmod(pixel, self.cols)
        for k in range(pixel.size):
            key = (int(row[k]) // b, int(col[k]) // b)
            if key not in self._tiles:
                rows_in = min(self.rows, (key[0] + 1) * b) - key[0] * b
                cols_in = min(self.cols, (key[1] + 1) * b) - key[1] * b
                empty = np.zeros((b, b, *coefficients.shape[1:]), np.float32)
                self._tiles[key] = (empty, [rows_in * cols_in])
            data, left = self._tiles[key]
            data[row[k] % b, col[k] % b] = coefficients[k]
            left[0] -= 1
            if left[0] == 0:
                del self._tiles[key]
                self._finish_tile(data, key, q)

    def _finish_tile(self, data: NDArray[np.float32], key: tuple[int, int], q: int) -> None:
        b, grid = self.tile, self._grid
        # the tile is this method's to overwrite: transformed where it is (haar_fast)
        local = haar2_inplace(data, axes=(0, 1)).reshape(b * b, *data.shape[2:])
        if self._coarse_image is None:
            self._coarse_image = np.zeros((grid, grid, *data.shape[2:]), np.float32)
        self._coarse_image[key] = local[0]
        if b > 1:
            self._candidates(q, local[1:], tile_positions(b, grid, *key)[1:])

    def _candidates(self, scheme: int, coefficients: NDArray[np.float32], pixel: NDArray[np.int64]) -> None:
        """Offer scheme ``scheme``'s selection (0: per pixel, else Q) the rows ``pixel`` (pixels, or flat
        pixel-domain indices), whose coefficients are ``(b, S * S, 3)``."""
        self._offer(scheme, coefficients, self._key(coefficients), pixel)

    def _key(self, coefficients: NDArray[np.float32]) -> tuple[NDArray[np.float32], float]:
        """What the rule ranks each coefficient of ``(b, S * S, 3)`` rows by ``(b, S * S)``, and the rows'
        level-weighted energy (the key before the rule's changes). Changes nothing of the compressor's."""
        key = weighted_energy(coefficients, self._weight)  # einsum("bkc,bkc->bk") * weight, bit for bit
        energy = float(key.sum(dtype=np.float64))
        if self.selection == "relative":
            rows = key.sum(axis=1, keepdims=True)
            key = np.divide(key, rows, out=np.zeros_like(key), where=rows > 0)
        if self._coarse.size:
            forced = key[:, self._coarse]
            key[:, self._coarse] = np.where(forced > 0, np.inf, 0.0)
        return key, energy

    def _offer(
        self,
        scheme: int,
        coefficients: NDArray[np.float32],
        ranked: tuple[NDArray[np.float32], float],
        pixel: NDArray[np.int64],
    ) -> None:
        key, energy = ranked
        if scheme == 0:
            self._energy += energy
        chosen = self._selections[scheme]
        chosen.offer(coefficients, key, pixel)
        if self.selection != "count" and self.total is not None and chosen.pooled > PRUNE_AT * self.total:
            chosen.prune(self.total)

    def finish(self) -> PreviewTransport:
        """The transport; within a pixel, terms are in decreasing order of their rank ``|c|^2 2^(-w j)``
        (forced coarse terms first), so any prefix of a pixel's terms is its best shorter approximation
        by the same rule."""
        if not self._seen.all():
            missing = int((~self._seen).sum())
            raise InputError(f"field: {missing} of {self._pixels} scan pixels were never added")
        if self._coarse_image is not None:
            grid, q = self._grid, self._grid * self.tile
            coarse = haar2(self._coarse_image, axes=(0, 1), dtype=np.float32)
            self._coarse_image = None
            where = (np.arange(grid)[:, None] * q + np.arange(grid)[None, :]).ravel()
            self._candidates(q, coarse.reshape(grid * grid, *coarse.shape[2:]), where)
        results = {}
        for scheme, chosen in self._selections.items():
            every = self.total is None or self.selection == "count"
            results[scheme] = chosen.take(None if every else self.total)
            self.kept_energy["across pixels" if scheme else "per pixel"] = float(
                results[scheme][3].astype(np.float64).sum()
            )
        # The orthonormal schemes hold the same (level-weighted) energy, so the one that keeps more loses
        # less (with the "global" rule, the smaller weighted squared error of the whole field). Within
        # float32's rounding of the whole (both keep all, or all but noise), per pixel: it needs no
        # inverse pass.
        self.pixel_size = min(self._selections)
        if len(results) == 2:
            q = max(self._selections)
            kept = {k: float(v[3].astype(np.float64).sum()) for k, v in results.items()}
            if kept[q] > kept[0] + 1e-6 * self._energy:
                self.pixel_size = q
        self.max_terms = self._selections[self.pixel_size].max_terms
        pixel, index, values, key = results[self.pixel_size]
        order = np.lexsort((index, -key, pixel))
        counts = np.bincount(pixel[order], minlength=self.pixel_size**2 or self._pixels)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        peak = float(np.abs(values).max(initial=0.0))
        dtype = np.float16 if self.dtype == "float16" and peak <= FLOAT16_MAX else np.float32
        return PreviewTransport(
            self.rows,
            self.cols,
            self.size,
            offsets,
            index[order],
            values[order].astype(dtype),
            pixel_size=self.pixel_size,
            support=self._support,
            nonnegative=self._nonnegative,
        )


@dataclass(frozen=True)
class Prepared:
    """A block of scan pixels ``[row:row + height, col:col + width]`` after ``TransportCompressor.prepare``:
    whether any value is negative, and per batch of pixels their flat indices ``(b,)``, Haar coefficients
    ``(b, S * S, 3)`` float32, support bits ``(b, words)`` and ranking keys (None when only the scheme
    across pixels is tried)."""

    row: int
    col: int
    height: int
    width: int
    negative: bool
    batches: list[tuple[Any, ...]]


class _Selection:
    """The candidate terms one scheme keeps while the field streams in: above ``floor`` (the ``T``-th
    largest key of a subset, below which nothing can be kept) and at most ``max_terms`` a row."""

    def __init__(self, max_terms: int) -> None:
        self.max_terms = max_terms
        self.pool: list[tuple[NDArray[Any], ...]] = []
        self.pooled = 0
        self.floor = 0.0

    def offer(
        self, coefficients: NDArray[np.float32], key: NDArray[np.float32], row: NDArray[np.int64]
    ) -> None:
        """Rows ``row``'s coefficients ``(b, S * S, 3)`` with their keys ``(b, S * S)``."""
        keep = (key > 0) & (key >= self.floor)
        over = np.flatnonzero(keep.sum(axis=1) > self.max_terms)
        if over.size:  # a row with more than max_terms candidates: its max_terms largest
            crowded = key[over]
            top = np.argpartition(-crowded, self.max_terms - 1, axis=1)[:, : self.max_terms]
            best = np.zeros(crowded.shape, dtype=bool)
            np.put_along_axis(best, top, True, axis=1)
            keep[over] &= best
        which, index = np.nonzero(keep)
        values, keys = coefficients[which, index], key[which, index]
        self.pool.append((row[which].astype(np.int32), index.astype(np.uint32), values, keys))
        self.pooled += int(index.size)

    def prune(self, total: int) -> None:
        """Drop every candidate below the ``total``-th largest key (ties stay), part by part: the pool
        is never copied whole, so pruning needs the keys' copy and one part at most beside it."""
        if self.pooled <= total:
            return
        keys = np.concatenate([part[3] for part in self.pool])
        floor = float(np.partition(keys, keys.size - total)[keys.size - total])
        del keys
        self.floor = max(self.floor, floor)
        for k, part in enumerate(self.pool):
            keep = part[3] >= self.floor
            self.pool[k] = tuple(array[keep] for array in part)
        self.pooled = sum(int(part[3].size) for part in self.pool)

    def take(self, total: int | None) -> tuple[NDArray[Any], ...]:
        """The ``total`` largest (every candidate when None); returns ``(row, index, values, key)``."""
        if not self.pool:
            return np.zeros(0, np.int32), np.zeros(0, np.uint32), np.zeros((0, 3), np.float32), np.zeros(0)
        if total is not None:
            self.prune(total)
        row, index, values, key = (np.concatenate(part) for part in zip(*self.pool, strict=True))
        self.pool = []
        if total is not None and key.size > total:
            best = np.argpartition(-key, total - 1)[:total]
            row, index, values, key = row[best], index[best], values[best], key[best]
        self.pooled = 0
        return row, index, values, key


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
    across_pixels: bool | None = None,
    level_weight: float = LEVEL_WEIGHT,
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
    budget, selection, max_terms, coarse, dtype, across_pixels, level_weight
        As ``TransportCompressor``.

    Examples
    --------
    >>> field = np.zeros((1, 2, 3, 3)); field[0, 1, 2] = 1.0
    >>> t = compress_transport(field, [[0, 0], [0, 1], [1, 1]], 2, budget=2)
    >>> t.terms, t.offsets.tolist()
    (4, [0, 0, 4])
    >>> compress_transport(field, [[0, 0], [0, 1], [1, 1]], 2, budget=2, across_pixels=False).offsets.tolist()
    [0, 0, 4]
    """
    shape = tuple(int(v) for v in getattr(field, "shape", np.shape(field)))
    if len(shape) != 4 or shape[3] != 3:
        raise InputError(f"field: expected shape (R, C, N, 3), got {shape}")
    rows, cols = shape[:2]
    compressor = TransportCompressor(
        rows,
        cols,
        texels,
        size,
        budget=budget,
        selection=selection,
        max_terms=max_terms,
        coarse=coarse,
        dtype=dtype,
        across_pixels=across_pixels,
        level_weight=level_weight,
    )
    source = field if hasattr(field, "shape") else np.asarray(field)
    for r, c, h, w in field_blocks(shape, getattr(field, "chunks", None), tile=compressor.tile):
        compressor.add(np.asarray(source[r : r + h, c : c + w]), r, c)  # type: ignore[index]
    return compressor.finish()


def field_blocks(
    shape: tuple[int, ...], chunks: Any = None, *, tile: int = 0
) -> Iterator[tuple[int, int, int, int]]:
    """``(row, col, h, w)`` of the blocks a field of ``shape`` (R, C, N, 3) is read in: its ``chunks`` when
    it has them (each chunk read once), else bands of whole rows of about 64 MB as float64.

    With ``tile`` (``TransportCompressor.tile``), tile by tile: within each aligned ``tile x tile`` square,
    its pieces of those blocks, so that the compressor holds one tile at a time. A chunk larger than a
    tile is then read once per tile it covers.
    """
    rows, cols, n = shape[:3]
    if chunks is not None and len(chunks) >= 2:
        br, bc = int(chunks[0]), int(chunks[1])
    elif tile:
        br, bc = tile, tile
    else:  # about 64 MB of float64 a block
        br, bc = max(1, (64 * 2**20) // max(1, cols * n * 3 * 8)), cols
    squares = (
        [(0, 0, rows, cols)]
        if not tile
        else [
            (r, c, min(tile, rows - r), min(tile, cols - c))
            for r in range(0, rows, tile)
            for c in range(0, cols, tile)
        ]
    )
    for r0, c0, th, tw in squares:
        for r in range((r0 // br) * br, r0 + th, br):
            for c in range((c0 // bc) * bc, c0 + tw, bc):
                top, left = max(r, r0), max(c, c0)
                yield top, left, min(r + br, r0 + th) - top, min(c + bc, c0 + tw) - left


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
