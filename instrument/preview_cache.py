"""The preview cache: a dataset's ``preview/`` group, the compressed transport the real-time preview sums.

``write_preview`` (registered in ``process_dataset.PREVIEW_WRITERS``, so ``dualstage process`` runs it
after the field) reads ``field/reflectance`` once, chunk by chunk, into
``processing.preview_compress.TransportCompressor``; on the same pass it relights each chunk exactly under
the self-check's lightings, and compares the compressed transport's relight with that. ``load_preview``
gives the renderer what it needs, and refuses, naming the dataset, a cache that is missing, half
written, of another version, or older than the field. docs/preview.md describes the group.
"""

from __future__ import annotations

import itertools
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zarr
from numpy.typing import NDArray

from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.haar import haar_size
from dualstage.processing.preview_compress import LEVEL_WEIGHT, Prepared, TransportCompressor, field_blocks
from dualstage.processing.preview_quality import quality
from dualstage.processing.preview_transport import PreviewTransport, relight_transport
from dualstage.processing.relight import relight_with_lighting

from .dataset import Dataset, software_version
from .dataset_arrays import WRITE_ALL, checksummed
from .dataset_verify import reading, refuse_damaged
from .environment import EnvironmentMap
from .field_kernel import field_array
from .field_meta import field_fingerprint
from .relight_dataset import field_fisheye

#: The ``preview/`` layout this version writes and reads.
PREVIEW_VERSION = 3  # 2: rows over the scan's pixel domain too (``pixel_size``); 3: the support bits
#: Terms a frame sums when the budget is left to ``write_preview``: a 200 x 200 scan at 300 terms a pixel,
#: where the benchmark's glossy ball is within 1 % relative L2 of exact under the sun and sky and a
#: 2-degree light (0.85 % and 0.89 % worst; 160 a pixel: 1.5 % and 1.6 %). The gather sums them in
#: 38-52 ms on llvmpipe on 2 cores (docs/preview.md).
FRAME_TERMS = 12_000_000
#: Bounds on the average terms a pixel gets from ``FRAME_TERMS``: below 64 a glossy highlight loses
#: more than a fifth of its energy; above 2048 the error is at float16's level (docs/preview.md).
BUDGET_RANGE = (64.0, 2048.0)
#: The self-check's lightings besides a white environment: a sky with a sun, all frequencies.
CHECK_ENVIRONMENT = "builtin:sun-sky"
CHECK_SIZE = 128


class PreviewCache(NamedTuple):
    """What the renderer needs: the transport, each texel's fisheye ``(row, col)`` ``(N, 2)`` and
    steradians ``(N,)``, and the fisheye they are in (to rebuild each texel's direction)."""

    transport: PreviewTransport
    texels: NDArray[np.int32]
    solid_angle: NDArray[np.float64]
    fisheye: FisheyeCalibration


def default_budget(pixels: int) -> float:
    """Average terms a pixel: ``FRAME_TERMS`` shared by ``pixels``, within ``BUDGET_RANGE``."""
    low, high = BUDGET_RANGE
    return float(min(high, max(low, FRAME_TERMS / max(1, pixels))))


