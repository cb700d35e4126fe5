"""The plugin author's guide (docs/plugins.md) holds a complete third-party plugin: install exactly that code
with pip, load it through the registry, run the guide's usage snippet, and see it in `dualstage plugins`.

The guide marks each file of the example with a line ``<!-- example: FILE -->`` before its fenced block.
"""

import base64
import email.parser
import hashlib
import importlib
import importlib.util
import os
import re
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

from dualstage.instrument.devices import Galvo
from dualstage.instrument.errors import OutOfLimits
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry, discover

GUIDE = Path(__file__).parents[2] / "docs" / "plugins.md"
DUALSTAGE = Path(sys.executable).with_name("dualstage")
EXAMPLE = re.compile(r"^<!-- example: (\S+) -->\n```[a-z]*\n(.*?)^```$", re.MULTILINE | re.DOTALL)


def guide_examples():
    """``{file name: text}`` of the marked code blocks of the guide, in order."""
    return dict(EXAMPLE.findall(GUIDE.read_text(encoding="utf-8")))


def _setuptools_builds_wheels():
    if importlib.util.find_spec("wheel") is not None:
        return True
    major, minor = (int(part) for part in metadata.version("setuptools").split(".")[:2])
    return (major, minor) >= (70, 1)  # bdist_wheel moved into setuptools in 70.1


def _wheel_from_egg_info(package, folder):
    """Build a wheel of ``package`` without the ``wheel`` package and without the network.

    ``python -m venv`` seeds setuptools 65.5, which builds wheels only when ``wheel`` is installed, and this
    test must not download it. setuptools' own ``egg_info`` still reads the example's pyproject.toml (name,
    version, entry points, modules); its output, packed as a wheel, is what pip then installs.
    """
    meta = folder / "egg-info"
    meta.mkdir()
    subprocess.run(
        [sys.executable, "-c", "import setuptools; setuptools.setup()", "egg_info", "--egg-base", str(meta)],
        cwd=package,
        check=True,
        capture_output=True,
    )
    (egg_info,) = meta.glob("*.egg-info")
    pkg_info = (egg_info / "PKG-INFO").read_text()
    headers = email.parser.Parser().parsestr(pkg_info)
    stem = f"{re.sub(r'[-_.]+', '_', headers['Name'])}-{headers['Version']}"
    files = {}
    for module in (egg_info / "top_level.txt").read_text().split():
        for path in [package / f"{module}.py", *sorted((package / module).rglob("*.py"))]:
            if path.is_file():
                files[path.relative_to(package).as_posix()] = path.read_bytes()
    dist_info = f"{stem}.dist-info"
    files[f"{dist_info}/METADATA"] = pkg_info.encode()
    files[f"{dist_info}/entry_points.txt"] = (egg_info / "entry_points.txt").read_bytes()
    files[f"{dist_info}/WHEEL"] = (
        b"Wheel-Version: 1.0\nGenerator: dualstage-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    )
    record = [
        f"{name},sha256={base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b'=').decode()},{len(data)}"
        for name, data in files.items()
    ]
    files[f"{dist_info}/RECORD"] = "\n".join([*record, f"{dist_info}/RECORD,,", ""]).encode()
    wheel = folder / f"{stem}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return wheel


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The guide's example package, pip-installed (offline, no dependencies) into a folder of its own."""
    root = tmp_path_factory.mktemp("guide")
    package = root / "dualstage-file-galvo"
    package.mkdir()
    examples = guide_examples()
    for name in ("pyproject.toml", "file_galvo.py"):
        (package / name).write_text(examples[name], encoding="utf-8")
    source = package if _setuptools_builds_wheels() else _wheel_from_egg_info(package, root)
    site = root / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--disable-pip-version-check",
            "--quiet",
            "--target",
            str(site),
            str(source),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return site


@pytest.fixture
def on_path(installed, monkeypatch):
    monkeypatch.syspath_prepend(str(installed))
    yield installed
    sys.modules.pop("file_galvo", None)


def _env(site):
    path = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path}


def test_the_guide_marks_the_whole_example():
    assert list(guide_examples()) == ["pyproject.toml", "file_galvo.py", "try_it.py"]
    assert 'file-galvo = "file_galvo:PLUGIN"' in guide_examples()["pyproject.toml"]


def test_pip_installed_it_as_a_distribution_with_the_entry_point(installed):
    (dist_info,) = installed.glob("dualstage_file_galvo-1.0.0.dist-info")
    assert "file-galvo = file_galvo:PLUGIN" in (dist_info / "entry_points.txt").read_text()
    assert (installed / "file_galvo.py").read_text() == guide_examples()["file_galvo.py"]


def test_discover_lists_it_loaded_as_a_galvo(on_path):
    (info,) = [p for p in discover() if p.name == "file-galvo"]
    assert info.loaded, info.details
    assert info.kind is PluginKind.GALVO
    assert info.version == "1.0.0"
    assert info.distribution == "dualstage-file-galvo"
    assert set(info.spec.options) == {"path", "limit"}


def test_the_registry_creates_a_galvo_that_works(on_path, tmp_path):
    commands = tmp_path / "commands.txt"
    options = {"path": commands, "limit": "1000"}
    galvo = PluginRegistry().create_device("file-galvo", PluginKind.GALVO, options)
    assert isinstance(galvo, Galvo)
    galvo.connect()
    galvo.move(10, -20)
    galvo.wait_settled()
    assert galvo.position() == (10, -20)
    with pytest.raises(OutOfLimits):
        galvo.move(1001, 0)
    galvo.close()
    galvo.close()
    assert commands.read_text() == "move 10 -20\nsettle\n"
    assert galvo.describe()["limits"] == {"x": [-1000, 1000], "y": [-1000, 1000]}


@pytest.mark.parametrize(("options", "named"), [({}, "path"), ({"path": "c.txt", "limit": "x"}, "limit")])
def test_its_bad_options_are_named(on_path, options, named):
    with pytest.raises(ValueError, match=f"option {named}"):
        PluginRegistry().create_device("file-galvo", PluginKind.GALVO, options)


def test_the_guide_usage_snippet_runs_as_shown(installed, tmp_path):
    (tmp_path / "try_it.py").write_text(guide_examples()["try_it.py"])
    result = subprocess.run(
        [sys.executable, "try_it.py"],
        cwd=tmp_path,
        env=_env(installed),
        capture_output=True,
        text=True,
        check=True,
    )
    shown = re.search(  # the plain block right after the snippet
        r"^<!-- example: try_it.py -->\n```python\n.*?^```\n\n```\n(.*?)^```$",
        GUIDE.read_text(encoding="utf-8"),
        re.MULTILINE | re.DOTALL,
    )
    assert result.stdout == shown.group(1)
    assert (tmp_path / "commands.txt").read_text() == "move 120 -40\nsettle\n"


def test_dualstage_plugins_lists_it(installed):
    result = subprocess.run(
        [DUALSTAGE, "plugins"], env=_env(installed), capture_output=True, text=True, check=True
    )
    (row,) = [line for line in result.stdout.splitlines() if line.startswith("file-galvo ")]
    assert row.split()[:5] == ["file-galvo", "galvo", "1.0.0", "loaded", "dualstage-file-galvo"]
