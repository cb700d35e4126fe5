"""A galvo controller on a serial line (USB serial adapter) that also drives the laser and the camera trigger.

``SerialGalvo`` and ``SerialLaser`` share one connection per port (``connection.py``); the protocol is in
``protocol.py`` and docs/serial-protocol.md; ``emulator.py`` emulates the controller on a pseudo-terminal.
The plugins (``plugin.py``) are found through the entry points ``serial-galvo`` and ``serial-laser``.
"""

from .connection import CommandInterrupted, ControllerRefused
from .driver import GalvoStatus, SerialGalvo, SerialLaser

__all__ = ["CommandInterrupted", "ControllerRefused", "GalvoStatus", "SerialGalvo", "SerialLaser"]
