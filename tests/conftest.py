"""Fixtures shared across the test folders."""

import importlib
import sys
import textwrap

import pytest

from dualstage.instrument.plugin import ENTRY_POINT_GROUP


@pytest.fixture
def install_distribution(tmp_path, monkeypatch):
    """``install_distribution(name, modules, entry_points, version="1.0")`` -> the folder it installed into.

    Writes a real distribution: the modules (``{"module_name": "source"}``) and a ``*.dist-info`` folder with
    METADATA and ``entry_points.txt`` (``{"plugin-name": "module:ATTRIBUTE"}`` in ``dualstage.plugins``),
    into one folder put first on ``sys.path``, where ``importlib.metadata`` finds it as it finds any installed
    package. Subprocesses see it through ``PYTHONPATH``. The modules are forgotten after the test.
    """
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    written = []

    def install(name, modules, entry_points, version="1.0"):
        for module, source in modules.items():
            (site / f"{module}.py").write_text(textwrap.dedent(source))
            written.append(module)
        dist_info = site / f"{name.replace('-', '_')}-{version}.dist-info"
        dist_info.mkdir()
        (dist_info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
        lines = "".join(f"{plugin} = {target}\n" for plugin, target in entry_points.items())
        (dist_info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{lines}")
        importlib.invalidate_caches()
        return site

    yield install
    for module in written:
        sys.modules.pop(module, None)
