"""dualstage scan in subprocesses: a plan, bad input refused before anything moves, SIGKILL and resume."""

from __future__ import annotations

import errno
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from dualstage.app.cli import main as cli

from ..kill_points import kill_after_blocks as kill_after

DUALSTAGE = Path(sys.executable).with_name("dualstage")
SMALL = json.dumps({"camera": {"width": 64, "height": 64, "cx": 32.4, "cy": 31.7, "radius": 30.5}})
PLAN = """rows = 8
cols = 8
block = [2, 2]
exposures = [0.002, 0.02]
dark_frames = 1
"""


def _scan(*args: object, check: bool = True) -> subprocess.CompletedProcess[str]:
    result = subprocess.run([DUALSTAGE, "scan", *map(str, args)], capture_output=True, text=True, check=False)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def _command(plan: Path, out: Path) -> list[str]:
    """The scan of ``plan`` on the small diffuse-sphere stage into ``out``."""
    options = ["--scene", "diffuse-sphere", "--seed", "5", "--option", f"overrides={SMALL}"]
    return [str(DUALSTAGE), "scan", str(plan), *options, "--out", str(out)]


def _start(plan: Path, out: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(_command(plan, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _frames(path: Path) -> np.ndarray:
    return np.asarray(zarr.open_group(str(path), mode="r")["raw/frames"][:])


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    root = tmp_path_factory.mktemp("reference")
    plan = root / "plan.toml"
    plan.write_text(PLAN)
    _scan(
        plan,
        "--scene",
        "diffuse-sphere",
        "--seed",
        "5",
        "--option",
        f"overrides={SMALL}",
        "--out",
        root / "whole",
    )
    return plan, _frames(root / "whole")


@pytest.mark.parametrize("kill_after_blocks", [1, 9, 23])
def test_sigkill_at_any_point_then_resume_gives_identical_raw_data(
    tmp_path, reference, kill_after_blocks
) -> None:
    plan, expected = reference
    out = tmp_path / "killed"
    kill_after(_start(plan, out), out, kill_after_blocks)
    info = json.loads(
        subprocess.run([DUALSTAGE, "info", out, "--json"], capture_output=True, text=True, check=True).stdout
    )
    assert info["completeness"] < 1.0
    resumed = _scan("--resume", out)
    assert "complete" in resumed.stderr
    np.testing.assert_array_equal(_frames(out), expected)


def test_bad_plan_and_calibration_are_refused_before_anything_moves(tmp_path) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text("rows = 4\ncols = 4\nexposures = [0.01, -2]\n")
    result = _scan(plan, "--out", tmp_path / "a", check=False)
    assert (
        result.returncode == 2 and "plan.toml: exposures.1: Input should be greater than 0" in result.stderr
    )
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "a").exists()
    calibration = tmp_path / "cal.json"
    calibration.write_text(json.dumps({"version": 1, "fisheye": {}}))
    result = _scan("--grid", "4x4", "--calibration", calibration, "--out", tmp_path / "b", check=False)
    assert result.returncode == 2 and "cal.json: fisheye.width: missing" in result.stderr
    assert not (tmp_path / "b").exists()
    result = _scan(
        "--grid",
        "4x4",
        "--option",
        'overrides={"galvo": {"limit_x": [-1000, 1000]}}',
        "--out",
        tmp_path / "c",
        check=False,
    )
    assert result.returncode == 2 and "plan: region:" in result.stderr and "galvo limits" in result.stderr
    dry = _scan("--grid", "4x4", "--dry-run")
    assert "16 points, 64 scan frames (+ 8 dark)" in dry.stderr and "nothing moved" in dry.stderr
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "journal.jsonl").write_text("")
    result = _scan("--grid", "4x4", "--dry-run", "--out", tmp_path / "used", check=False)
    assert (
        result.returncode == 2
        and "is already a dataset: choose a new --out, or dualstage scan --resume" in result.stderr
    )
    result = _scan("--grid", "four", "--out", tmp_path / "d", check=False)
    assert result.returncode == 2 and "--grid: expected WIDTHxHEIGHT" in result.stderr


@pytest.mark.skipif(shutil.disk_usage("/proc").free != 0, reason="needs a file system with no free space")
@pytest.mark.parametrize("dry_run", [True, False])
def test_a_scan_that_will_not_fit_is_refused_by_the_dry_run_too(dry_run, capsys):
    # /proc has no free space: the dry run is there to say, before anything moves, what the scan would say.
    argv = ["scan", "--grid", "4x4", "--out", "/proc/dualstage-scan"] + (["--dry-run"] if dry_run else [])
    assert cli.main(argv) == 2
    assert "--out: 0.06 GB of raw frames will not fit in 0.00 GB" in capsys.readouterr().err


def test_a_camera_resized_without_its_image_circle_is_refused_before_the_scan(capsys):
    # The virtual stage's default circle (radius 187.5 px about (193.6, 190.8)) on a 64 x 64 frame: the field
    # could never be processed, so the scan must not start (it used to run to the end, then process refused).
    resized = 'overrides={"camera": {"width": 64, "height": 64}}'
    assert cli.main(["scan", "--grid", "4x4", "--dry-run", "--option", resized]) == 2
    err = capsys.readouterr().err
    assert "calibration: the image circle (centre 193.6, 190.8, radius 187.5 px) does not fit" in err
    assert "in the camera's 64x64 frame" in err
    assert "give the camera's cx, cy and radius with its size, or calibrate" in err
    assert cli.main(["scan", "--grid", "4x4", "--dry-run", "--option", f"overrides={SMALL}"]) == 0


def test_an_option_meant_as_json_that_does_not_parse_says_so(capsys):
    assert cli.main(["scan", "--grid", "4x4", "--dry-run", "--option", "overrides={bad"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualstage scan: error: --option overrides: not valid JSON (Expecting property")
    assert err.endswith("at character 1)\n") and err.count("\n") == 1


def test_a_plan_over_the_instruments_limits_is_refused_naming_its_file(tmp_path, capsys):
    plan = tmp_path / "bright.toml"
    plan.write_text("rows = 4\ncols = 4\nlaser_power_w = 5\n")
    assert cli.main(["scan", str(plan), "--dry-run"]) == 2
    expected = f"dualstage scan: error: {plan}: laser_power_w: 5 W exceeds the laser's 0.02 W\n"
    assert capsys.readouterr().err == expected


def test_sigterm_stops_a_scan_as_ctrl_c_does_and_resume_finishes_it(tmp_path, reference) -> None:
    # `kill` or a system shutting down: the laser off, the abort journaled, what was written kept.
    plan, expected = reference
    out = tmp_path / "terminated"
    process = subprocess.Popen(
        _command(plan, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (journal.exists() and '"block"' in journal.read_text()):
        time.sleep(0.002)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert f"interrupted; resume with: dualstage scan --resume {out}" in err
    # A clean abort: the scan thread finished before the instrument was closed (no note of an error met
    # while stopping, as when the command stopped waiting for it too soon).
    assert json.loads(journal.read_text().splitlines()[-1]).keys() == {"event", "time"}
    assert json.loads(journal.read_text().splitlines()[-1])["event"] == "abort"
    _scan("--resume", out)
    np.testing.assert_array_equal(_frames(out), expected)


def test_a_disk_that_fills_mid_scan_stops_it_in_one_line_that_says_stopped(tmp_path, monkeypatch, capsys):
    from dualstage.instrument.dataset import Dataset, DatasetWriteError  # noqa: PLC0415

    store = Dataset.store  # the first step of every write (the engine's writer runs it behind the plan)
    written = []

    def fills_up(self, *args, **kwargs):
        if written:
            full = OSError(errno.ENOSPC, "No space left on device")
            raise DatasetWriteError(
                f"{self.path}: block: writing raw/frames failed: {full}"
            )  # as a full disk
        written.append(True)
        return store(self, *args, **kwargs)

    monkeypatch.setattr(Dataset, "store", fills_up)
    out = tmp_path / "full"
    assert cli.main(["scan", "--grid", "4x4", "--out", str(out)]) == cli.EXIT_DEVICE
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("dualstage scan: stopped: ") and "No space left on device" in last
    assert "paused" not in last and last.endswith(f"resume with: dualstage scan --resume {out}")
    events = [
        line.split('"event": "')[1].split('"')[0] for line in (out / "journal.jsonl").read_text().splitlines()
    ]
    assert events[-2:] == ["pause", "abort"]


def test_a_killed_scan_leaves_its_lock_and_half_chunks_and_the_resume_takes_over_and_cleans_up(tmp_path):
    from dualstage.instrument.dataset_lock import LOCK_NAME  # noqa: PLC0415

    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    out = tmp_path / "scan"
    process = _start(plan, out)
    kill_after(process, out, 2)
    holder = json.loads((out / LOCK_NAME).read_text())
    assert holder["pid"] == process.pid and holder["purpose"] == "scan"
    stale = out / "raw" / "frames" / "c" / "0" / "0" / "0" / "0" / "0" / "0.0123abcd.partial"
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_bytes(b"half a chunk")  # as a kill during a chunk write leaves it
    resumed = subprocess.run(
        [str(DUALSTAGE), "scan", "--resume", str(out)], capture_output=True, text=True, check=False
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"took over the lock of pid {process.pid}" in resumed.stderr
    assert "half-written chunk file(s) a stopped writer left" in resumed.stderr
    assert not stale.exists() and not (out / LOCK_NAME).exists() and not list(out.rglob("*.partial"))
