"""A dataset is never silently wrong: checksums, ``verify`` and ``--repair``, and the fuzz of every command.

The dataset is a real scan of the virtual stage (4 x 4 points in 2 x 2 blocks, two exposures, a dark frame
each, a 64 px camera), processed, with its preview: every array a dataset has, on disk.
"""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr
from zarr.codecs import BloscCodec

from dualstage.app.cli import main as cli
from dualstage.instrument.dataset_info import field_state
from dualstage.instrument.dataset_verify import Remedy, verify_dataset
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.processing.errors import InputError

from ..damage_fuzz import KINDS, chunk_files, damage

SMALL = json.dumps({"camera": {"width": 64, "height": 64, "cx": 32.4, "cy": 31.7, "radius": 30.5}})
PLAN = "rows = 4\ncols = 4\nblock = [2, 2]\nexposures = [0.002, 0.02]\ndark_frames = 1\n"
STAGE = ["--scene", "diffuse-sphere", "--seed", "5", "--option", f"overrides={SMALL}"]
COMPARED = ("raw/frames", "raw/dark", "telemetry/command", "field/reflectance", "field/clipped")


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("integrity")
    (root / "plan.toml").write_text(PLAN)
    assert cli.main(["scan", str(root / "plan.toml"), *STAGE, "--out", str(root / "scan")]) == 0
    process_dataset(root / "scan")
    return root / "scan"


@pytest.fixture
def copy(clean: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(clean, tmp_path / "scan"))


def _arrays(path: Path) -> dict[str, np.ndarray]:
    group = zarr.open_group(path, mode="r")
    return {name: np.asarray(group[name][...]) for name in COMPARED}


def test_every_chunk_of_every_array_ends_with_its_checksum_and_a_sound_dataset_verifies(clean, capsys):
    arrays = chunk_files(clean)
    assert {"raw/frames", "raw/dark", "rays/origin", "field/reflectance", "preview/values"} <= arrays.keys()
    for name in arrays:
        codecs = zarr.open_array(clean / name, mode="r").metadata.codecs
        assert type(codecs[-1]).__name__ == "Crc32cCodec", name
    report = verify_dataset(clean)
    assert report.ok and report.chunks == sum(len(files) for files in arrays.values())
    assert report.bytes == sum(f.stat().st_size for files in arrays.values() for f in files)
    assert cli.main(["verify", str(clean)]) == 0
    assert f"{clean}: {report.chunks} chunks" in capsys.readouterr().out


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_of_damage_is_named_with_what_the_chunk_held(copy, kind):
    chunk = copy / "raw" / "frames" / "c" / "1" / "0" / "1" / "0" / "0" / "0"  # exposure 1, block (0, 1)
    damage(chunk, kind, random.Random(3))
    (found,) = verify_dataset(copy).damage
    problem = {
        "truncated": "truncated or overwritten",
        "emptied": "empty (0 bytes)",
        "deleted": "missing (deleted after it was written)",
        "flipped": "checksum mismatch",
    }[kind]
    assert found.file == "raw/frames/c/1/0/1/0/0/0" and found.problem.startswith(problem)
    assert found.affects == "frames of scan pixels rows 0-1, columns 2-3 of exposure 1 (block 0, 1)"
    assert found.remedy is Remedy.RESCAN
    quick = verify_dataset(copy, quick=True)
    assert quick.ok == (kind == "flipped")  # sizes and headers: all but a changed byte


def test_repair_then_resume_and_process_make_the_undamaged_dataset_again(clean, copy, capsys):
    """A flipped byte in a block of frames, a truncated field block, a deleted journal and a half-written
    chunk: repaired, scanned and processed again (only the two field blocks), bit for bit the original."""
    rng = random.Random(1)
    damage(copy / "raw/frames/c/1/1/0/0/0/0", "flipped", rng)  # exposure 1, block (1, 0)
    damage(copy / "field/reflectance/c/1/1/0/0", "truncated", rng)
    (copy / "journal.jsonl").unlink()
    (copy / "raw/frames/c/0/0/1/0/0/0.1234.partial").write_bytes(b"half")
    assert cli.main(["info", str(copy)]) == 1
    out = capsys.readouterr().out
    assert (
        "DAMAGED     journal.jsonl is missing" in out and "resume      after dualstage verify --repair" in out
    )
    assert cli.main(["scan", "--resume", str(copy)]) == 2  # would take every block again
    assert "journal.jsonl is missing" in capsys.readouterr().err

    assert cli.main(["verify", "--repair", str(copy)]) == 0
    out = capsys.readouterr().out
    assert "journal.jsonl was missing: rebuilt from the chunks on disk (7 of 8 blocks" in out
    assert "block (1, 0) of exposure 1: its chunks removed" in out
    assert "field/: 2 block(s) removed and marked not done ((1, 0), (1, 1))" in out
    assert f"next        dualstage scan --resume {copy}" in out
    assert not list(copy.rglob("*.partial")) and field_state(copy) == "interrupted"
    events = [json.loads(line)["event"] for line in (copy / "journal.jsonl").read_text().splitlines()]
    assert events[0] == "journal_rebuilt" and events.count("invalidated") == 0  # rebuilt without them

    assert cli.main(["scan", "--resume", str(copy)]) == 0
    summary = process_dataset(copy)
    assert summary["resumed_blocks"] == 2  # the two field blocks made again, the others kept
    assert verify_dataset(copy).ok
    for name, values in _arrays(clean).items():
        assert np.array_equal(_arrays(copy)[name], values), name


