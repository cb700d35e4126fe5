"""The serial galvo controller emulated on a pseudo-terminal: try the driver without hardware, and test it.

``python -m dualstage.plugins.serial_controller.pty_emulator`` opens a pty, prints the port to give the driver
(``port=/dev/pts/N``) and serves until Ctrl-C. In tests, ``ControllerEmulator`` runs the same controller in
a thread on the master side of a pty while the driver opens the slave side through pyserial, exactly as it
opens a USB serial adapter. Its fault hooks make the next reply go wrong the ways a serial line does, reset
the controller, or pull the cable out (and plug it back in, behind a stable ``link`` path like udev's
``/dev/serial/by-id``).

Not runtime code: nothing in dualstage imports this module (the `dualstage-serial-emulator` command runs it).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import select
import signal
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from .controller_model import ControllerSpec, EmulatedController
from .protocol import MAX_LINE, Command, ErrorCode, ProtocolError, format_error, parse_command


@dataclass
class _ReplyFault:
    kind: str  # corrupt, split, delay, drop, garbage
    verb: str | None  # the command whose reply it hits; None: the next reply
    pieces: int = 1
    delay: float = 0.0
    data: bytes = b""


def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing, no CR/LF translation: a plain byte pipe
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def _corrupt(line: bytes) -> bytes:
    """``line`` with a checksum that does not match its body."""
    body, _, digits = line.rstrip(b"\n").rpartition(b"*")
    wrong = int(digits, 16) ^ 0x5A
    return b"%s*%02X\n" % (body, wrong)


class ControllerEmulator:
    """An ``EmulatedController`` served over a pty by a thread; a context manager (start/stop).

    Parameters
    ----------
    controller : EmulatedController, optional
        The controller to serve (a default one if not given); tests inspect it (position, triggers, laser).
    link : path, optional
        A symbolic link to create to the pty's slave side; ``port`` is then this path, and ``replug``
        re-points it at a fresh pty (a USB adapter re-enumerating).
    """

    def __init__(
        self, controller: EmulatedController | None = None, *, link: str | os.PathLike[str] | None = None
    ):
        self.controller = controller or EmulatedController()
        self._link = Path(link) if link is not None else None
        self._lock = threading.Lock()
        self._faults: list[_ReplyFault] = []
        self._refusals: list[tuple[str, ErrorCode, str]] = []
        self._resets_pending = 0
        self._commands: list[Command] = []
        self._actions: deque[Callable[[], None]] = deque()
        self._outgoing: deque[tuple[float, bytes]] = deque()  # (not before, bytes): written in order
        self._rx = bytearray()
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.error: BaseException | None = None
        self._master: int | None
        self._slave: int | None
        self._master, self._slave, self._tty = _open_pty()
        self._wake_r, self._wake_w = os.pipe()
        if self._link is not None:
            self._point_link()

    @property
    def port(self) -> str:
        """What to give the driver as its port: the link if there is one, else the pty's slave device."""
        return str(self._link) if self._link is not None else self._tty

    def _point_link(self) -> None:
        assert self._link is not None
        fresh = self._link.with_name(self._link.name + ".new")
        fresh.unlink(missing_ok=True)
        fresh.symlink_to(self._tty)
        fresh.replace(self._link)  # atomic: the driver never sees the link missing mid-replug

    # Life cycle ----------------------------------------------------------------------------------------

    def start(self) -> ControllerEmulator:
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="serial-galvo-emulator", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the pty; re-raises what the thread died of, if it did. Idempotent."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stopping = True
            os.write(self._wake_w, b"x")
            thread.join(timeout=5.0)
        if self._wake_w >= 0:
            for fd in (self._wake_r, self._wake_w):
                os.close(fd)
            self._wake_r = self._wake_w = -1
        self._close_pty()
        error, self.error = self.error, None
        if error is not None:
            raise RuntimeError("the emulator thread failed") from error

    def __enter__(self) -> ControllerEmulator:
        return self.start()

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def _close_pty(self, *, unlink: bool = True) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        if unlink and self._link is not None:
            self._link.unlink(missing_ok=True)

    def _call(self, action: Callable[[], None]) -> None:
        """Run ``action`` in the serving thread (it owns the pty), or here if the thread is not running."""
        if self._thread is None:
            action()
            return
        done = threading.Event()

        def run() -> None:
            try:
                action()
            finally:
                done.set()

        with self._lock:
            self._actions.append(run)
        os.write(self._wake_w, b"x")
        if not done.wait(timeout=5.0):
            raise RuntimeError("the emulator thread did not respond")

    # Serving -------------------------------------------------------------------------------------------

    def _serve(self) -> None:
        try:
            while not self._stopping:
                with self._lock:
                    actions = list(self._actions)
                    self._actions.clear()
                for action in actions:
                    action()
                wait = self._flush()
                fds = [self._wake_r] if self._master is None else [self._wake_r, self._master]
                readable, _, _ = select.select(fds, [], [], wait)
                if self._wake_r in readable:
                    os.read(self._wake_r, 4096)
                if self._master is not None and self._master in readable:
                    self._receive()
        except BaseException as exc:  # reported by stop(), so that a test sees it
            self.error = exc

    def _receive(self) -> None:
        assert self._master is not None
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return
        self._rx += data
        while (end := self._rx.find(b"\n")) >= 0:
            line = bytes(self._rx[:end])
            del self._rx[: end + 1]
            self._on_line(line.rstrip(b"\r"))
        if len(self._rx) >= MAX_LINE:
            self._rx.clear()
            self._outgoing.append(
                (time.monotonic(), format_error(None, ErrorCode.BAD_ARGUMENT, "line too long"))
            )

    def _on_line(self, line: bytes) -> None:
        if not line:
            return
        try:
            command: Command | None = parse_command(line)
        except ProtocolError:
            command = None
        with self._lock:
            reset = command is not None and self._resets_pending > 0
            if reset:
                self._resets_pending -= 1
            elif command is not None:
                self._commands.append(command)
            refusal = self._take_refusal(command)
            fault = None if reset else self._take_fault(command)
        if reset:
            self._reset()
            return
        if command is not None and refusal is not None:
            reply: bytes | None = format_error(command.seq, refusal[0], refusal[1])
        else:
            reply = self.controller.handle_line(line)
        if reply is not None:
            self._send(reply, fault)

    def _take_refusal(self, command: Command | None) -> tuple[ErrorCode, str] | None:
        for i, (verb, code, text) in enumerate(self._refusals):
            if command is not None and command.verb == verb:
                del self._refusals[i]
                return code, text
        return None

    def _take_fault(self, command: Command | None) -> _ReplyFault | None:
        for i, fault in enumerate(self._faults):
            if fault.verb is None or (command is not None and command.verb == fault.verb):
                return self._faults.pop(i)
        return None

    def _send(self, reply: bytes, fault: _ReplyFault | None) -> None:
        now = time.monotonic()
        if fault is None:
            self._outgoing.append((now, reply))
        elif fault.kind == "corrupt":
            self._outgoing.append((now, _corrupt(reply)))
        elif fault.kind == "garbage":
            self._outgoing.extend(((now, fault.data), (now, reply)))
        elif fault.kind == "delay":
            self._outgoing.append((now + fault.delay, reply))
        elif fault.kind == "split":
            size = math.ceil(len(reply) / fault.pieces)
            for i in range(fault.pieces):
                self._outgoing.append((now + i * fault.delay, reply[i * size : (i + 1) * size]))
        # "drop": nothing goes out

    def _flush(self) -> float | None:
        """Write what is due, in order; the seconds until the next piece is due, or None."""
        while self._outgoing:
            due, data = self._outgoing[0]
            wait = due - time.monotonic()
            if wait > 0:
                return wait
            if self._master is None:
                self._outgoing.clear()
                break
            try:
                written = os.write(self._master, data)
            except BlockingIOError:  # the driver is not reading: try again shortly
                return 0.005
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                self._outgoing.clear()
                break
            if written < len(data):
                self._outgoing[0] = (due, data[written:])
                return 0.005
            self._outgoing.popleft()
        return None

    def _reset(self) -> None:
        self._rx.clear()
        self._outgoing.clear()  # a reset cuts off whatever was being sent
        self._outgoing.append((time.monotonic(), self.controller.reset()))

    # What tests look at --------------------------------------------------------------------------------

    def commands(self, verb: str | None = None) -> list[Command]:
        """The valid commands received so far (of one verb, if given), oldest first."""
        with self._lock:
            return [c for c in self._commands if verb is None or c.verb == verb]

    # Fault hooks ---------------------------------------------------------------------------------------

    def _add_fault(self, fault: _ReplyFault) -> None:
        with self._lock:
            self._faults.append(fault)

    def corrupt_next_reply(self, verb: str | None = None) -> None:
        """Send the next reply (to ``verb``, if given) with a wrong checksum."""
        self._add_fault(_ReplyFault("corrupt", verb))

    def split_next_reply(self, pieces: int = 3, delay: float = 0.02, verb: str | None = None) -> None:
        """Send the next reply in ``pieces`` writes, ``delay`` seconds apart."""
        self._add_fault(_ReplyFault("split", verb, pieces=pieces, delay=delay))

    def delay_next_reply(self, seconds: float, verb: str | None = None) -> None:
        """Hold the next reply back ``seconds`` (and, as a busy controller would, the replies after it)."""
        self._add_fault(_ReplyFault("delay", verb, delay=seconds))

    def drop_next_reply(self, verb: str | None = None) -> None:
        """Execute the next command but send no reply."""
        self._add_fault(_ReplyFault("drop", verb))

    def garbage_before_next_reply(self, data: bytes = b"\x00\xfe#~noise\n", verb: str | None = None) -> None:
        """Send ``data`` (line noise) just before the next reply."""
        self._add_fault(_ReplyFault("garbage", verb, data=data))

    def send_garbage(self, data: bytes = b"\x00\xfe#~noise\n") -> None:
        """Send ``data`` now, unasked."""
        self._call(lambda: self._outgoing.append((time.monotonic(), data)))

    def refuse_next(self, verb: str, code: ErrorCode, text: str = "refused by the emulator") -> None:
        """Answer the next ``verb`` command with error ``code`` instead of executing it."""
        with self._lock:
            self._refusals.append((verb, code, text))

    def reset(self) -> None:
        """Reset the controller now: it forgets its state and sends the boot line."""
        self._call(self._reset)

    def reset_on_next_command(self, times: int = 1) -> None:
        """Reset instead of executing each of the next ``times`` commands."""
        with self._lock:
            self._resets_pending += times

    def set_interlock(self, closed: bool) -> None:
        self.controller.set_interlock(closed)

    def hang_up(self) -> None:
        """Pull the cable: close the pty (the driver's reads fail) and remove the link."""
        self._call(self._close_pty)

    def replug(self) -> None:
        """Pull the cable and plug it back in: a fresh pty behind the same ``link``; the controller keeps its
        state."""
        if self._link is None:
            raise ValueError("replug needs an emulator made with link=PATH")

        def action() -> None:
            self._close_pty(unlink=False)
            self._rx.clear()
            self._outgoing.clear()
            self._master, self._slave, self._tty = _open_pty()
            self._point_link()

        self._call(action)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _stop_on_signals() -> None:
    """Make Ctrl-C (SIGINT) and ``kill`` (SIGTERM) stop the emulator the same clean way.

    Explicitly, because a process inherits an ignored SIGINT (a shell's ``&`` without job control, or a
    parent that ignores it), and Python then leaves it ignored: the emulator would serve on after Ctrl-C.
    SIGTERM, by default, would kill it without removing its ``--link``.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)


def main(argv: Sequence[str] | None = None) -> int:
    """Serve an emulated controller on a new pty until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog="python -m dualstage.plugins.serial_controller.pty_emulator",
        description="Emulate a serial galvo controller (galvo, trigger output, laser) on a pseudo-terminal.",
    )
    parser.add_argument("--link", help="also make this symbolic link to the pty (a stable port name)")
    parser.add_argument("--serial", default=ControllerSpec.serial, help="serial number to report")
    parser.add_argument("--max-power", type=float, default=ControllerSpec.max_power, help="laser maximum, W")
    parser.add_argument(
        "--slew-rate", type=float, default=ControllerSpec.slew_rate, help="mirror speed, command units/s"
    )
    parser.add_argument("--interlock-open", action="store_true", help="start with the interlock open")
    args = parser.parse_args(argv)
    spec = ControllerSpec(serial=args.serial, max_power=args.max_power, slew_rate=args.slew_rate)
    controller = EmulatedController(spec)
    controller.set_interlock(not args.interlock_open)
    _stop_on_signals()
    with ControllerEmulator(controller, link=args.link) as emulator:
        print(f"serial galvo controller emulator ({spec.model}, serial {spec.serial}) on {emulator.port}")
        print(f"give the serial-galvo and serial-laser plugins the option port={emulator.port}")
        print("Ctrl-C stops it", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            while emulator.error is None:
                time.sleep(0.2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
