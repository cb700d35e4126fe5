"""``dualstage envmap``: conversions through the real command line, and one-line errors for bad input."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualstage.app.cli.main import main
from dualstage.processing import envmap

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def test_builtin_then_convert_to_every_layout(tmp_path, capsys):
    src = tmp_path / "sky.exr"
    assert main(["envmap", "builtin", "sun-sky?elevation=20", str(src), "--size", "32"]) == 0
    image = envmap.read_envmap(src)
    assert image.shape == (32, 64, 3)
    for layout, shape in [
        ("angular", (40, 40)),
        ("mirrorball", (40, 40)),
        ("cube", (30, 40)),
        ("cube-vertical", (40, 30)),
        ("latlong", (40, 80)),
    ]:
        size = {"cube": 10, "cube-vertical": 10}.get(layout, 40)
        out = tmp_path / f"{layout}.hdr"
        assert main(["envmap", "convert", str(src), str(out), "--to", layout, "--size", str(size)]) == 0
        assert envmap.read_envmap(out).shape == (*shape, 3)
    assert "mirrorball 40 x 40 from latlong" in capsys.readouterr().out


def test_convert_round_trip_keeps_the_light_where_it_is(tmp_path):
    src = tmp_path / "d.exr"
    assert (
        main(
            [
                "envmap",
                "builtin",
                "builtin:directional?angle=8&elevation=0&azimuth=0",
                str(src),
                "--size",
                "64",
            ]
        )
        == 0
    )
    ang = tmp_path / "a.exr"
    assert main(["envmap", "convert", str(src), str(ang), "--to", "angular", "--size", "64"]) == 0
    back = tmp_path / "b.exr"
    assert (
        main(
            ["envmap", "convert", str(ang), str(back), "--to", "latlong", "--from", "angular", "--size", "64"]
        )
        == 0
    )
    image = envmap.read_envmap(back)
    row, col = np.unravel_index(np.argmax(image[..., 0]), image.shape[:2])
    d = envmap.pixel_to_direction("latlong", image.shape, row + 0.5, col + 0.5)
    assert d[0] > np.cos(np.radians(4))  # still at +x


def test_rotate_yaw_90_moves_plus_x_to_plus_y(tmp_path):
    src = tmp_path / "d.exr"
    main(["envmap", "builtin", "directional?angle=8&elevation=0&azimuth=0", str(src), "--size", "64"])
    out = tmp_path / "r.exr"
    assert main(["envmap", "convert", str(src), str(out), "--to", "latlong", "--rotate", "90,0,0"]) == 0
    image = envmap.read_envmap(out)
    row, col = np.unravel_index(np.argmax(image[..., 0]), image.shape[:2])
    d = envmap.pixel_to_direction("latlong", image.shape, row + 0.5, col + 0.5)
    assert d[1] > np.cos(np.radians(4))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["envmap", "convert", "{tmp}/missing.exr", "{tmp}/o.exr", "--to", "cube"],
            "missing.exr: no such file",
        ),
        (["envmap", "convert", "{tmp}/sq.exr", "{tmp}/o.exr", "--to", "cube"], "--from angular|mirrorball"),
        (
            [
                "envmap",
                "convert",
                "{tmp}/sq.exr",
                "{tmp}/o.exr",
                "--to",
                "cube",
                "--from",
                "angular",
                "--rotate",
                "a,b",
            ],
            "--rotate: expected YAW,PITCH,ROLL",
        ),
        (
            ["envmap", "convert", "{tmp}/sq.exr", "{tmp}/o.tif", "--to", "cube", "--from", "angular"],
            "cannot write",
        ),
        (["envmap", "builtin", "moon", "{tmp}/o.exr"], "unknown built-in environment map 'moon'"),
        (["envmap", "builtin", "white", "{tmp}/nodir/o.exr"], "does not exist"),
    ],
)
def test_bad_input_is_one_line_on_stderr(tmp_path, capsys, argv, message):
    envmap.write_envmap(tmp_path / "sq.exr", np.ones((8, 8, 3), np.float32))
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_subprocess_error_exit_and_success(tmp_path):
    envmap.write_envmap(tmp_path / "sq.exr", np.ones((8, 8, 3), np.float32))
    bad = subprocess.run(
        [
            str(DUALSTAGE),
            "envmap",
            "convert",
            str(tmp_path / "sq.exr"),
            str(tmp_path / "o.exr"),
            "--to",
            "latlong",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bad.returncode == 2
    assert bad.stderr.startswith("dualstage envmap: error: ") and bad.stderr.count("\n") == 1
    assert "angular map or a mirror ball" in bad.stderr
    good = subprocess.run(
        [
            str(DUALSTAGE),
            "envmap",
            "convert",
            str(tmp_path / "sq.exr"),
            str(tmp_path / "o.exr"),
            "--to",
            "latlong",
            "--from",
            "mirrorball",
            "--size",
            "8",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert good.returncode == 0, good.stderr
    np.testing.assert_allclose(envmap.read_envmap(tmp_path / "o.exr"), 1.0, rtol=5e-3)


def test_help_lists_the_actions(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["envmap", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "convert" in out and "builtin" in out
