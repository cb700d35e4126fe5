"""``python -m dualstage.plugins.serial_galvo.emulator``: a user's way to try the driver without hardware."""

import signal
import subprocess
import sys

from dualstage.plugins.serial_galvo.galvo import SerialGalvo


def test_emulator_serves_until_ctrl_c():
    process = subprocess.Popen(
        [sys.executable, "-m", "dualstage.plugins.serial_galvo.emulator", "--serial", "CLI42"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = process.stdout.readline()
        assert "serial galvo controller emulator" in first
        port = first.rsplit(" on ", 1)[1].strip()
        galvo = SerialGalvo(port, timeout=1.0)
        galvo.connect()
        try:
            assert galvo.describe()["serial_number"] == "CLI42"
            galvo.move(5, 6)
            galvo.wait_settled()
            assert galvo.position() == (5, 6)
        finally:
            galvo.close()
        process.send_signal(signal.SIGINT)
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
