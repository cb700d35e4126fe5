"""dualstage scan in subprocesses: a plan, bad input refused before anything moves, SIGKILL and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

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


def _start(plan: Path, out: Path) -> subprocess.Popen[bytes]:
    command = [DUALSTAGE, "scan", str(plan), "--scene", "diffuse-sphere", "--seed", "5",
               "--option", f"overrides={SMALL}", "--out", str(out)]  # fmt: skip
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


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
    process = _start(plan, out)
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        lines = journal.read_text().splitlines() if journal.exists() else []
        if sum('"block"' in line for line in lines) >= kill_after_blocks:
            break
        time.sleep(0.002)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(10)
    assert process.returncode == -signal.SIGKILL
    info = json.loads(subprocess.run([DUALSTAGE, "info", out, "--json"], capture_output=True, text=True,
                                     check=True).stdout)  # fmt: skip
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
    result = _scan("--grid", "4x4", "--option", 'overrides={"galvo": {"limit_x": [-1000, 1000]}}',
                   "--out", tmp_path / "c", check=False)  # fmt: skip
    assert result.returncode == 2 and "plan: region:" in result.stderr and "galvo limits" in result.stderr
    dry = _scan("--grid", "4x4", "--dry-run")
    assert "16 points" in dry.stderr and "nothing moved" in dry.stderr
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "journal.jsonl").write_text("")
    result = _scan("--grid", "4x4", "--dry-run", "--out", tmp_path / "used", check=False)
    assert (
        result.returncode == 2
        and "is already a dataset: choose a new --out, or dualstage scan --resume" in result.stderr
    )
    result = _scan("--grid", "four", "--out", tmp_path / "d", check=False)
    assert result.returncode == 2 and "--grid: expected WIDTHxHEIGHT" in result.stderr
