"""A normal (non-editable) install carries every code folder under the dualstage namespace, with its package
data, and building it is quiet."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(the wheel's path, what the build printed): one verbose build, so the backend's warnings show."""
    folder = tmp_path_factory.mktemp("wheel")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--wheel-dir", str(folder), str(ROOT)],
        check=True,
        capture_output=True,
        text=True,
    )
    (wheel,) = folder.glob("dualstage-*.whl")
    return wheel, result.stdout + result.stderr


def test_wheel_holds_every_package_under_the_namespace(built):
    wheel, _ = built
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


def test_every_resource_file_is_installed(built):
    wheel, _ = built
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {
        f"dualstage/{path.relative_to(ROOT).as_posix()}"
        for path in (ROOT / "resources").rglob("*")
        if path.is_file() and "__pycache__" not in path.parts
    }
    assert shipped <= names, sorted(shipped - names)  # the compute shaders (*.comp) too


def test_the_build_warns_of_no_package_missing_from_the_configuration(built):
    _, output = built
    assert "absent from the `packages` configuration" not in output
    assert "BuildBackendWarning: Package" not in output
