"""Environment-map files: round trips, sRGB decoding, and a clear InputError for every bad file."""

import cv2
import numpy as np
import OpenEXR
import pytest

from dualstage.processing import envmap
from dualstage.processing.errors import InputError


def hdr_image(shape=(16, 32), seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((*shape, 3)) * np.array([1.0, 10.0, 1000.0])).astype(np.float32)


def test_exr_round_trip_is_exact(tmp_path):
    image = hdr_image()
    path = envmap.write_envmap(tmp_path / "map.exr", image)
    back = envmap.read_envmap(path)
    assert back.dtype == np.float32 and back.shape == image.shape
    np.testing.assert_array_equal(back, image)


def test_hdr_round_trip_within_rgbe_precision(tmp_path):
    image = hdr_image()
    back = envmap.read_envmap(envmap.write_envmap(tmp_path / "map.hdr", image))
    # RGBE keeps 8-bit mantissas against a shared exponent 2^e >= the pixel's largest channel (< 2x it),
    # truncated: error < 2^e / 256 < peak / 128.
    peak = image.max(axis=-1, keepdims=True)
    assert np.all(np.abs(back - image) <= peak / 128)
    # Channel order: the blue channel (x1000) must stay the largest.
    assert np.all(back[..., 2] >= back[..., 0])


def test_png_decodes_srgb_exactly(tmp_path):
    bgr = np.zeros((4, 8, 3), dtype=np.uint8)
    bgr[..., 2] = 188  # red
    bgr[..., 1] = 255
    cv2.imwrite(str(tmp_path / "a.png"), bgr)
    image = envmap.read_envmap(tmp_path / "a.png")
    expect = ((188 / 255 + 0.055) / 1.055) ** 2.4
    np.testing.assert_allclose(image[..., 0], expect, rtol=1e-6)
    assert expect == pytest.approx(0.5029, abs=1e-4)
    np.testing.assert_allclose(image[..., 1], 1.0)
    np.testing.assert_allclose(image[..., 2], 0.0)


def test_sixteen_bit_png_and_the_linear_segment(tmp_path):
    bgr = np.full((2, 4, 3), 1000, dtype=np.uint16)  # 1000 / 65535 = 0.0153 < 0.04045: linear segment
    cv2.imwrite(str(tmp_path / "a.png"), bgr)
    np.testing.assert_allclose(envmap.read_envmap(tmp_path / "a.png"), 1000 / 65535 / 12.92, rtol=1e-6)


def test_png_preview_round_trip(tmp_path):
    image = np.full((4, 8, 3), 0.5029, dtype=np.float32)
    back = envmap.read_envmap(envmap.write_envmap(tmp_path / "p.png", image))
    np.testing.assert_allclose(back, 0.5029, atol=3e-3)  # one 8-bit step near mid-grey


def test_srgb_transfer_functions_are_inverse():
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(envmap.linear_to_srgb(envmap.srgb_to_linear(x)), x, atol=1e-12)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nothere\.exr: no such file"):
        envmap.read_envmap(tmp_path / "nothere.exr")


@pytest.mark.parametrize("suffix", [".exr", ".hdr", ".png"])
def test_truncated_files(tmp_path, suffix):
    full = envmap.write_envmap(tmp_path / f"full{suffix}", hdr_image((64, 128)) / 1000)
    data = full.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=rf"cut\{suffix}: unreadable or truncated"):
        envmap.read_envmap(cut)


def test_garbage_file(tmp_path):
    (tmp_path / "junk.exr").write_bytes(b"not an image at all")
    with pytest.raises(InputError, match=r"junk\.exr: unreadable"):
        envmap.read_envmap(tmp_path / "junk.exr")


def test_unknown_suffix(tmp_path):
    (tmp_path / "map.tiff").write_bytes(b"x")
    with pytest.raises(InputError, match=r"map\.tiff: cannot read .*'\.tiff'"):
        envmap.read_envmap(tmp_path / "map.tiff")
    with pytest.raises(InputError, match=r"map\.jpg: cannot write"):
        envmap.write_envmap(tmp_path / "map.jpg", hdr_image())


def test_grey_png_has_the_wrong_channel_count(tmp_path):
    cv2.imwrite(str(tmp_path / "grey.png"), np.zeros((4, 8), dtype=np.uint8))
    with pytest.raises(InputError, match=r"grey\.png: .*3 channels .*has 1"):
        envmap.read_envmap(tmp_path / "grey.png")


def test_exr_without_rgb_channels(tmp_path):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": np.ones((4, 8), dtype=np.float32)}) as f:
        f.write(str(tmp_path / "y.exr"))
    with pytest.raises(InputError, match=r"y\.exr: .*R, G and B channels; the file has Y"):
        envmap.read_envmap(tmp_path / "y.exr")


def write_raw_exr(path, image):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {c: np.ascontiguousarray(image[..., i]) for i, c in enumerate("RGB")}) as f:
        f.write(str(path))


def test_nan_inf_and_negative_radiance_are_refused_on_read(tmp_path):
    image = hdr_image()
    image[0, 0, 1] = np.nan
    image[1, 2, 0] = np.inf
    write_raw_exr(tmp_path / "nan.exr", image)
    with pytest.raises(InputError, match=r"nan\.exr: 2 pixel\(s\) hold NaN or infinite"):
        envmap.read_envmap(tmp_path / "nan.exr")
    image = hdr_image()
    image[3, 3] = -1.0
    write_raw_exr(tmp_path / "neg.exr", image)
    with pytest.raises(InputError, match=r"neg\.exr: 1 pixel\(s\) hold negative radiance"):
        envmap.read_envmap(tmp_path / "neg.exr")


def test_bad_images_are_refused_on_write(tmp_path):
    image = hdr_image()
    image[0, :3, 0] = np.nan
    with pytest.raises(InputError, match=r"out\.exr \(image to write\): 3 pixel\(s\) hold NaN"):
        envmap.write_envmap(tmp_path / "out.exr", image)
    with pytest.raises(InputError, match=r"out\.hdr .*negative"):
        envmap.write_envmap(tmp_path / "out.hdr", -hdr_image())
    with pytest.raises(InputError, match=r"out\.exr .*shape \(16, 32\)"):
        envmap.write_envmap(tmp_path / "out.exr", np.ones((16, 32), dtype=np.float32))
    with pytest.raises(InputError, match=r"4 channel"):
        envmap.write_envmap(tmp_path / "out.exr", np.ones((16, 32, 4), dtype=np.float32))
    assert not (tmp_path / "out.exr").exists()
