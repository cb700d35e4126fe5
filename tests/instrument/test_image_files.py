"""Relit images with a matte: EXR's A channel holds it as given, a PNG's alpha holds it straight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dualstage.instrument.image_files import write_image
from dualstage.processing.envmap import read_alpha, read_envmap
from dualstage.processing.errors import InputError


def _image() -> tuple[np.ndarray, np.ndarray]:
    alpha = np.array([[0.0, 0.25, 1.0], [0.5, 1.0, 0.75]])
    colour = np.array([0.2, 0.4, 0.6])
    return alpha[..., None] * colour, alpha  # premultiplied: the object over black


def test_exr_keeps_the_premultiplied_colour_and_the_matte(tmp_path: Path) -> None:
    image, alpha = _image()
    write_image(tmp_path / "a.exr", image, alpha=alpha)
    np.testing.assert_allclose(read_envmap(tmp_path / "a.exr"), image, rtol=1e-7)
    np.testing.assert_array_equal(read_alpha(tmp_path / "a.exr"), alpha.astype(np.float32))


def test_png_alpha_is_straight(tmp_path: Path) -> None:
    image, alpha = _image()
    write_image(tmp_path / "a.png", image, exposure_ev=0.0, alpha=alpha)
    coded = read_alpha(tmp_path / "a.png")
    assert coded is not None
    np.testing.assert_allclose(coded, alpha, atol=0.5 / 255)
    shown = read_envmap(tmp_path / "a.png").astype(np.float64)  # sRGB decoded to linear
    covered = alpha > 0
    # Every covered pixel shows the object's own colour (0.2, 0.4, 0.6), whatever its coverage, to 8-bit
    # sRGB rounding: half a code is 2.4 (0.5 / 255) / (y + 0.055) of linear light, 0.87 % at 0.2 (y = 0.48).
    np.testing.assert_allclose(shown[covered], np.broadcast_to([0.2, 0.4, 0.6], (5, 3)), rtol=0.01)


def test_no_alpha_means_no_channel(tmp_path: Path) -> None:
    image, _ = _image()
    write_image(tmp_path / "a.exr", image)
    write_image(tmp_path / "a.png", image)
    assert read_alpha(tmp_path / "a.exr") is None and read_alpha(tmp_path / "a.png") is None


@pytest.mark.parametrize("bad", [np.full((2, 3), 1.5), np.full((2, 3), np.nan), np.ones((3, 2))])
def test_a_bad_matte_is_refused_by_name(tmp_path: Path, bad: np.ndarray) -> None:
    image, _ = _image()
    with pytest.raises(InputError, match=r"a\.exr: alpha"):
        write_image(tmp_path / "a.exr", image, alpha=bad)
    assert not (tmp_path / "a.exr").exists()
