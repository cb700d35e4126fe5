"""A normal (non-editable) install carries every code folder under the dualstage namespace."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_holds_every_package_under_the_namespace(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--wheel-dir", str(tmp_path), str(ROOT)],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("dualstage-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = (
        "app",
        "app/cli",
        "app/preview",
        "instrument",
        "processing",
        "processing/envmap",
        "plugins",
        "resources",
    )
    for package in packages:
        assert f"dualstage/{package}/__init__.py" in names, package
    assert not any(name.startswith(("app/", "processing/", "tests/")) for name in names)
    # the preview's shaders are package data, read with importlib.resources
    assert {"dualstage/resources/shaders/gather.frag", "dualstage/resources/shaders/fullscreen.vert"} <= names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "dualstage = dualstage.app.cli.main:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
