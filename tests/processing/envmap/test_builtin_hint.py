"""A built-in map's name without its prefix gets a hint, not a puzzling file error."""

import pytest

from dualstage.processing.envmap import load_envmap
from dualstage.processing.errors import InputError


def test_builtin_name_without_prefix_says_how_to_write_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match="no such file; the built-in map is written builtin:sun-sky"):
        load_envmap("sun-sky")
