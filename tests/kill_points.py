"""Kill -9 a scanning subprocess once its journal lists enough blocks (a helper module, not a test)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def kill_after_blocks(
    process: subprocess.Popen[bytes], dataset: Path, blocks: int, *, timeout: float = 60
) -> None:
    """SIGKILL ``process`` as soon as ``dataset``'s journal has ``blocks`` block lines (or it has ended, or
    ``timeout`` seconds passed); asserts that the kill is what ended it."""
    journal = dataset / "journal.jsonl"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        lines = journal.read_text().splitlines() if journal.exists() else []
        if sum('"block"' in line for line in lines) >= blocks:
            break
        time.sleep(0.002)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(10)
    assert process.returncode == -signal.SIGKILL
