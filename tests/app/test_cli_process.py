"""``dualstage process``, ``render`` and ``truth`` on a small virtual-stage scan; one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import zarr

from dualstage.app.cli.main import main
from dualstage.processing.envmap import read_envmap

from ..virtual_datasets import record

DUALSTAGE = Path(sys.executable).with_name("dualstage")


@pytest.fixture(scope="module")
def scan(tmp_path_factory) -> Path:
    dataset, _ = record(tmp_path_factory.mktemp("cli") / "scan", rows=2, cols=3)
    return dataset.path


def _one_line_error(capsys, argv: list[str], *words: str) -> None:
    try:
        status = main(argv)
    except SystemExit as exc:  # a usage error: argparse exits
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith(f"dualstage {argv[0]}: error: "), err
    for word in words:
        assert word in err[-1], err[-1]


def test_process_then_render_and_truth(scan, tmp_path, capsys) -> None:
    # The installed console script, as a user runs it: a summary on stdout, the progress bar on stderr.
    result = subprocess.run([DUALSTAGE, "process", scan], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert "field of 6 scan pixels" in result.stdout and "MB/s" in result.stdout
    assert "processing" in result.stderr and "block" in result.stderr
    assert zarr.open_group(scan, mode="r")["field"].attrs["units"] == "1/sr"

    exr, png, true_png = tmp_path / "relit.exr", tmp_path / "relit.png", tmp_path / "truth.png"
    env = ["--env", "builtin:studio", "--rotate=-30,10", "--exposure=-1"]
    assert main(["render", str(scan), *env, "--out", str(exr)]) == 0
    assert main(["render", str(scan), *env, "--out", str(png), "--method", "exact"]) == 0
    assert main(["truth", str(scan), *env, "--out", str(true_png)]) == 0
    out = capsys.readouterr().out
    assert f"{exr}: 3 x 2 relit under builtin:studio" in out and f"{true_png}: 3 x 2 ground truth" in out
    linear = read_envmap(exr)
    assert linear.shape == (2, 3, 3) and linear.max() > 0
    picture = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    truth = cv2.imread(str(true_png), cv2.IMREAD_UNCHANGED)
    assert picture.dtype == np.uint8 and picture.shape == truth.shape == (2, 3, 3)
    # The relit and the true images are the same scene: PNG codes within a few levels of each other.
    assert np.abs(picture.astype(int) - truth.astype(int)).max() < 40


def test_exposure_auto_picks_the_ev_from_the_image_and_says_which(scan, tmp_path, capsys) -> None:
    from dualstage.processing import tonemap  # noqa: PLC0415

    if "field" not in zarr.open_group(scan, mode="r"):  # not yet processed by the test above
        assert main(["process", str(scan)]) == 0
    env = ["--env", "builtin:sun-sky", "--rotate", "40"]
    plain, auto = tmp_path / "plain.exr", tmp_path / "auto.exr"
    assert main(["render", str(scan), *env, "--out", str(plain)]) == 0
    assert main(["render", str(scan), *env, "--exposure", "auto", "--out", str(auto)]) == 0
    out = capsys.readouterr().out
    linear = read_envmap(plain).astype(np.float64)
    ev = tonemap.auto_exposure_ev(linear)
    assert abs(ev) > 0.5  # not the default
    assert f"at {ev:+.2f} EV (auto)" in out
    np.testing.assert_allclose(read_envmap(auto), linear * 2.0**ev, rtol=1e-6)
    # a turntable takes the first pose's EV for every frame
    frames = tmp_path / "t_%02d.exr"
    assert (
        main(["render", str(scan), *env, "--exposure", "auto", "--turntable", "2", "--out", str(frames)]) == 0
    )
    assert f"exposed at {ev:+.2f} EV (auto, from the first pose" in capsys.readouterr().out
    np.testing.assert_allclose(read_envmap(tmp_path / "t_00.exr"), linear * 2.0**ev, rtol=1e-5)
    _one_line_error(capsys, ["render", str(scan), *env, "--exposure", "bright", "--out", "a.exr"], "'auto'")


def test_an_8_bit_image_is_exposed_automatically_unless_an_ev_is_given(scan, tmp_path, capsys) -> None:
    from dualstage.processing import tonemap  # noqa: PLC0415

    if "field" not in zarr.open_group(scan, mode="r"):  # not yet processed by the test above
        assert main(["process", str(scan)]) == 0
    env = ["--env", "builtin:sun-sky", "--rotate", "40"]
    exr, png, fixed = tmp_path / "plain.exr", tmp_path / "default.png", tmp_path / "fixed.png"
    assert main(["render", str(scan), *env, "--out", str(exr)]) == 0  # EXR: linear, 0 EV
    assert "EV" not in capsys.readouterr().out
    linear = read_envmap(exr).astype(np.float64)
    ev = tonemap.auto_exposure_ev(linear)
    assert abs(ev) > 0.5
    assert main(["render", str(scan), *env, "--out", str(png)]) == 0
    assert f"at {ev:+.2f} EV (auto; --exposure EV fixes it)" in capsys.readouterr().out
    expected = tonemap.to_display_8bit(np.maximum(linear, 0.0), exposure_ev=ev)
    np.testing.assert_allclose(cv2.imread(str(png))[..., ::-1], expected, atol=1)  # float32 EXR vs float64
    assert (
        main(["render", str(scan), *env, "--exposure", "0", "--out", str(fixed)]) == 0
    )  # a fixed EV on request
    assert "EV" not in capsys.readouterr().out
    at_zero = tonemap.to_display_8bit(np.maximum(linear, 0.0), exposure_ev=0.0)
    np.testing.assert_allclose(cv2.imread(str(fixed))[..., ::-1], at_zero, atol=1)
    assert np.abs(at_zero.astype(int) - expected.astype(int)).max() > 10


def test_errors_are_one_line(scan, tmp_path, capsys) -> None:
    incomplete, _ = record(tmp_path / "incomplete", rows=1, cols=2, block=(1, 1), skip=((0, 0, 1),))
    _one_line_error(capsys, ["process", str(incomplete.path)], "1 of 6 blocks", "dualstage scan --resume")
    _one_line_error(capsys, ["process", str(scan), "--scheduler", "nowhere"], "scheduler: expected")
    _one_line_error(capsys, ["process", str(tmp_path / "none")], "none")
    env = ["--env", "builtin:white"]
    _one_line_error(
        capsys,
        ["render", str(incomplete.path), *env, "--out", str(tmp_path / "a.exr")],
        "no reflectance field yet, and the scan is unfinished: finish it with `dualstage scan --resume",
    )
    _one_line_error(capsys, ["render", str(scan), *env, "--out", str(tmp_path / "a.jpg")], "expected a .exr")
    mp4 = ["render", str(scan), *env, "--out", str(tmp_path / "a.mp4")]
    _one_line_error(capsys, mp4, "an .mp4 is written by dualstage render --turntable FRAMES")
    _one_line_error(capsys, ["render", str(scan), *env, "--rotate", "x", "--out", "a.exr"], "--rotate")
    _one_line_error(capsys, ["render", str(scan), "--env", "builtin:moon", "--out", "a.exr"], "moon")
    _one_line_error(
        capsys, ["render", str(scan), *env, "--method", "fast", "--out", "a.exr"], "invalid choice"
    )
    # A dataset that no simulator recorded has no ground truth.
    group = zarr.open_group(incomplete.path, mode="r+")
    group.attrs["instrument"] = {"plugins": {"camera": {"name": "opencv-camera"}}}
    _one_line_error(
        capsys,
        ["truth", str(incomplete.path), *env, "--out", str(tmp_path / "t.exr")],
        "not a simulated dataset",
    )


def test_commands_are_listed() -> None:
    result = subprocess.run([DUALSTAGE, "--help"], capture_output=True, text=True, check=False)
    for command in ("process", "render", "truth"):
        assert command in result.stdout
    result = subprocess.run(
        [DUALSTAGE, "bench", "process", "--help"], capture_output=True, text=True, check=False
    )
    assert "raw MB/s" in result.stdout


def test_bench_process_prints_one_json_object() -> None:
    result = subprocess.run(
        [
            DUALSTAGE,
            "bench",
            "process",
            "--grids",
            "2",
            "--camera",
            "48",
            "--reference",
            "--workers",
            "1,2",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["benchmark"] == "process" and summary["frame_shape"] == [48, 48, 3]
    assert [d["grid"] for d in summary["datasets"]] == [2]
    for row in summary["datasets"]:
        assert row["frames"] == row["grid"] ** 2 * 3
        assert row["threads"]["raw_mb_per_s"] > 0 and row["cluster"]["raw_mb_per_s"] > 0
        assert row["one_thread"]["raw_mb_per_s"] > 0 and row["thread_scaling"] > 0
        for scheduler in ("threads", "one_thread", "cluster"):
            timed = row[scheduler]
            assert timed["read_raw_mb_per_s"] > 0
            assert timed["ratio_to_read"] == round(timed["raw_mb_per_s"] / timed["read_raw_mb_per_s"], 3)
            # every stage took time, and the tasks' seconds are at most the workers' wall time
            stages = timed["stage_seconds"]
            assert list(stages) == ["read", "merge", "bounce_light", "map", "write"]
            assert all(t > 0 for t in stages.values()), stages
            assert sum(stages.values()) <= 2 * timed["seconds"], (stages, timed["seconds"])
            assert timed["preview_seconds"] > 0
        assert row["threads_reference"]["raw_mb_per_s"] > 0 and row["reference_to_fused"] > 0
        assert (
            set(row["cluster_by_workers"]) == {"1", "2"} and row["cluster"] == row["cluster_by_workers"]["2"]
        )
        assert row["scaling"]["1"] == 1.0 and row["scaling"]["2"] > 0
        assert row["threads"]["peak_rss_mb"] > 0 and "peak_rss_mb" not in row["cluster"]
    assert summary["preview_ms_per_scan_pixel"] > 0
    assert summary["paper_scan_minutes_with_preview"] >= summary["paper_scan_minutes"]
    assert summary["paper_scan_gb"] == round(200 * 200 * 4 * 48 * 48 * 3 * 2 / 1e9, 1)
