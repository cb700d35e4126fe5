"""``dualstage render --method preview``: a GPU preview frame, headless (EGL), written as the exact one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualstage.app.cli.main import main
from dualstage.app.preview.gl_context import GlUnavailableError, release_standalone, standalone_context
from dualstage.processing.envmap import read_envmap

from ..virtual_datasets import record

DUALSTAGE = Path(sys.executable).with_name("dualstage")


@pytest.fixture(scope="module")
def egl() -> None:
    try:
        release_standalone(standalone_context())
    except GlUnavailableError as exc:
        pytest.skip(str(exc))


def _run(*argv: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([DUALSTAGE, *map(str, argv)], capture_output=True, text=True, check=False)


def test_preview_frame_is_written_like_the_exact_one(egl, tmp_path) -> None:
    dataset, _ = record(tmp_path / "scan", rows=2, cols=3, camera={"noise": False})
    assert _run("process", dataset.path).returncode == 0
    env = ("--env", "builtin:studio", "--rotate=-30,10", "--exposure=-1")
    exact, preview = tmp_path / "exact.exr", tmp_path / "preview.exr"
    assert _run("render", dataset.path, *env, "--out", exact).returncode == 0
    result = _run("render", dataset.path, *env, "--method", "preview", "--out", preview)
    assert result.returncode == 0, result.stderr
    assert f"{preview}: 3 x 2 relit (preview) under builtin:studio" in result.stdout
    a, b = read_envmap(preview), read_envmap(exact)
    assert a.shape == b.shape == (2, 3, 3)
    # the compressed transport's truncation and the GPU's sampling (tests/app/test_gl_preview.py): close
    assert np.linalg.norm(a - b) / np.linalg.norm(b) < 0.05


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("dualstage render: error: "), err
    return err[-1]


def test_an_unprocessed_dataset_says_to_process_it(tmp_path, capsys) -> None:
    dataset, _ = record(tmp_path / "scan", rows=1, cols=2, block=(1, 1), dark_frames=0)
    out = tmp_path / "a.exr"
    argv = ["render", str(dataset.path), "--env", "builtin:white", "--method", "preview", "--out", str(out)]
    assert "dualstage process" in _one_line_error(capsys, argv)
    assert not out.exists()


def test_a_turntable_is_exact_only(tmp_path, capsys) -> None:
    argv = [
        "render",
        str(tmp_path),
        "--env",
        "builtin:white",
        "--method",
        "preview",
        "--turntable",
        "4",
        "--out",
        str(tmp_path / "t.mp4"),
    ]
    assert "--turntable renders exact frames" in _one_line_error(capsys, argv)