def write_preview(
    dataset: Dataset,
    *,
    budget: float | None = None,
    selection: str = "global",
    dtype: str = "float32",
    across_pixels: bool | None = None,
    level_weight: float = LEVEL_WEIGHT,
) -> None:
    """Compress ``dataset``'s field into its ``preview/`` group (replacing any), with its self-check.

    ``budget`` is the average terms a pixel (default ``default_budget``); ``selection``, ``dtype``,
    ``across_pixels`` and ``level_weight`` are those of ``processing.preview_compress``. The group's
    attributes record the scheme, the figures of the self-check (``preview_quality.quality`` of the
    compressed relight against the exact one under a white environment and ``CHECK_ENVIRONMENT``), the
    seconds it took and the bytes stored.
    """
    started = time.perf_counter()
    store = os.fspath(dataset.path)
    fingerprint = field_fingerprint(dataset)
    calib = field_fisheye(dataset)
    field = field_array(store, "reflectance")
    texels = np.asarray(field_array(store, "texels")[:], dtype=np.int32)
    omega = np.asarray(field_array(store, "solid_angle")[:], dtype=np.float64)
    rows, cols, n, _ = (int(v) for v in field.shape)
    size = haar_size(calib.height, calib.width)
    chosen = default_budget(rows * cols) if budget is None else float(budget)
    compressor = TransportCompressor(
        rows,
        cols,
        texels,
        size,
        budget=chosen,
        selection=selection,
        dtype=dtype,
        across_pixels=across_pixels,
        level_weight=level_weight,
    )
    env = EnvironmentMap.load(CHECK_ENVIRONMENT, size=CHECK_SIZE)
    checks = {
        "white": np.repeat(omega[:, None], 3, axis=1),
        CHECK_ENVIRONMENT: env.fisheye_radiance(calib)[texels[:, 0], texels[:, 1]] * omega[:, None],
    }
    exact = {name: np.zeros((rows, cols, 3)) for name in checks}

    def prepared(r: int, c: int, h: int, w: int) -> tuple[Prepared, dict[str, NDArray[np.float64]]]:
        # One chunk, decompressed and converted once (float16 to float32 is exact); its per-pixel work
        # and its exact relights change nothing shared, so they run ahead on the reader thread.
        block = np.asarray(field[r : r + h, c : c + w], dtype=np.float32)
        flat = block.reshape(h * w, n, 3)
        relit = {
            name: relight_with_lighting(flat, lighting).reshape(h, w, 3) for name, lighting in checks.items()
        }
        return compressor.prepare(block, r, c), relit

    # The next chunk is read and prepared (compiled, GIL-free transforms) while this one is absorbed
    # into the selections: the two cores share the work. At most two chunks are in memory.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="preview-reader") as reader:
        blocks = iter(field_blocks(field.shape, field.chunks, tile=compressor.tile))
        ahead = [reader.submit(prepared, *first) for first in itertools.islice(blocks, 1)]
        while ahead:
            done, relit = ahead.pop().result()
            following = next(blocks, None)
            if following is not None:
                ahead.append(reader.submit(prepared, *following))
            compressor.absorb(done)
            for name, image in relit.items():
                exact[name][done.row : done.row + done.height, done.col : done.col + done.width] = image
    transport = compressor.finish()
    compressed = time.perf_counter() - started
    figures = {
        name: _figures(relight_transport(transport, lighting, texels), exact[name])
        for name, lighting in checks.items()
    }
    counts = np.diff(transport.offsets)
    attrs = {
        "version": PREVIEW_VERSION,
        "scheme": {
            "basis": (
                "haar2 (orthonormal, Mallat layout) over the S x S fisheye domain"
                + (" times haar2 over the Q x Q pixel domain" if transport.pixel_size else "")
                + "; lighting exact"
            ),
            "selection": selection,
            "level_weight": compressor.level_weight,
            "budget": chosen,
            "max_terms": compressor.max_terms,
            "coarse": compressor.coarse,
            "kept_energy": compressor.kept_energy,
        },
        "size": size,
        "pixel_size": transport.pixel_size,
        "nonnegative": transport.nonnegative,
        "rows": rows,
        "cols": cols,
        "terms": transport.terms,
        "terms_per_pixel": float(transport.terms / (rows * cols)),
        "terms_per_row": {"mean": float(counts.mean()), "max": int(counts.max(initial=0))},
        "dtype": str(transport.values.dtype),
        "bytes": transport.nbytes,
        "field_fingerprint": fingerprint,
        "fisheye": calib.to_dict(),
        "self_check": figures,
        "seconds": {"compress": round(compressed, 3), "total": None},
        "software_version": software_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    _write_group(dataset, transport, texels=texels, omega=omega, attrs=attrs, started=started)


def _figures(approx: NDArray[np.float64], exact: NDArray[np.float64]) -> dict[str, float] | None:
    """The quality figures; None for a black exact image (nothing to compare)."""
    if not exact.sum(axis=-1).max(initial=0.0) > 0:
        return None
    return quality(approx, exact)


def _write_group(
    dataset: Dataset,
    transport: PreviewTransport,
    *,
    texels: NDArray[np.int32],
    omega: NDArray[np.float64],
    attrs: dict[str, Any],
    started: float,
) -> None:
    # The attributes go last: a group without them (an interrupted write) is refused by load_preview.
    root = zarr.open_group(os.fspath(dataset.path), mode="r+")
    if "preview" in root:
        del root["preview"]
    group = root.create_group("preview")
    compressors = checksummed(zarr.codecs.BloscCodec(cname="lz4", clevel=1, shuffle="shuffle"))
    assert transport.support is not None  # TransportCompressor always keeps it
    for name, data in (
        ("offsets", transport.offsets),
        ("index", transport.index),
        ("values", transport.values),
        ("support", transport.support),
        ("texels", texels),
        ("solid_angle", omega),
    ):
        # at most 2^20 rows and about 2^22 elements a chunk (the support: 8192 pixels of 512 words)
        per_row = int(np.prod(data.shape[1:], dtype=np.int64))
        chunks = (min(max(1, data.shape[0]), 2**20, max(1, 2**22 // max(1, per_row))), *data.shape[1:])
        array = group.create_array(
            name, shape=data.shape, chunks=chunks, dtype=data.dtype, compressors=compressors, config=WRITE_ALL
        )
        if data.size:
            array[...] = data
    attrs["seconds"]["total"] = round(time.perf_counter() - started, 3)
    group.attrs.update(attrs)


def preview_attributes(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``preview/`` group's attributes (scheme, self-check, seconds, bytes) after ``load_preview``'s
    checks of presence, version and freshness."""
    dataset = Dataset.open(Path(path))
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    again = f"run `dualstage process {dataset.path}` to build it again"
    group = root.get("preview")
    if not isinstance(group, zarr.Group):
        raise InputError(f"{dataset.path}: has no preview cache; run `dualstage process {dataset.path}`")
    attrs = dict(group.attrs.asdict())
    if "version" not in attrs:
        raise InputError(f"{dataset.path}: the preview cache is incomplete (its writing stopped); {again}")
    if attrs["version"] != PREVIEW_VERSION:
        raise InputError(
            f"{dataset.path}: the preview cache has version {attrs['version']!r}, this dualstage reads "
            f"version {PREVIEW_VERSION}; {again}"
        )
    if attrs.get("field_fingerprint") != field_fingerprint(dataset):
        raise InputError(
            f"{dataset.path}: the preview cache is stale: the field was processed again after it was "
            f"written; {again}"
        )
    return attrs


def load_preview(path: str | os.PathLike[str]) -> PreviewCache:
    """The dataset's preview: ``(transport, texels, solid_angle, fisheye)`` (``PreviewCache``).

    Raises
    ------
    InputError
        Naming the dataset: no preview cache, an incomplete one, another version, or a stale one (the
        field was processed after it); each says to run ``dualstage process``.
    """
    attrs = preview_attributes(path)
    refuse_damaged(Path(path), ("preview/",), quick=True)
    group = zarr.open_group(os.fspath(path), mode="r")["preview"]

    def read(name: str) -> NDArray[Any]:
        array = group.get(name) if isinstance(group, zarr.Group) else None
        if not isinstance(array, zarr.Array):
            raise InputError(f"{path}: the preview cache has no {name} array; run `dualstage process {path}`")
        with reading(Path(path), ("preview/",)):
            return np.asarray(array[...])

    transport = PreviewTransport(
        int(attrs["rows"]),
        int(attrs["cols"]),
        int(attrs["size"]),
        read("offsets"),
        read("index"),
        read("values"),
        pixel_size=int(attrs.get("pixel_size", 0)),
        support=read("support").astype(np.uint32, copy=False),
        nonnegative=bool(attrs["nonnegative"]),
    )
    fisheye = FisheyeCalibration.from_dict(attrs["fisheye"], source=f"{path}: preview fisheye")
    return PreviewCache(transport, read("texels"), read("solid_angle"), fisheye)
