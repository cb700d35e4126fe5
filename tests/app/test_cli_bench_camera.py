"""dualstage bench ingest --camera: a camera plugin's frames, grabbed and written durably (pylon's
emulator, which make install installs with the basler extra)."""

import json
import os
import subprocess
import sys
from pathlib import Path

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def _run(*args, camemu=None):
    env = dict(os.environ)
    if camemu is not None:
        env["PYLON_CAMEMU"] = str(camemu)
    return subprocess.run([DUALSTAGE, *map(str, args)], capture_output=True, text=True, check=False, env=env)


def test_the_emulated_basler_camera_is_grabbed_and_written_with_no_frame_dropped() -> None:
    result = _run(
        "bench",
        "ingest",
        "--camera",
        "basler-camera",
        "--quick",
        *("--option", "pixel_format=Mono12", "--option", "width=96", "--option", "height=64"),
        camemu=2,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["benchmark"] == "ingest" and summary["source"] == "camera"
    assert summary["camera"] == "basler-camera" and summary["model"] == "Emulation"
    assert summary["frame_shape"] == [64, 96, 3] and summary["bit_depth"] == 12
    assert summary["dtype"] == "uint16" and summary["block"] == [4, 4]
    assert summary["frames"] == 32 and summary["blocks"] == 2
    assert summary["dropped_frames"] == 0 and summary["frames_lost"] == 0 and summary["timeouts"] == 0
    for key in ("grab_frames_per_second", "write_frames_per_second", "frames_per_second"):
        assert summary[key] > 0, key
    # sustained is grabbing then writing, one after the other, as the runner does
    expected = 1 / (1 / summary["grab_frames_per_second"] + 1 / summary["write_frames_per_second"])
    assert summary["frames_per_second"] <= expected * 1.05


def test_camera_errors_are_one_line() -> None:
    for args, word in (
        (("--option", "width=64"), "--option: give --camera too"),
        (("--camera", "no-such-camera"), "plugin 'no-such-camera' is not installed"),
        (("--camera", "virtual-stage"), "makes an instrument, not a camera"),
        (("--camera", "basler-camera", "--option", "width"), "--option: expected KEY=VALUE"),
        (("--camera", "basler-camera", "--frames", "0"), "--frames must be between 1"),
    ):
        result = _run("bench", "ingest", *args, camemu=0)
        assert result.returncode == 2, (args, result)
        assert len(result.stderr.strip().splitlines()) == 1 and word in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
