"""``dualstage-serial-emulator`` (or ``python -m ...pty_emulator``): trying the driver without hardware."""

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dualstage.plugins.serial_controller.galvo import SerialGalvo

EMULATOR = ["-m", "dualstage.plugins.serial_controller.pty_emulator", "--serial", "CLI42"]
#: The installed command (a console script beside the interpreter).
COMMAND = Path(sys.executable).with_name("dualstage-serial-emulator")
# Starts the emulator ignoring SIGINT, as a child of a shell's `&` (no job control) or of a parent that
# ignores Ctrl-C does; Python then leaves SIGINT ignored unless the program installs its own handler.
IGNORING_SIGINT = [
    "-c",
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])",
]


@pytest.mark.parametrize(
    ("stop", "inherited"),
    [(signal.SIGINT, []), (signal.SIGINT, IGNORING_SIGINT), (signal.SIGTERM, []), (signal.SIGTERM, None)],
    ids=["ctrl-c", "ctrl-c-when-started-ignoring-it", "kill", "the-installed-command"],
)
def test_emulator_serves_until_stopped_and_removes_its_link(tmp_path: Path, stop, inherited) -> None:
    link = tmp_path / "ttyGALVO"
    installed = [str(COMMAND), "--serial", "CLI42"]
    command = installed if inherited is None else [sys.executable, *inherited, *EMULATOR]
    process = subprocess.Popen(
        [*command, "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = process.stdout.readline()
        assert "serial galvo controller emulator" in first
        port = first.rsplit(" on ", 1)[1].strip()
        assert link.resolve() == Path(port).resolve()
        galvo = SerialGalvo(str(link), timeout=1.0)
        galvo.connect()
        try:
            assert galvo.describe()["serial_number"] == "CLI42"
            galvo.move(5, 6)
            galvo.wait_settled()
            assert galvo.position() == (5, 6)
        finally:
            galvo.close()
        process.send_signal(stop)
        process.wait(timeout=30)  # generous: on a loaded machine the interpreter can take seconds to exit
        out, err = process.stdout.read(), process.stderr.read()  # not communicate(): readline buffered some
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stdout.close()
        process.stderr.close()
    assert process.returncode == 0, err
    assert "port=" in out
    assert not link.is_symlink()  # a stopped emulator leaves no dangling port name behind
