"""``dualstage bench ingest``: how fast raw frames reach disk durably, written as the scan engine writes them.

For 8-bit and 12-bit (uint16) RGB frames and two scan sizes it writes every block of a one-exposure scan into
a temporary dataset through the engine's write-behind writer (``WriteBehind``: a block is compressed and
written while the one before is fsync'ed, then journaled, in order), and reports, per run: frames/s and MB/s
(raw, uncompressed bytes) over the whole pass, from the first frame made to the last block journaled (making
the frames overlaps the writing, so it is counted in, not subtracted), and of the median block (making its
frames and handing it over: the steady rate), the seconds spent making frames and waiting in the writer,
the process's CPU time over the pass (every thread; per block too: on a machine of few cores, what bounds it),
the writer's median seconds per block of each step (store: compress and write to the page cache; sync:
fsync; journal), what reached the disk, the same blocks written to an
in-memory Zarr store (compression and Zarr alone, no disk), the machine's plain sequential write speed
measured right after (the same bytes, one fsync and page-cache drop per block, as the dataset writer does),
and peak memory: the RSS high-water mark of the run's process (a fresh one per run) and the ``tracemalloc``
peak of a second pass that rewrites every block (tracing slows allocation, so it is not timed); neither
should grow with the scan size. After each pass it checks that no frame was lost: a fresh ``Dataset.open``
must list every block in its journal, and the frames read back from some blocks must match what was
written, byte for byte. Each run's dataset is deleted when it is done.

The frame source is synthetic and cheap: a few noisy frames made once, each frame a window into them at a
different offset, so that no two frames are alike and compression sees camera-like noise (shot and read
noise over a fisheye image circle of dim bounce light, black outside), never repeats."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numcodecs.blosc
import numpy as np
import zarr
from numpy.typing import NDArray
from tqdm import tqdm
from zarr.storage import MemoryStore

from dualstage.instrument.dataset import TELEMETRY, Dataset, Layout
from dualstage.instrument.dataset_arrays import WRITE_ALL, frame_codecs
from dualstage.instrument.dataset_info import disk_bytes
from dualstage.instrument.dataset_layout import DEFAULT_BLOCK
from dualstage.instrument.dataset_write_behind import WRITE_DEPTH, WriteBehind

from .bench_camera_ingest import camera_ingest_run
from .instrument_options import option_pairs

#: The issues' target: 384 x 384 RGB frames, 8-bit and (issue 22) 12-bit, durably, with none lost.
TARGET_FPS = 1000
MB = 1e6


class SyntheticFrames:
    """Camera-like frames, shape (H, W, 3), frame ``i`` a view into a pool made once (no per-frame cost).

    The pool holds two noisy exposures of the same scene back to back; frame ``i`` starts at a different
    whole-row offset, so consecutive frames are distinct images of the same statistics.
    """

    def __init__(self, height: int, width: int, dtype: str, *, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        rows, cols = np.mgrid[0:height, 0:width]
        radius = np.hypot(rows + 0.5 - height / 2, cols + 0.5 - width / 2) / (0.48 * min(height, width))
        spot = np.exp(-((rows - 0.3 * height) ** 2 + (cols - 0.65 * width) ** 2) / (0.02 * height * width))
        # DN: black level, dim bounce light inside the image circle, a brighter lobe; gain in DN per electron.
        black, light, lobe, gain, read_noise, top = (
            (4.0, 22.0, 60.0, 0.25, 1.2, 255) if dtype == "uint8" else (64.0, 350.0, 1600.0, 1.0, 3.0, 4095)
        )
        signal = np.where(radius < 1.0, light * (1.0 - 0.5 * radius**2) + lobe * spot, 0.0)
        signal = np.repeat(signal[..., None], 3, axis=2) * np.array([1.0, 0.9, 0.7])
        pool = [
            black + gain * rng.poisson(signal / gain) + rng.normal(0.0, read_noise, signal.shape)
            for _ in range(2)
        ]
        self.shape = (height, width, 3)
        self.size = height * width * 3
        self._row = width * 3
        self._pool = np.clip(np.round(np.concatenate([p.ravel() for p in pool])), 0, top).astype(dtype)

    def frame(self, index: int) -> NDArray[Any]:
        rows = self.size // self._row
        start = (index * 7919 % rows) * self._row  # a prime stride in rows: every frame a different window
        return self._pool[start : start + self.size].reshape(self.shape)

    def fill(self, out: NDArray[Any], first: int) -> None:
        """Fill ``out`` (rb, cb, H, W, 3) with frames ``first``, ``first + 1``, ... in row-major order."""
        for k, (i, j) in enumerate(np.ndindex(*out.shape[:2])):
            out[i, j] = self.frame(first + k)


def _telemetry(layout: Layout, e: int, bi: int, bj: int, first: int) -> dict[str, NDArray[Any]]:
    rows, cols = layout.block_slices(bi, bj)
    shape = (rows.stop - rows.start, cols.stop - cols.start)
    index = first + np.arange(shape[0] * shape[1]).reshape(shape)
    grid = np.stack(
        np.meshgrid(np.arange(rows.start, rows.stop), np.arange(cols.start, cols.stop), indexing="ij"), -1
    )
    values: dict[str, NDArray[Any]] = {
        "command": grid * 100,
        "readback": grid * 100 + 1,
        "timestamp": index * 1e-3,
        "exposure": np.full(shape, layout.exposure_times[e]),
        "saturated": np.zeros(shape),
        "l_avg": np.ones((*shape, 3)),
        "frame_index": index,
        "attempts": np.ones(shape),
        "session": np.zeros(shape),
    }
    return {name: values[name].astype(TELEMETRY[name][0]) for name in TELEMETRY}


def _digest(frames: NDArray[Any]) -> str:
    return hashlib.blake2b(np.ascontiguousarray(frames).data, digest_size=16).hexdigest()


def _plain_write(directory: Path, chunk_bytes: list[int]) -> float:
    """MB/s of writing ``chunk_bytes`` to one plain file, fsync and page-cache drop after each piece."""
    data = os.urandom(max(chunk_bytes))
    view = memoryview(data)
    path = directory / "plain.bin"
    started = time.perf_counter()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        offset = 0
        for size in chunk_bytes:
            piece = view[:size]
            while piece:
                piece = piece[os.write(fd, piece) :]
            os.fsync(fd)
            os.posix_fadvise(fd, offset, size, os.POSIX_FADV_DONTNEED)
            offset += size
    finally:
        os.close(fd)
    seconds = time.perf_counter() - started
    path.unlink()
    return sum(chunk_bytes) / seconds / MB


def _memory_store_fps(layout: Layout, source: SyntheticFrames, blocks: int) -> float:
    """Frames/s of the same full blocks written to an in-memory Zarr array: compression and Zarr, no disk."""
    br, bc = layout.block
    array = zarr.open_group(MemoryStore(), mode="w").create_array(
        "frames",
        shape=(br, bc, *source.shape),
        chunks=(br, bc, *source.shape),
        dtype=layout.dtype,
        compressors=frame_codecs(layout.dtype),
        config=WRITE_ALL,
    )
    block = np.empty((br, bc, *source.shape), dtype=layout.dtype)
    seconds = 0.0
    for k in range(blocks):  # one chunk, replaced each time: memory stays that of one block
        source.fill(block, k * br * bc)
        started = time.perf_counter()
        array[...] = block
        seconds += time.perf_counter() - started
    return blocks * br * bc / seconds


def _rss_high_water_mb() -> float:
    scale = 1 if sys.platform == "darwin" else 1024  # bytes on macOS, KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / MB


@dataclass
class _Pass:
    """What one pass over every block measured, in seconds."""

    cycles: list[float]  # per block: making its frames and handing it over (waiting for room included)
    source_s: float  # making frames, all blocks
    wall_s: float  # the whole pass, from the first frame made to the last block journaled
    waited_s: float  # in the writer: handing blocks over and the final flush
    cpu_s: float  # CPU time of the process over the pass, every thread (Blosc's, the writer's) included
    steps_s: tuple[float, float, float]  # the writer's median store, make-durable and journal step
    digests: dict[tuple[int, int, int], str]  # of the frames of the blocks checked


def _write_all(
    dataset: Dataset, source: SyntheticFrames, *, label: str, checked: set[tuple[int, int, int]]
) -> _Pass:
    """Write every block of ``dataset`` from ``source`` as the scan engine does, through ``WriteBehind``.

    The writer holds the frames of the blocks in flight, so they cycle through ``WRITE_DEPTH + 1`` buffers:
    when ``submit`` returns, at most ``WRITE_DEPTH`` blocks are in flight, the one handed over included,
    so the buffer used ``WRITE_DEPTH + 1`` blocks ago is free again."""
    layout = dataset.layout
    ring = [np.empty((*layout.block, *source.shape), dtype=layout.dtype) for _ in range(WRITE_DEPTH + 1)]
    digests: dict[tuple[int, int, int], str] = {}
    cycles: list[float] = []
    source_s = waited_s = 0.0
    first = 0
    writer = WriteBehind(dataset, depth=WRITE_DEPTH)
    cpu_began = _cpu_seconds()
    began = time.perf_counter()
    try:
        for k, (e, bi, bj) in enumerate(
            tqdm(dataset.all_blocks(), desc=label, unit="block", file=sys.stderr)
        ):
            started = time.perf_counter()
            rb, cb = layout.block_shape(bi, bj)
            frames = ring[k % len(ring)]
            if (rb, cb) != layout.block:
                frames = np.empty((rb, cb, *source.shape), dtype=layout.dtype)
            source.fill(frames, first)
            telemetry = _telemetry(layout, e, bi, bj, first)
            if (e, bi, bj) in checked:
                digests[e, bi, bj] = _digest(frames)
            made = time.perf_counter()
            writer.submit(dataset.stage_block(e, bi, bj, frames, telemetry))
            done = time.perf_counter()
            cycles.append(done - started)
            source_s += made - started
            waited_s += done - made
            first += rb * cb
        flushed = time.perf_counter()
        writer.flush()
        waited_s += time.perf_counter() - flushed
        wall_s = time.perf_counter() - began
        cpu_s = _cpu_seconds() - cpu_began
    finally:
        writer.close()
    return _Pass(cycles, source_s, wall_s, waited_s, cpu_s, writer.median_seconds(), digests)


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def ingest_run(
    directory: Path, *, size: int, dtype: str, frame: int, block: tuple[int, int], seed: int = 0
) -> dict[str, Any]:
    """Write a ``size`` x ``size``-point scan of ``frame`` x ``frame`` RGB frames; the figures of one run.

    The scan is written twice: timed, then again under ``tracemalloc`` (which slows allocation down), every
    block replacing its chunks as a resumed scan's would. Both must leave every block journaled and intact.
    """
    layout = Layout(
        exposures=1,
        rows=size,
        cols=size,
        height=frame,
        width=frame,
        block=block,
        exposure_times=(0.01,),
        dtype=dtype,
    )
    source = SyntheticFrames(frame, frame, dtype, seed=seed)
    path = Path(tempfile.mkdtemp(prefix="ingest-", dir=directory)) / "scan.zarr"
    origin = np.zeros((size, size, 3))
    direction = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (size, size, 3))
    dataset = Dataset.create(path, layout, plan={}, instrument={}, calibration={}, rays=(origin, direction))
    blocks = dataset.all_blocks()
    checked = {blocks[0], blocks[len(blocks) // 2], blocks[-1]}
    label = f"{dtype} {size}x{size}"
    try:
        timed = _write_all(dataset, source, label=label, checked=checked)
        digests = timed.digests
        rss = _rss_high_water_mb()
        on_disk = disk_bytes(path / "raw")
        key = dataset.frames.metadata.encode_chunk_key
        chunk_sizes = [
            (path / "raw/frames" / key((e, bi, bj, 0, 0, 0))).stat().st_size for e, bi, bj in blocks
        ]
        lost = mismatched = 0
        for traced in (False, True):
            if traced:
                tracemalloc.start()
                digests = _write_all(dataset, source, label=f"{label} traced", checked=checked).digests
                traced_peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
            reopened = Dataset.open(path)
            bad = [b for b, d in digests.items() if _digest(reopened.read_block(*b)) != d]
            lost += reopened.frames_total() - reopened.frames_done()
            lost += sum(math.prod(layout.block_shape(bi, bj)) for _, bi, bj in bad)
            mismatched += len(bad)
    finally:
        if tracemalloc.is_tracing():
            tracemalloc.stop()
        shutil.rmtree(path.parent, ignore_errors=True)
    plain = _plain_write(directory, chunk_sizes)
    in_memory = _memory_store_fps(layout, source, min(len(blocks), 8))
    count = layout.frame_count
    raw = count * layout.frame_nbytes
    write_s = timed.wall_s
    full_blocks = [
        t for t, (_, bi, bj) in zip(timed.cycles, blocks, strict=True) if layout.block_shape(bi, bj) == block
    ]
    store_s, durable_s, journal_s = timed.steps_s
    return {
        "dtype": dtype,
        "bits": 8 if dtype == "uint8" else 12,
        "grid": [size, size],
        "frames": count,
        "blocks": len(blocks),
        "write_seconds": round(write_s, 3),
        "source_seconds": round(timed.source_s, 3),
        "waited_seconds": round(timed.waited_s, 3),
        "cpu_seconds": round(timed.cpu_s, 3),
        "cpu_ms_per_block": round(timed.cpu_s / len(blocks) * 1e3, 1),
        "frames_per_second": round(count / write_s, 1),
        "frames_per_second_median_block": round(
            math.prod(block) / statistics.median(full_blocks or timed.cycles), 1
        ),
        "median_store_ms": round(store_s * 1e3, 1),
        "median_sync_ms": round(durable_s * 1e3, 1),
        "median_journal_ms": round(journal_s * 1e3, 1),
        "raw_MB_per_second": round(raw / write_s / MB, 1),
        "disk_MB_per_second": round(on_disk / write_s / MB, 1),
        "compression_ratio": round(raw / on_disk, 3),
        "memory_store_frames_per_second": round(in_memory, 1),
        "plain_write_MB_per_second": round(plain, 1),
        "plain_write_frames_per_second": round(plain * MB / (on_disk / count), 1),
        "tracemalloc_peak_MB": round(traced_peak / MB, 1),
        "rss_high_water_MB": round(rss, 1),
        "frames_lost": int(lost),
        "blocks_verified": 2 * len(digests),
        "checksum_mismatches": mismatched,
    }


def _isolated(directory: Path, **options: Any) -> dict[str, Any]:
    """``ingest_run`` in a fresh Python process, so that its RSS high-water mark is its own."""
    code = (
        "import json, sys; from pathlib import Path; from dualstage.app.cli.bench_ingest import ingest_run; "
        "o = json.loads(sys.argv[2]); o['block'] = tuple(o['block']); "
        "print(json.dumps(ingest_run(Path(sys.argv[1]), **o)))"
    )
    child = subprocess.run(
        [sys.executable, "-c", code, str(directory), json.dumps(options)],
        stdout=subprocess.PIPE,
        text=True,
        check=False,
    )
    if child.returncode != 0:
        raise RuntimeError(f"bench ingest: the run {options} failed (exit status {child.returncode})")
    result: dict[str, Any] = json.loads(child.stdout.strip().splitlines()[-1])
    return result


def add_parser(names: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``ingest`` to the ``bench`` benchmarks."""
    parser = names.add_parser(
        "ingest",
        help="frames per second written durably into a dataset",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--sizes", default="32,64", help="scan points a side, comma-separated (default 32,64)"
    )
    parser.add_argument(
        "--frame", type=int, default=384, help="frame height and width in pixels (default 384)"
    )
    parser.add_argument("--block", help="scan pixels per block, ROWSxCOLS (default: the dataset default)")
    parser.add_argument(
        "--dir",
        type=Path,
        default=None,
        help="where to write (default: the temporary directory); the disk measured",
    )
    parser.add_argument(
        "--quick", action="store_true", help="a tiny run that only checks the benchmark works"
    )
    parser.add_argument(
        "--camera",
        metavar="PLUGIN",
        help="grab the frames from this camera plugin instead (e.g. basler-camera, with PYLON_CAMEMU=2 "
        "for pylon's emulator): frames/s of the grabs and writes, and dropped_frames",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the --camera plugin (repeatable), e.g. pixel_format=Mono12",
    )
    parser.add_argument(
        "--frames", type=int, default=512, help="with --camera: frames to grab (default 512; --quick 32)"
    )
    parser.set_defaults(func=run_ingest)


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--sizes: expected comma-separated integers, got {text!r}") from None
    if not sizes or any(not 1 <= s <= 1024 for s in sizes):
        raise ValueError(f"--sizes: expected scan sizes from 1 to 1024, got {text!r}")
    return sizes


