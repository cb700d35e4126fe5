"""The dataset store (docs/dataset.md): real Zarr v3 stores on disk, written block by block, crash-safe.

What a skeptic would check: the arrays are laid out as the contract says; data round-trips; the journal lists
a block only after exactly that block's chunk files (found by listing the store, not by asking zarr)
were fsync'ed; a failed write journals nothing and leaves what was written readable; a torn chunk is
replaced whole.
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import zarr

from dualstage.instrument import dataset as dataset_module
from dualstage.instrument import durable
from dualstage.instrument.dataset import TELEMETRY, Dataset, DatasetWriteError, Layout
from dualstage.instrument.dataset_info import dataset_info
from dualstage.instrument.journal import Journal
from dualstage.processing.errors import InputError

H, W = 6, 8
CALIBRATION = {"version": 1, "fisheye": {"width": W, "height": H, "cx": 4.0, "cy": 3.0, "radius": 3.0}}


def layout(**changes):
    values = {
        "exposures": 2,
        "rows": 5,
        "cols": 3,
        "height": H,
        "width": W,
        "block": (2, 2),
        "dark_frames": 2,
        "exposure_times": (0.001, 0.01),
        "dtype": "uint16",
        "bracket": "pass",
    }
    return Layout(**{**values, **changes})


def rays(shape):
    origin = np.random.default_rng(1).normal(size=(*shape, 3))
    direction = np.random.default_rng(2).normal(size=(*shape, 3))
    return origin, direction / np.linalg.norm(direction, axis=-1, keepdims=True)


def create(path, lay=None, **kwargs):
    lay = lay or layout()
    return Dataset.create(
        path,
        lay,
        plan={"name": "test plan", "gain": 1.0},
        instrument={"plugins": {"instrument": {"name": "x"}}},
        calibration=CALIBRATION,
        rays=rays((lay.rows, lay.cols)),
        **kwargs,
    )


def block_data(lay, e, bi, bj, seed=0):
    rb, cb = lay.block_shape(bi, bj)
    rng = np.random.default_rng([seed, e, bi, bj])
    frames = rng.integers(0, 4096, (rb, cb, lay.height, lay.width, 3)).astype(lay.dtype)
    telemetry = {
        name: rng.integers(1, 100, (rb, cb, *tail)).astype(dtype)
        for name, (dtype, tail, _) in TELEMETRY.items()
    }
    return frames, telemetry


def write(dataset, e, bi, bj, seed=0):
    frames, telemetry = block_data(dataset.layout, e, bi, bj, seed)
    dataset.write_block(e, bi, bj, frames, telemetry)
    return frames, telemetry


def files(root):
    """Every file under ``root`` with what changes when it is written: inode (zarr renames), mtime, size."""
    found = {}
    for directory, _, names in os.walk(root):
        for name in names:
            path = Path(directory, name)
            info = path.stat()
            found[path] = (info.st_ino, info.st_mtime_ns, info.st_size)
    return found


# --- Layout -----------------------------------------------------------------------------------------------
def test_layout_blocks_round_up_and_edge_blocks_are_smaller():
    lay = layout(rows=5, cols=3, block=(2, 2))
    assert lay.blocks == (3, 2)
    assert lay.block_slices(2, 1) == (slice(4, 5), slice(2, 3))
    assert lay.block_shape(0, 0) == (2, 2) and lay.block_shape(2, 1) == (1, 1)
    with pytest.raises(ValueError, match="outside"):
        lay.block_slices(3, 0)


def test_layout_round_trips_and_names_bad_fields():
    lay = layout()
    assert Layout.from_dict(json.loads(json.dumps(lay.to_dict()))) == lay
    for changes, field in (
        ({"rows": 0}, "layout.rows"),
        ({"channels": 4}, "layout.channels"),
        ({"block": (2,)}, "layout.block"),
        ({"exposure_times": (0.1,)}, "layout.exposure_times"),
        ({"dtype": "float32"}, "layout.dtype"),
        ({"bracket": "zigzag"}, "layout.bracket"),
        ({"dark_frames": -1}, "layout.dark_frames"),
    ):
        with pytest.raises(ValueError, match=field):
            layout(**changes)
    with pytest.raises(InputError, match=r"scan: layout\.colour: unknown field"):
        Layout.from_dict({**lay.to_dict(), "colour": 1}, source="scan: layout")
    data = lay.to_dict()
    del data["rows"]
    with pytest.raises(InputError, match=r"layout\.rows: missing"):
        Layout.from_dict(data)


# --- creating and opening ---------------------------------------------------------------------------------
def test_create_lays_out_every_array_of_the_contract(tmp_path):
    lay = layout()
    create(tmp_path / "scan", lay)
    group = zarr.open_group(tmp_path / "scan", mode="r")
    e, r, c = lay.exposures, lay.rows, lay.cols
    expected = {
        "raw/frames": ((e, r, c, H, W, 3), "uint16", (1, 2, 2, H, W, 3)),
        "raw/dark": ((e, 2, H, W, 3), "uint16", (1, 1, H, W, 3)),
        "telemetry/command": ((e, r, c, 2), "int32", (1, 2, 2, 2)),
        "telemetry/readback": ((e, r, c, 2), "int32", (1, 2, 2, 2)),
        "telemetry/timestamp": ((e, r, c), "float64", (1, 2, 2)),
        "telemetry/exposure": ((e, r, c), "float32", (1, 2, 2)),
        "telemetry/saturated": ((e, r, c), "float32", (1, 2, 2)),
        "telemetry/l_avg": ((e, r, c, 3), "float32", (1, 2, 2, 3)),
        "telemetry/frame_index": ((e, r, c), "int64", (1, 2, 2)),
        "telemetry/attempts": ((e, r, c), "int16", (1, 2, 2)),
        "rays/origin": ((r, c, 3), "float64", (r, c, 3)),
        "rays/direction": ((r, c, 3), "float64", (r, c, 3)),
    }
    for name, (shape, dtype, chunks) in expected.items():
        array = group[name]
        assert (array.shape, str(array.dtype), array.chunks) == (shape, dtype, chunks), name
    for name in ("raw/frames", "raw/dark"):
        # 16-bit frames: bit-shuffled lz4 (dataset_arrays.FRAMES_16_CODEC)
        (blosc,) = [c for c in group[name].metadata.to_dict()["codecs"] if c["name"] == "blosc"]
        expected_codec = {"cname": "lz4", "shuffle": "bitshuffle", "clevel": 1}
        assert blosc["configuration"].items() >= expected_codec.items(), name
    marker = group.attrs["dualstage"]
    assert marker["format"] == 1 and marker["software_version"] and marker["created"].endswith("+00:00")
    assert group.attrs["layout"] == lay.to_dict()
    assert (tmp_path / "scan" / "journal.jsonl").read_text() == ""


def test_open_round_trips_attributes_and_rays(tmp_path):
    lay = layout(dark_frames=0)
    create(tmp_path / "scan", lay)
    dataset = Dataset.open(tmp_path / "scan")
    assert dataset.layout == lay and dataset.path == tmp_path / "scan"
    assert dataset.plan == {"name": "test plan", "gain": 1.0}
    assert dataset.instrument["plugins"]["instrument"]["name"] == "x"
    assert dataset.calibration == CALIBRATION
    assert dataset.dark is None and not (tmp_path / "scan" / "raw" / "dark").exists()
    origin, direction = dataset.rays()
    expected = rays((lay.rows, lay.cols))
    np.testing.assert_array_equal(origin, expected[0])
    np.testing.assert_array_equal(direction, expected[1])
    assert dataset.frames.shape == (2, 5, 3, H, W, 3) and dataset.telemetry("l_avg").shape == (2, 5, 3, 3)
    with pytest.raises(ValueError, match="no array 'temperature'"):
        dataset.telemetry("temperature")


def test_create_refuses_an_existing_non_empty_path_and_accepts_an_empty_directory(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError) as info:
        create(tmp_path / "full")
    assert info.value.filename == str(tmp_path / "full")
    assert (tmp_path / "full" / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="file"):
        create(tmp_path / "file")
    (tmp_path / "empty").mkdir()
    assert create(tmp_path / "empty").completeness() == 0.0


def test_create_refuses_bad_rays_and_attributes(tmp_path):
    lay = layout()
    with pytest.raises(InputError, match=r"rays.origin: expected shape \(5, 3, 3\)"):
        Dataset.create(tmp_path / "a", lay, plan={}, instrument={}, calibration={}, rays=rays((4, 3)))
    origin, direction = rays((5, 3))
    with pytest.raises(InputError, match=r"rays\.direction: not unit"):
        Dataset.create(
            tmp_path / "b", lay, plan={}, instrument={}, calibration={}, rays=(origin, 2 * direction)
        )
    with pytest.raises(InputError, match="plan: not JSON"):
        Dataset.create(
            tmp_path / "c", lay, plan={"x": object()}, instrument={}, calibration={}, rays=(origin, direction)
        )
    assert not any(tmp_path.iterdir())


def test_open_names_the_path_when_it_is_not_a_dataset(tmp_path):
    with pytest.raises(FileNotFoundError) as info:
        Dataset.open(tmp_path / "missing")
    assert info.value.filename == str(tmp_path / "missing")
    (tmp_path / "plain").mkdir()
    with pytest.raises(InputError, match=r"plain: not a dualstage dataset \(no Zarr v3 group"):
        Dataset.open(tmp_path / "plain")
    zarr.open_group(tmp_path / "other", mode="w")
    with pytest.raises(InputError, match=r"other: not a dualstage dataset .*'dualstage' attribute"):
        Dataset.open(tmp_path / "other")
    create(tmp_path / "future")
    zarr.open_group(tmp_path / "future", mode="r+").attrs["dualstage"] = {"format": 2}
    with pytest.raises(InputError, match="future: dataset format 2 is not one this dualstage reads"):
        Dataset.open(tmp_path / "future")


# --- writing ----------------------------------------------------------------------------------------------
def test_blocks_round_trip_including_edge_blocks_and_unwritten_pixels_read_as_fill(tmp_path):
    dataset = create(tmp_path / "scan")
    full = write(dataset, 1, 0, 1)
    edge = write(dataset, 1, 2, 1)  # a 1 x 1 corner block
    reopened = Dataset.open(tmp_path / "scan")
    np.testing.assert_array_equal(reopened.frames[1, 0:2, 2:3], full[0])
    np.testing.assert_array_equal(reopened.read_block(1, 2, 1), edge[0])
    for name in TELEMETRY:
        np.testing.assert_array_equal(reopened.telemetry(name)[1, 0:2, 2:3], full[1][name])
        np.testing.assert_array_equal(reopened.telemetry(name)[1, 4:5, 2:3], edge[1][name])
    assert np.isnan(reopened.telemetry("timestamp")[0, 0, 0])
    assert reopened.telemetry("attempts")[0, 0, 0] == 0 and reopened.telemetry("frame_index")[0, 0, 0] == -1
    assert not reopened.frames[0].any()


def test_progress_comes_from_the_journal(tmp_path):
    dataset = create(tmp_path / "scan")
    lay = dataset.layout
    assert dataset.all_blocks()[:7] == [
        (0, 0, 0),
        (0, 0, 1),
        (0, 1, 0),
        (0, 1, 1),
        (0, 2, 0),
        (0, 2, 1),
        (1, 0, 0),
    ]
    assert dataset.missing_blocks() == dataset.all_blocks() and dataset.missing_darks() == [0, 1]
    write(dataset, 0, 1, 1)
    dark = np.ones((2, H, W, 3), dtype="uint16")
    dataset.write_dark(1, dark)
    reopened = Dataset.open(tmp_path / "scan")
    assert reopened.done_blocks() == {(0, 1, 1)} and reopened.done_darks() == {1}
    assert (0, 1, 1) not in reopened.missing_blocks() and reopened.missing_darks() == [0]
    assert reopened.completeness() == pytest.approx((2 + 2) / (2 * 5 * 3 + 2 * 2))  # a 2 x 1 edge block
    np.testing.assert_array_equal(reopened.dark[1], dark)
    for e, bi, bj in reopened.missing_blocks():
        write(dataset, e, bi, bj)
    dataset.write_dark(0, dark)
    assert dataset.is_complete() and dataset.completeness() == 1.0
    assert Dataset.open(tmp_path / "scan").is_complete()
    assert [e["event"] for e in dataset.journal.read()].count("block") == len(dataset.all_blocks())
    assert lay.frame_count == 30


def test_point_brackets_list_every_exposure_of_a_block_before_the_next_block(tmp_path):
    dataset = create(tmp_path / "scan", layout(bracket="point"))
    assert dataset.all_blocks()[:4] == [(0, 0, 0), (1, 0, 0), (0, 0, 1), (1, 0, 1)]


def test_bad_arguments_are_refused_naming_the_key_and_nothing_is_written(tmp_path):
    dataset = create(tmp_path / "scan")
    frames, telemetry = block_data(dataset.layout, 0, 0, 0)
    before = files(tmp_path / "scan")

    def t(**changes):  # the telemetry with some keys changed (None: left out)
        merged = {**telemetry, **changes}
        return {k: v for k, v in merged.items() if v is not None}

    cases = [
        ((0, 0, 0, frames[:1], telemetry), r"frames: expected shape \(2, 2, 6, 8, 3\)"),
        ((0, 0, 0, frames.astype("uint8"), telemetry), "frames: expected dtype uint16"),
        ((0, 0, 0, frames, t(readback=None)), "missing key 'readback'"),
        ((0, 0, 0, frames, t(humidity=telemetry["exposure"])), "unknown key 'humidity'"),
        ((0, 0, 0, frames, t(l_avg=telemetry["l_avg"][..., :2])), r"telemetry\['l_avg'\]: expected shape"),
        ((0, 0, 0, frames, t(command=telemetry["command"] + 0.5)), r"telemetry\['command'\]: expected int"),
        ((0, 0, 0, frames, t(attempts=np.full((2, 2), 10**6))), "outside the range of int16"),
        ((2, 0, 0, frames, telemetry), "exposure: 2 is not one of the 2 exposures"),
        ((0, 3, 0, frames, telemetry), r"block \(3, 0\) is outside"),
    ]
    for arguments, message in cases:
        with pytest.raises(ValueError, match=message):
            dataset.write_block(*arguments)
    with pytest.raises(ValueError, match=r"frames: expected shape \(2, 6, 8, 3\)"):
        dataset.write_dark(0, frames[0, :1])
    assert files(tmp_path / "scan") == before and dataset.journal.read() == []
    with pytest.raises(ValueError, match="opened read-only"):
        Dataset.open(tmp_path / "scan").write_block(0, 0, 0, frames, telemetry)


def test_the_fsynced_files_are_exactly_the_chunk_files_written_and_the_journal_comes_last(
    tmp_path, monkeypatch
):
    dataset = create(tmp_path / "scan")
    write(dataset, 0, 0, 0)  # the chunk directories of the first block exist from here on
    log = []
    real_file, real_dir, real_append = durable.fsync_file, durable.fsync_directory, Journal.append
    monkeypatch.setattr(durable, "fsync_file", lambda p, **k: log.append(("file", p)) or real_file(p, **k))
    monkeypatch.setattr(durable, "fsync_directory", lambda p: log.append(("dir", p)) or real_dir(p))
    monkeypatch.setattr(
        Journal, "append", lambda self, *a, **k: log.append(("journal", a[0])) or real_append(self, *a, **k)
    )
    for block in ((0, 0, 0), (1, 2, 1), (0, 1, 0)):  # rewritten, new edge block, new block
        log.clear()
        before = files(tmp_path / "scan")
        write(dataset, *block, seed=1)
        after = files(tmp_path / "scan")
        changed = {p for p in after if before.get(p) != after[p]} - {tmp_path / "scan" / "journal.jsonl"}
        synced = [p for kind, p in log if kind == "file"]
        assert sorted(synced) == sorted(changed), block
        assert len(changed) == 1 + len(TELEMETRY)  # one frames chunk and one per telemetry array
        assert all(p.is_relative_to((tmp_path / "scan").absolute()) for p in synced)
        assert {p.parent for p in synced} <= {p for kind, p in log if kind == "dir"}
        assert log[-1] == ("journal", "block") and [k for k, _ in log].count("journal") == 1


def test_new_chunk_directories_are_synced_up_to_one_already_durable(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")
    synced = []
    real_dir = durable.fsync_directory
    monkeypatch.setattr(durable, "fsync_directory", lambda p: synced.append(p) or real_dir(p))
    write(dataset, 0, 0, 0)
    frames_dir = (tmp_path / "scan" / "raw" / "frames").absolute()
    chunk = frames_dir / dataset.frames.metadata.encode_chunk_key((0, 0, 0, 0, 0, 0))
    chain = [d for d in chunk.parents if d.is_relative_to(frames_dir)]
    assert set(chain) <= set(synced)  # a fresh process trusts no directory it did not sync itself
    synced.clear()
    write(dataset, 0, 0, 0, seed=2)  # the same chunk again: only the directories holding the renamed files
    assert chunk.parent in synced and frames_dir not in synced


def test_a_failed_write_raises_journals_nothing_and_keeps_what_was_written(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")
    kept = write(dataset, 0, 0, 0)
    events = dataset.journal.read()
    put = zarr.storage._local._put

    def full_disk(path, value, exclusive=False):
        if "telemetry" in str(path):
            raise OSError(28, "No space left on device", str(path))
        return put(path, value, exclusive=exclusive)

    monkeypatch.setattr(zarr.storage._local, "_put", full_disk)
    with pytest.raises(
        DatasetWriteError, match=r"scan: block \(0, 1\) of exposure 0: writing telemetry/\w+ failed"
    ):
        write(dataset, 0, 0, 1)
    assert isinstance(DatasetWriteError("x"), OSError)
    monkeypatch.setattr(zarr.storage._local, "_put", put)

    def broken_disk(path, **_):
        raise OSError(5, "Input/output error", str(path))

    monkeypatch.setattr(durable, "fsync_file", broken_disk)
    with pytest.raises(DatasetWriteError, match=r"making it durable failed: .*Input/output error"):
        write(dataset, 1, 0, 0)
    with pytest.raises(DatasetWriteError, match="dark frames of exposure 0: making it durable failed"):
        dataset.write_dark(0, np.zeros((2, H, W, 3), dtype="uint16"))
    assert dataset.journal.read() == events
    reopened = Dataset.open(tmp_path / "scan")
    assert reopened.done_blocks() == {(0, 0, 0)} and reopened.done_darks() == set()
    np.testing.assert_array_equal(reopened.read_block(0, 0, 0), kept[0])


def test_a_journal_that_cannot_be_written_is_a_write_error(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")

    def append(self, event, **fields):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Journal, "append", append)
    with pytest.raises(DatasetWriteError, match="written, but journaling it failed"):
        write(dataset, 0, 0, 0)
    assert Dataset.open(tmp_path / "scan").done_blocks() == set()


def test_a_block_rewritten_on_resume_replaces_a_torn_chunk_whole(tmp_path):
    dataset = create(tmp_path / "scan")
    write(dataset, 0, 1, 0)
    chunk = (
        tmp_path / "scan" / "raw" / "frames" / dataset.frames.metadata.encode_chunk_key((0, 1, 0, 0, 0, 0))
    )
    data = chunk.read_bytes()
    chunk.write_bytes(data[: len(data) // 2])  # a crash tore it (its block was never journaled)
    lines = (tmp_path / "scan" / "journal.jsonl").read_bytes().splitlines(keepends=True)
    (tmp_path / "scan" / "journal.jsonl").write_bytes(b"".join(lines[:-1]) + lines[-1][:20])
    resumed = Dataset.open(tmp_path / "scan", writable=True)
    assert (0, 1, 0) in resumed.missing_blocks()
    frames, _ = write(resumed, 0, 1, 0, seed=7)
    np.testing.assert_array_equal(Dataset.open(tmp_path / "scan").read_block(0, 1, 0), frames)
    assert Dataset.open(tmp_path / "scan").done_blocks() == {(0, 1, 0)}


def test_a_journal_naming_blocks_outside_the_layout_is_refused(tmp_path):
    dataset = create(tmp_path / "scan")
    dataset.journal.append("block", exposure=0, block=[9, 9])
    with pytest.raises(InputError, match=r"journal\.jsonl: a 'block' event names no block of this dataset"):
        Dataset.open(tmp_path / "scan").done_blocks()


def test_chunk_files_follow_zarr_s_own_key_encoding(tmp_path, monkeypatch):
    dataset = create(tmp_path / "scan")
    keys = []
    encode = type(dataset.frames.metadata).encode_chunk_key
    monkeypatch.setattr(
        type(dataset.frames.metadata), "encode_chunk_key", lambda m, c: keys.append(c) or encode(m, c)
    )
    write(dataset, 1, 2, 0)
    assert (1, 2, 0, 0, 0, 0) in keys and (1, 2, 0) in keys and (1, 2, 0, 0) in keys


# --- info -------------------------------------------------------------------------------------------------
def test_info_of_a_partial_dataset(tmp_path):
    dataset = create(tmp_path / "scan")
    dataset.journal.append("start")
    write(dataset, 0, 0, 0)
    dataset.journal.append("pause", reason="galvo: timeout")
    dataset.journal.append("error", message="camera: disconnected")
    info = dataset_info(Dataset.open(tmp_path / "scan"))
    assert json.loads(json.dumps(info)) == info
    assert info["complete"] is False and info["completeness"] == pytest.approx(4 / 34)
    assert info["frames"] == {"done": 4, "total": 34}
    assert (
        info["blocks"]["done"] == 1
        and info["blocks"]["total"] == 12
        and info["blocks"]["missing_count"] == 11
    )
    assert info["blocks"]["missing"][0] == [0, 0, 1] and info["darks"]["missing"] == [0, 1]
    assert info["journal"]["events"] == {"start": 1, "block": 1, "pause": 1, "error": 1}
    assert info["journal"]["pauses"][0]["reason"] == "galvo: timeout"
    assert info["journal"]["errors"][0]["message"] == "camera: disconnected"
    assert info["journal"]["last"]["event"] == "error" and info["journal"]["sessions"] == 1
    assert info["layout"] == dataset.layout.to_dict() and info["plan"]["name"] == "test plan"
    assert info["calibration"]["fisheye"]["radius"] == 3.0 and info["calibration"]["version"] == 1
    assert info["format"] == 1 and info["software_version"] == dataset_module.software_version()
    assert info["raw_bytes_on_disk"] > 0 and info["raw_bytes"] == 34 * H * W * 3 * 2
    assert info["field"] is False and info["resume"] == f"dualstage scan --resume {tmp_path / 'scan'}"


def test_info_of_a_complete_dataset(tmp_path):
    dataset = create(tmp_path / "scan", layout(dark_frames=0))
    for block in dataset.all_blocks():
        write(dataset, *block)
    dataset.journal.append("done")
    field = zarr.open_group(tmp_path / "scan", mode="r+").create_group("field")
    info = dataset_info(dataset)
    assert info["complete"] is True and info["completeness"] == 1.0 and info["resume"] is None
    # `process` writes the field's attributes last: without them it was stopped half way
    assert info["blocks"]["missing"] == [] and info["field"] is False and info["field_state"] == "interrupted"
    field.attrs["units"] = "1/sr"
    assert dataset_info(dataset)["field"] is True and dataset_info(dataset)["field_state"] == "processed"


def test_create_fsyncs_every_file_and_directory_it_made(tmp_path, monkeypatch):
    synced = []
    real_file, real_dir = durable.fsync_file, durable.fsync_directory
    monkeypatch.setattr(durable, "fsync_file", lambda p, **k: synced.append(p) or real_file(p, **k))
    monkeypatch.setattr(durable, "fsync_directory", lambda p: synced.append(p) or real_dir(p))
    create(tmp_path / "new" / "scan")
    made = {Path(d) for d, _, _ in os.walk(tmp_path / "new")} | set(files(tmp_path / "new"))
    assert {Path(p).absolute() for p in synced} >= {p.absolute() for p in made} | {tmp_path.absolute()}
