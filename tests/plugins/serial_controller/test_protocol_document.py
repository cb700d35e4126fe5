"""docs/serial-protocol.md is the specification: its example session must be what the emulated controller
says, and its tables must name every command and error code."""

import re
from pathlib import Path

import pytest

from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.protocol import ErrorCode, Verb, unframe

DOC = Path(__file__).resolve().parents[3] / "docs" / "serial-protocol.md"
LINE = re.compile(r"^\s*(?:(?P<ms>\d+\.\d+)\s+)?(?P<dir>[<>]) (?P<line>.+)$")


def _session():
    text = DOC.read_text(encoding="utf-8")
    block = text.split("## Example session", 1)[1].split("```text\n", 1)[1].split("```", 1)[0]
    return [LINE.match(row) for row in block.splitlines() if row.strip() and not row.startswith("#")]


class Clock:
    now = 0.0

    def __call__(self):
        return self.now


def test_example_session_is_what_the_controller_says():
    rows = _session()
    assert len(rows) > 30
    assert all(rows), "every session row is a timed '>' line or a '<' line"
    clock = Clock()
    controller = EmulatedController(ControllerSpec(slew_rate=1e6), clock=clock)
    expected_reply = None
    for row in rows:
        line = row["line"].encode() + b"\n"
        if row["dir"] == ">":
            assert expected_reply is None, "each command has its reply"
            clock.now = float(row["ms"]) / 1000
            expected_reply = controller.handle_line(line)
        elif expected_reply is not None:
            assert line == expected_reply
            expected_reply = None
        else:  # unsolicited: the boot line
            assert line == controller.reset().lstrip(b"\n")
    assert expected_reply is None


def test_example_session_lines_are_framed():
    damaged = 0
    for row in _session():
        try:
            unframe(row["line"].encode())
        except ValueError:
            damaged += 1
    assert damaged == 1  # the one the session sends with a bad checksum on purpose


@pytest.mark.parametrize("verb", list(Verb))
def test_every_command_is_documented(verb):
    assert f"| `{verb.value}` |" in DOC.read_text(encoding="utf-8")


@pytest.mark.parametrize("code", list(ErrorCode))
def test_every_error_code_is_documented(code):
    assert f"| {code.value} | {code.label} |" in DOC.read_text(encoding="utf-8")