def test_a_damaged_block_is_invalidated_in_the_journal_and_taken_again(clean, copy, capsys):
    damage(copy / "telemetry/l_avg/c/0/1/1/0", "deleted", random.Random(0))
    damage(copy / "raw/dark/c/0/0/0/0/0", "emptied", random.Random(0))
    assert cli.main(["process", str(copy)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "telemetry/l_avg/c/0/1/1/0: missing" in err[0] and "verify --repair" in err[0]
    assert cli.main(["verify", "--repair", str(copy)]) == 0
    *_, block, dark = (json.loads(line) for line in (copy / "journal.jsonl").read_text().splitlines())
    assert block["event"] == "invalidated" and (block["exposure"], block["block"]) == (0, [1, 1])
    assert dark["event"] == "invalidated" and (dark["exposure"], dark["dark"]) == (0, True)
    assert field_state(copy) == "processed"  # made before the damage: kept until process replaces it
    assert cli.main(["info", str(copy)]) == 0
    assert (
        "missing     1 block (exposure, block row, block column): (0, 1, 1); dark frames of exposure 0"
        in (capsys.readouterr().out)
    )
    assert cli.main(["scan", "--resume", str(copy)]) == 0
    process_dataset(copy)
    for name, values in _arrays(clean).items():
        assert np.array_equal(_arrays(copy)[name], values), name


def test_a_truncated_chunk_of_an_array_written_before_checksums_is_refused_not_decoded(copy, capsys):
    """The segmentation fault of a truncated blosc chunk: an old field (blosc, no checksum) is checked
    by its header's length before anything decodes it."""
    old = zarr.open_array(copy / "field/reflectance", mode="r")
    values = np.asarray(old[...])
    group = zarr.open_group(copy / "field", mode="r+")
    del group["reflectance"]
    array = group.create_array(
        "reflectance",
        shape=values.shape,
        chunks=old.chunks,
        dtype=values.dtype,
        compressors=BloscCodec(cname="lz4", clevel=1, shuffle="shuffle"),
    )
    array[...] = values
    damage(copy / "field/reflectance/c/0/1/0/0", "truncated", random.Random(0))
    out = copy.parent / "relit.exr"
    assert cli.main(["render", str(copy), "--env", "builtin:studio", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "field/reflectance/c/0/1/0/0: truncated or overwritten" in err and not out.exists()
    report = verify_dataset(copy)
    assert report.without_checksums == ["field/reflectance"] and len(report.damage) == 1


def test_render_refuses_a_changed_byte_of_the_field_when_it_reads_it(copy):
    damage(copy / "field/reflectance/c/1/0/0/0", "flipped", random.Random(5))
    assert verify_dataset(copy, quick=True).ok  # a changed byte is only found by its checksum
    with pytest.raises(InputError, match=r"field/reflectance/c/1/0/0/0: checksum mismatch"):
        relight_dataset(copy, "builtin:studio")


def test_every_command_on_chunks_damaged_every_way_answers_one_clear_line(clean, tmp_path):
    """The fuzz (tests/damage_fuzz.py) in a subprocess: a segmentation fault would end it early."""
    work = tmp_path / "work"
    work.mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "tests.damage_fuzz", str(clean), str(work), "21"],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(__file__).parents[2],
    )
    cases = [json.loads(line) for line in result.stdout.splitlines()]
    assert result.returncode == 0 and len(cases) == 6 * 2, result.stderr[-2000:]
    assert {case["kind"] for case in cases} == set(KINDS)
    for case in cases:
        what = f"{case['array']} {case['kind']} ({case['file']})"
        results = case["results"]
        for name, answer in results.items():
            assert answer["escaped"] is None and "Traceback" not in answer["stderr"], (what, name, answer)
            if answer["status"] == 2:
                lines = [line for line in answer["stderr"].splitlines() if "error:" in line]
                assert len(lines) == 1 and case["file"] in lines[0], (what, name, answer["stderr"])
        assert results["info"]["status"] == 1 and results["verify"]["status"] == 1, what
        assert case["file"] in results["verify"]["stdout"], what
        group = case["array"].split("/")[0]
        reads_field = case["array"] in ("field/reflectance", "field/texels", "field/solid_angle")
        # render's sharp background (the default) reads the rays and the matte and spots too
        if "render" in results:
            reads = reads_field or group in ("rays", "spots")
            assert results["render"]["status"] == (2 if reads else 0), what
        if group == "preview":
            assert results["render_preview"]["status"] == 2, what
        if group == "rays":
            assert results["truth"]["status"] == 2, what
        if group in ("raw", "telemetry", "rays"):
            assert results["process"]["status"] == 2 and results["verify_after"]["status"] == 1, what
        else:  # process makes the field and preview again, whole
            assert results["process"]["status"] == 0 and results["verify_after"]["status"] == 0, what


def test_a_damaged_metadata_file_of_an_array_is_named_by_verify_and_info(copy, capsys):
    (copy / "field" / "clipped" / "zarr.json").write_text("{not json")
    report = verify_dataset(copy)
    assert not report.ok and report.problems[0].startswith("field/clipped/zarr.json: damaged metadata")
    assert cli.main(["info", str(copy)]) == 1
    assert "DAMAGED     field/clipped/zarr.json: damaged metadata" in capsys.readouterr().out
