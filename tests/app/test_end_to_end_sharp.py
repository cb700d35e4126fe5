"""scan -> process -> render with the matte and sharp spots, against the full-resolution truth (issue 24).

A 16 x 16 scan on a 192 px camera keeps it short; docs/radiometry.md quotes the 32 x 32 figures. The
bounds are the issue's where they apply at this size: the matte's mean absolute error at most 0.02, the
sharp background within 1 % of the truth, and a diffuse ball's relit pixels unchanged by any choice.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualstage.app.cli.main import main
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.instrument.truth_dataset import truth_coverage, truth_dataset
from dualstage.processing.envmap import read_alpha, read_envmap
from dualstage.processing.rotation import euler_to_matrix

CAMERA = json.dumps({"camera": {"width": 192, "height": 192, "cx": 96.8, "cy": 95.4, "radius": 93.7}})
PLAN = "rows = 16\ncols = 16\nblock = [8, 8]\nexposures = [2e-7, 0.0005, 0.004, 0.032]\ndark_frames = 2\n"
SMALL_PLAN = "rows = 8\ncols = 8\nblock = [4, 4]\nexposures = [2e-7, 0.0005, 0.004, 0.032]\ndark_frames = 2\n"
ENV = "builtin:sun-sky"


def _scan(tmp_path: Path, scene: str, *, plan_text: str = PLAN) -> Path:
    plan = tmp_path / "plan.toml"
    plan.write_text(plan_text)
    data = tmp_path / scene
    args = ["scan", plan, "--scene", scene, "--seed", "2", "--option", f"overrides={CAMERA}", "--out", data]
    assert main([str(a) for a in args]) == 0
    assert main(["process", str(data)]) == 0
    return data


@pytest.fixture(scope="module")
def mirror(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _scan(tmp_path_factory.mktemp("sharp"), "mirror-sphere")


def _l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_the_matte_is_the_beams_true_coverage(mirror: Path) -> None:
    true = truth_coverage(mirror)
    alpha = read_alpha_of(mirror)
    error = np.abs(alpha - true)
    print(f"alpha: mean absolute error {error.mean():.4f}, max {error.max():.3f}")
    assert error.mean() <= 0.02
    # Away from the edge (a scan step, 0.03 sphere radii here, from it) the matte is exact to its snapping.
    assert np.all(error[(true == 0.0) | (true == 1.0)] <= 0.5) and np.mean(error[true == 0.0]) < 0.005


def read_alpha_of(dataset: Path) -> np.ndarray:
    from dualstage.instrument.dataset import Dataset  # noqa: PLC0415
    from dualstage.instrument.spot_lighting import dataset_alpha  # noqa: PLC0415

    return dataset_alpha(Dataset.open(dataset)).astype(np.float64)


@pytest.mark.parametrize("yaw", [0.0, 40.0])
def test_sharp_background_and_mirror_against_the_full_resolution_truth(mirror: Path, yaw: float) -> None:
    rotation = euler_to_matrix(yaw, 0.0, 0.0)
    truth = truth_dataset(mirror, ENV, rotation=rotation, resolution="full", at="wall")
    blurred = relight_dataset(mirror, ENV, rotation=rotation)
    sharp = relight_dataset(
        mirror, ENV, rotation=rotation, background="sharp", delta="sharp", background_at="wall"
    )
    background = truth_coverage(mirror) == 0.0
    before, after = _l2(blurred[background], truth[background]), _l2(sharp[background], truth[background])
    whole_before, whole_after = _l2(blurred, truth), _l2(sharp, truth)
    print(f"yaw {yaw}: background {before:.4f} -> {after:.4f}; image {whole_before:.4f} -> {whole_after:.4f}")
    assert after <= 0.01 < before
    assert whole_after <= 0.03  # the bound for the mirror's whole image (measured 0.006 here)
    # Where the stage measures the reflected direction (the field holds the mirror's 0.9 of the beam: none
    # of it went into a port or onto the wall the ball hides), every pixel is within 10 %.
    seen = measured_directions(mirror) & ~background
    off = np.linalg.norm(sharp - truth, axis=-1) / np.linalg.norm(truth, axis=-1)
    worst = float(off[seen].max())
    print(
        f"  measured mirror pixels {int(seen.sum())}: "
        f"L2 {_l2(sharp[seen], truth[seen]):.4f}, worst {worst:.3f}"
    )
    assert worst <= 0.10
    # Where it does not (the reflected beam went into the camera's port or onto the wall the ball hides),
    # the light is inferred from the neighbours (unseen_spots); "seen" leaves those pixels as measured.
    unseen = ~measured_directions(mirror) & ~background & (truth_coverage(mirror) == 1.0)
    measured_only = relight_dataset(
        mirror, ENV, rotation=rotation, background="sharp", delta="seen", background_at="wall"
    )
    inferred, as_seen = _l2(sharp[unseen], truth[unseen]), _l2(measured_only[unseen], truth[unseen])
    print(f"  unseen mirror pixels {int(unseen.sum())}: seen {as_seen:.4f} -> inferred {inferred:.4f}")
    assert unseen.sum() >= 4 and inferred <= 0.05 < as_seen
    np.testing.assert_array_equal(measured_only[~unseen], sharp[~unseen])


def test_the_papers_blurred_pipeline_matches_the_stages_own_truth(mirror: Path) -> None:
    """The mirror relit as the paper does (background and spots through the fisheye's pixels) against the
    truth at the stage's own resolution (tests/app/test_end_to_end.py does the other scenes). Only the
    unrotated map: turned, the sun's glint lands in one scan pixel whose error dominates the image's (see
    the closing note of issue 4)."""
    truth = truth_dataset(mirror, ENV)
    blurred = relight_dataset(mirror, ENV)
    error = _l2(blurred, truth)
    print(f"mirror, blurred, against the stage-resolution truth: relative L2 {error:.4f}")
    assert error < 0.05


def measured_directions(dataset: Path) -> np.ndarray:
    """(R, C): the field holds at least 95 % of the mirror's reflectance 0.9 (channel mean)."""
    import zarr  # noqa: PLC0415

    field = np.asarray(zarr.open_array(str(dataset), path="field/reflectance")[:], dtype=np.float64)
    omega = np.asarray(zarr.open_array(str(dataset), path="field/solid_angle")[:])
    energy = np.einsum("rcnk,n->rc", field, omega) / 3.0
    return np.asarray(energy >= 0.95 * 0.9)


def test_the_command_line_writes_the_matte_and_the_object_alone(mirror: Path, tmp_path: Path) -> None:
    out = tmp_path / "alone.exr"
    assert main(["render", str(mirror), "--env", ENV, "--background", "none", "--out", str(out)]) == 0
    alpha = read_alpha(out)
    assert alpha is not None
    np.testing.assert_allclose(alpha, read_alpha_of(mirror), atol=1e-7)
    image = read_envmap(out)
    assert np.all(image[alpha == 0.0] == 0.0)  # nothing where the whole beam passed
    png = tmp_path / "alone.png"
    assert main(["render", str(mirror), "--env", ENV, "--alpha", "--out", str(png)]) == 0
    assert read_alpha(png) is not None


def test_a_diffuse_ball_keeps_its_relit_pixels_and_has_no_spots(tmp_path: Path) -> None:
    # 8 x 8 is enough to see the spot detector leave a diffuse ball alone, in a quarter of the time
    data = _scan(tmp_path, "diffuse-sphere", plan_text=SMALL_PLAN)
    import zarr  # noqa: PLC0415

    assert int(np.asarray(zarr.open_array(str(data), path="spots/count")[:]).sum()) == 0
    blurred = relight_dataset(data, ENV)
    sharp = relight_dataset(data, ENV, background="sharp", delta="sharp")
    covered = read_alpha_of(data) == 1.0
    assert covered.sum() >= 16  # the ball fills the middle of the scan
    np.testing.assert_array_equal(sharp[covered], blurred[covered])


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], *words: str) -> None:
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        status = int(exc.code or 0)
    assert status == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "error:" in line]
    assert len(err) == 1 and err[0].startswith(f"dualstage {argv[0]}: error: "), err
    for word in words:
        assert word in err[0], err[0]


