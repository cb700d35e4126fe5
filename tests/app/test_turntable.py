"""Turntable animations: exact frames, batched over the field, as MP4 or an EXR sequence."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from dualstage.app import turntable
from dualstage.app.cli.main import main
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.processing.envmap import read_envmap
from dualstage.processing.errors import InputError
from dualstage.processing.rotation import euler_to_matrix

from ..virtual_datasets import record

START = euler_to_matrix(0.3, 0.1, 0.0)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    dataset, _ = record(
        tmp_path_factory.mktemp("turntable") / "scan", rows=2, cols=3, camera={"noise": False}
    )
    process_dataset(dataset.path)
    return dataset.path


def test_every_frame_is_the_exact_relight_at_its_angle_and_each_batch_reads_the_field_once(
    scan, tmp_path, monkeypatch
):
    calls = []
    real = turntable.relight_dataset_frames
    monkeypatch.setattr(
        turntable, "relight_dataset_frames", lambda *a, **k: calls.append(a[2]) or real(*a, **k)
    )
    env = EnvironmentMap.load("builtin:studio", size=64)
    out = tmp_path / "frame_%02d.exr"
    seen = []
    turntable.write_turntable(
        scan, env, out, frames=5, start=START, batch=2, progress=lambda d, t: seen.append((d, t))
    )
    assert [len(batch) for batch in calls] == [2, 2, 1]  # 5 frames, 3 passes over the field
    assert seen == [(k, 5) for k in range(1, 6)]
    for k in range(5):
        frame = read_envmap(tmp_path / f"frame_{k:02d}.exr")
        rotation = euler_to_matrix(2 * math.pi * k / 5) @ START
        expected = relight_dataset(scan, EnvironmentMap(env.image, env.layout, rotation=rotation))
        np.testing.assert_allclose(frame, expected, rtol=1e-6, atol=1e-9)  # EXR holds float32
    # a full turn: frame 5 would be frame 0 again, and the frames differ from each other
    assert not np.allclose(read_envmap(tmp_path / "frame_00.exr"), read_envmap(tmp_path / "frame_02.exr"))


def test_the_command_line_writes_an_mp4_and_refuses_what_it_cannot_write(scan, tmp_path, capsys):
    out = tmp_path / "turn.mp4"
    args = ["render", str(scan), "--env", "builtin:sun-sky", "--turntable", "6", "--batch", "4"]
    assert main([*args, "--out", str(out)]) == 0
    assert f"{out}: turntable of 6 exact frames" in capsys.readouterr().out
    video = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, frame = video.read()
        if not ok:
            break
        frames.append(frame)
    # 2 x 3 scan pixels, enlarged 128 times for the video
    assert len(frames) == 6 and frames[0].shape == (256, 384, 3)
    for bad, words in (
        ("turn.gif", "as .mp4 or"),
        ("turn.exr", "frame number"),
        ("no/t.mp4", "does not exist"),
    ):
        assert main([*args, "--out", str(tmp_path / bad)]) == 2
        assert words in capsys.readouterr().err
    with pytest.raises(InputError, match="positive integer"):
        turntable.turntable_rotations(0)


def test_video_frames_are_enlarged_by_whole_pixels_and_even():
    rgb = np.arange(3 * 5 * 3, dtype=np.uint8).reshape(3, 5, 3)
    frame = turntable.video_frame(rgb)
    assert frame.shape == (258, 430, 3)  # factor 86: 258 x 430, both even
    np.testing.assert_array_equal(frame[::86, ::86][:3, :5], rgb)