def _block(text: str | None) -> tuple[int, int]:
    if text is None:
        return DEFAULT_BLOCK
    try:
        rows, cols = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--block: expected ROWSxCOLS such as 8x8, got {text!r}") from None
    if rows < 1 or cols < 1:
        raise ValueError(f"--block: expected positive sizes, got {text!r}")
    return rows, cols


def run_ingest(args: argparse.Namespace) -> int:
    """Run every (depth, size) combination and print the JSON summary; exit status 1 if a frame was lost."""
    if args.camera is not None:
        return _run_camera(args)
    if args.option:
        raise ValueError("--option: give --camera too (the options are the camera plugin's)")
    sizes, frame, block = _sizes(args.sizes), args.frame, _block(args.block)
    if args.quick:
        sizes, frame, block = [4, 6], 48, (4, 4)
    if not 8 <= frame <= 4096:
        raise ValueError(f"--frame must be between 8 and 4096 pixels, got {frame}")
    directory = Path(args.dir) if args.dir is not None else Path(tempfile.gettempdir())
    if not directory.is_dir():
        raise ValueError(f"--dir: {directory} is not a directory")
    work = Path(tempfile.mkdtemp(prefix="dualstage-bench-ingest-", dir=directory))
    try:
        runs = [
            _isolated(work, size=size, dtype=dtype, frame=frame, block=block)
            for dtype in ("uint8", "uint16")
            for size in sizes
        ]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    eight_bit = [r for r in runs if r["dtype"] == "uint8"]
    twelve_bit = [r for r in runs if r["dtype"] == "uint16"]
    lost = sum(r["frames_lost"] for r in runs)
    result = {
        "benchmark": "ingest",
        "frame_shape": [frame, frame, 3],
        "block": list(block),
        "codec": (
            "8-bit frames raw; 12-bit frames blosc lz4, bitshuffle, level 1, 256 KiB blocks; telemetry "
            f"the same with byte shuffle; {numcodecs.blosc.get_nthreads()} Blosc threads"
        ),
        "durability": "per block: every chunk file and its directories fsync'ed, then one journal line",
        "writer": f"write-behind, {WRITE_DEPTH} blocks in flight: the next stored while the last is fsync'ed",
        "directory": str(directory),
        "cpu_count": os.cpu_count(),
        "runs": runs,
        "frames_lost": lost,
        "target_frames_per_second_8bit": TARGET_FPS,
        "meets_target_8bit": lost == 0 and all(r["frames_per_second"] >= TARGET_FPS for r in eight_bit),
        "meets_target_12bit": lost == 0 and all(r["frames_per_second"] >= TARGET_FPS for r in twelve_bit),
    }
    print(json.dumps(result))
    return 1 if lost else 0


def _run_camera(args: argparse.Namespace) -> int:
    """``--camera``: one run of ``bench_camera_ingest``; exit status 1 if a frame was lost."""
    frames = 32 if args.quick else int(args.frames)
    if not 1 <= frames <= 1_000_000:
        raise ValueError(f"--frames must be between 1 and 1000000, got {frames}")
    block = (4, 4) if args.quick and args.block is None else _block(args.block)
    directory = Path(args.dir) if args.dir is not None else Path(tempfile.gettempdir())
    if not directory.is_dir():
        raise ValueError(f"--dir: {directory} is not a directory")
    options = dict(option_pairs(args))  # as scan --option reads them
    work = Path(tempfile.mkdtemp(prefix="dualstage-bench-ingest-", dir=directory))
    try:
        run = camera_ingest_run(args.camera, options, frames=frames, block=block, directory=work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result = {
        "benchmark": "ingest",
        "source": "camera",
        "block": list(block),
        "durability": "per block: every chunk file and its directories fsync'ed, then one journal line",
        "directory": str(directory),
        "cpu_count": os.cpu_count(),
        **run,
    }
    print(json.dumps(result))
    return 1 if run["frames_lost"] else 0