def test_without_a_matte_render_says_so_and_refuses_what_needs_it(
    mirror: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil  # noqa: PLC0415

    import zarr  # noqa: PLC0415

    old = tmp_path / "old"
    shutil.copytree(mirror, old)
    del zarr.open_group(str(old), mode="r+")["spots"]  # as a dataset processed before the matte existed
    out = tmp_path / "old.exr"
    assert main(["render", str(old), "--env", ENV, "--out", str(out)]) == 0
    note = capsys.readouterr().err
    assert "no matte or spots" in note and f"dualstage process {old}" in note
    np.testing.assert_allclose(
        read_envmap(out), np.maximum(relight_dataset(old, ENV), 0), rtol=1e-6, atol=1e-9
    )
    _refused(
        capsys, ["render", str(old), "--env", ENV, "--background", "sharp", "--out", str(out)], "process"
    )
    turn = str(tmp_path / "t.mp4")
    _refused(
        capsys, ["render", str(mirror), "--env", ENV, "--turntable", "2", "--alpha", "--out", turn], "matte"
    )
    _refused(capsys, ["render", str(mirror), "--env", ENV, "--background", "grey", "--out", str(out)], "grey")


def test_the_preview_frame_draws_the_background_sharp_too(
    mirror: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``render --method preview``: the GPU frame's background, where the whole beam passed, is the
    environment along the ray at full resolution (as the relighting window's preview draws it)."""
    from dualstage.app.preview.gl_context import (  # noqa: PLC0415
        GlUnavailableError,
        release_standalone,
        standalone_context,
    )

    try:
        release_standalone(standalone_context())
    except GlUnavailableError as exc:
        pytest.skip(str(exc))
    truth = truth_dataset(mirror, ENV, resolution="full", at="infinity")
    background = truth_coverage(mirror) == 0.0
    frames = {}
    for choice in ("sharp", "blurred", "none"):
        out = tmp_path / f"{choice}.exr"
        argv = ["render", str(mirror), "--env", ENV, "--method", "preview", "--background", choice]
        assert main([*argv, "--out", str(out)]) == 0
        frames[choice] = read_envmap(out)
    sharp, blurred = (
        _l2(frames["sharp"][background], truth[background]),
        _l2(frames["blurred"][background], truth[background]),
    )
    with capsys.disabled():
        print(f"preview background: blurred {blurred:.4f} -> sharp {sharp:.4f}")
    assert sharp <= 0.01 < blurred
    assert np.all(frames["none"][read_alpha_of(mirror) == 0.0] == 0.0)
    np.testing.assert_array_equal(frames["none"][~background], frames["sharp"][~background])
    capsys.readouterr()
    out = str(tmp_path / "x.exr")
    preview = ["render", str(mirror), "--env", ENV, "--method", "preview", "--out", out]
    _refused(capsys, [*preview, "--delta", "sharp"], "--method exact")
    _refused(capsys, [*preview, "--background-at", "wall"], "infinity")
