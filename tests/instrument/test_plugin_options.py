"""A plugin's options: plain descriptions (third-party plugins) or OptionSpec with a default and choices."""

from __future__ import annotations

import pytest

from dualstage.instrument.plugin import OptionSpec, PluginKind, PluginSpec, option_specs


def test_plain_descriptions_are_still_accepted():
    spec = PluginSpec("lamp", PluginKind.LASER, "1", "a lamp", lambda options: None, {"colour": "its colour"})
    assert spec.option_specs == {"colour": OptionSpec("its colour")}
    assert spec.option_specs["colour"].problem("any thing") is None
    both = option_specs({"a": "text", "b": OptionSpec("n", default=3)})
    assert both["a"] == OptionSpec("text") and both["b"].default == 3


@pytest.mark.parametrize(
    ("spec", "value", "problem"),
    [
        (OptionSpec("seed", default=0), 12, None),
        (OptionSpec("seed", default=0), "12", None),  # as --option seed=12 gives it
        (OptionSpec("seed", default=0), 1.5, "must be an integer, not 1.5"),
        (OptionSpec("seed", default=0), "x", "must be an integer, not x"),
        (OptionSpec("seed", default=0), True, "must be an integer, not true"),
        (OptionSpec("timeout", default=2.0), "0.5", None),
        (OptionSpec("timeout", default=2.0), "soon", "must be a number, not soon"),
        (OptionSpec("realtime", default=False), "true", None),
        (OptionSpec("realtime", default=False), 3, "must be true or false, not 3"),
        (OptionSpec("realtime", default=False, choices=(False, True)), True, None),
        (OptionSpec("scene", default="a", choices=("a", "b")), "b", None),
        (OptionSpec("scene", default="a", choices=("a", "b")), "c", "must be one of a, b, not c"),
        (OptionSpec("source", default="0"), 3, None),  # a text default: any value
    ],
)
def test_a_value_is_checked_against_the_default_type_and_the_choices(spec, value, problem):
    assert spec.problem(value) == problem
