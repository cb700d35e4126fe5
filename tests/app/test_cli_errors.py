"""Bad input on the command line: one line on stderr naming the file or field, exit 2, nothing on stdout."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualstage.processing.envmap import write_envmap

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def _run(*args):
    return subprocess.run([DUALSTAGE, *map(str, args)], capture_output=True, text=True, check=False)


def _assert_one_line_error(result, *words):
    assert result.returncode == 2, result
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for word in words:
        assert word in lines[0]


@pytest.fixture
def sky(tmp_path):
    path = tmp_path / "sky.exr"
    # Big and varied enough that a half file still holds the header and some chunks: the library then
    # complains on its own streams as well as raising.
    write_envmap(path, np.random.default_rng(0).uniform(0, 2, (128, 256, 3)).astype(np.float32))
    return path


def test_truncated_exr_is_one_line_even_from_the_c_library(tmp_path, sky):
    half = tmp_path / "half.exr"
    data = sky.read_bytes()
    half.write_bytes(data[: len(data) // 2])
    _assert_one_line_error(_run("envmap", "convert", half, tmp_path / "o.exr", "--to", "angular"), "half.exr")


def test_unwritable_output_names_it(tmp_path, sky):
    folder = tmp_path / "out.exr"
    folder.mkdir()
    _assert_one_line_error(_run("envmap", "convert", sky, folder, "--to", "latlong"), "out.exr", "write")
    _assert_one_line_error(
        _run("envmap", "builtin", "white", tmp_path / "missing" / "w.exr", "--size", "8"), "missing"
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("envmap", "builtin", "white", "w.exr", "--size", "100000"), ("--size", "16384")),
        (("envmap", "builtin", "white", "w.exr", "--size", "0"), ("--size",)),
        (("envmap", "convert", "a.exr", "b.exr", "--to", "polar"), ("--to", "polar")),
        (("demo", "--pixels", "abc"), ("--pixels",)),
        (("envmap", "convert", "builtin:white", "b.exr", "--to", "cube", "--from", "angular"), ("lat-long",)),
        (("envmap", "builtin", "sun-sky?angle=-3", "s.exr"), ("angle",)),
    ],
)
def test_usage_errors_are_one_line(tmp_path, args, words):
    _assert_one_line_error(
        subprocess.run([DUALSTAGE, *args], capture_output=True, text=True, check=False, cwd=tmp_path), *words
    )


def test_existing_file_as_demo_folder_is_named_plainly(tmp_path):
    target = tmp_path / "afile"
    target.write_text("x")
    result = _run("demo", "--out", target)
    _assert_one_line_error(result, "afile", "File exists")
    assert "Errno" not in result.stderr


@pytest.mark.parametrize("metadata", ["zarr.json", "raw/frames/zarr.json"])
def test_damaged_metadata_is_named_by_every_command(tmp_path, metadata):
    from ..virtual_datasets import record  # noqa: PLC0415

    dataset, _ = record(tmp_path / "scan", rows=2, cols=2)
    damaged = dataset.path / metadata
    damaged.write_text("{bad")
    for command in (
        ("info", dataset.path),
        ("process", dataset.path),
        ("render", dataset.path, "--env", "builtin:studio", "--out", tmp_path / "r.png"),
    ):
        _assert_one_line_error(_run(*command), f"{damaged}: damaged metadata, not valid JSON", "restore")


def test_a_negative_grid_is_refused_by_its_own_check(tmp_path):
    _assert_one_line_error(
        _run("scan", "--grid", "-5x3", "--out", tmp_path / "x"), "--grid: -5x3: ", "at least 1"
    )


def test_a_folder_the_dataset_cannot_be_made_in_is_named_as_given(tmp_path, monkeypatch, capsys):
    import errno  # noqa: PLC0415
    import tempfile  # noqa: PLC0415

    from dualstage.app.cli import main as cli  # noqa: PLC0415

    def read_only(prefix, dir):
        raise OSError(errno.EROFS, "Read-only file system", str(Path(dir) / f"{prefix}rzl7u2fm"))

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    out = tmp_path / "ro" / "ds"
    assert cli.main(["scan", "--grid", "2x2", "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line == (
        f"dualstage scan: error: {out}: cannot make the dataset there (Read-only file system): "
        "choose another folder"
    )
