"""A galvo controller on a serial line (USB serial adapter) that also drives the laser and the camera trigger.

``SerialGalvo`` (``galvo.py``) and ``SerialLaser`` (``laser.py``), both ``SerialDevice``s (``device.py``),
share one connection per port (``connection.py``) over a framed serial line (``line.py``); the protocol is in
``protocol.py`` and docs/serial-protocol.md; ``pty_emulator.py`` emulates the controller on a pseudo-terminal.
The plugins (``plugin.py``) are found through the entry points ``serial-galvo`` and ``serial-laser``.
"""

from .connection import CommandInterrupted, ControllerRefused
from .galvo import GalvoStatus, SerialGalvo
from .laser import SerialLaser

__all__ = ["CommandInterrupted", "ControllerRefused", "GalvoStatus", "SerialGalvo", "SerialLaser"]
