"""The serial galvo controller's line protocol: framing, checksum, commands, replies, error codes. No I/O.

``docs/serial-protocol.md`` is the specification; this module is its executable form, shared by the driver and
the emulator so that the two cannot drift apart.

A line is ``BODY*HH\\n``: ``BODY`` printable ASCII, ``HH`` two hexadecimal digits, the XOR of every byte of
``BODY`` (NMEA 0183's checksum). A command body is ``SEQ VERB ARG...``; a reply echoes ``SEQ`` and is
``SEQ OK FIELD...`` or ``SEQ ERR CODE TEXT``; the controller's only unsolicited line is ``! BOOT ...``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

#: Version of the protocol this module speaks (docs/serial-protocol.md).
PROTOCOL_VERSION = 1
#: Longest line either side sends or accepts, in bytes, the terminating newline included.
MAX_LINE = 160
#: Most waveform points one ``PTS`` line carries.
POINTS_PER_LINE = 8
#: Sequence numbers run 0 .. SEQ_MODULUS - 1 and wrap.
SEQ_MODULUS = 65536
#: The sequence field of an unsolicited line, and of a reply to a line whose sequence could not be read.
UNSOLICITED = "!"
UNKNOWN_SEQ = "?"
#: Resolution of laser power on the wire, watts (four decimals).
POWER_RESOLUTION = 1e-4


class ProtocolError(ValueError):
    """A line that is not a valid frame, command or reply."""


class ChecksumError(ProtocolError):
    """A line whose checksum does not match its body (or that has none)."""


class RangeError(ValueError):
    """A well-formed value outside its allowed range (the controller answers ``OUT_OF_RANGE``)."""


class ErrorCode(IntEnum):
    """The controller's error codes (``SEQ ERR CODE TEXT``)."""

    BAD_CHECKSUM = 1
    UNKNOWN_COMMAND = 2
    BAD_ARGUMENT = 3
    OUT_OF_RANGE = 4
    INTERLOCK_OPEN = 5
    BUSY = 6
    NOT_ARMED = 7

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", " ")


def error_label(code: int) -> str:
    """Words for ``code``, also for codes a newer firmware may add."""
    try:
        return ErrorCode(code).label
    except ValueError:
        return f"error {code}"


class ControllerState(StrEnum):
    """What ``STA`` reports the mirrors are doing (a running waveform wins over a move, a move over armed)."""

    IDLE = "IDLE"
    MOVING = "MOVING"
    ARMED = "ARMED"
    RUNNING = "RUNNING"


class RunState(StrEnum):
    """What ``PRG`` reports of the waveform's last run."""

    IDLE = "IDLE"  # loaded (or none), not started since
    RUNNING = "RUNNING"
    DONE = "DONE"  # played to its last point
    STOPPED = "STOPPED"  # stopped early by STP


class Verb(StrEnum):
    """The commands (docs/serial-protocol.md has their arguments and replies)."""

    IDN = "IDN"  # identify
    CAP = "CAP"  # capabilities
    MOV = "MOV"  # move
    POS = "POS"  # read-back position
    STA = "STA"  # status
    WAV = "WAV"  # declare a waveform
    PTS = "PTS"  # waveform points
    RUN = "RUN"  # start the armed waveform
    PRG = "PRG"  # waveform progress
    STP = "STP"  # stop the waveform
    TRG = "TRG"  # one camera trigger pulse
    LAS = "LAS"  # laser emission on/off
    PWR = "PWR"  # laser power
    ILK = "ILK"  # interlock state


def checksum(body: bytes) -> int:
    """The XOR of every byte of ``body``."""
    value = 0
    for byte in body:
        value ^= byte
    return value


def frame(body: str) -> bytes:
    """``body`` as a line on the wire: ``BODY*HH\\n``."""
    data = body.encode("ascii")
    line = b"%s*%02X\n" % (data, checksum(data))
    if len(line) > MAX_LINE:
        raise ProtocolError(f"line of {len(line)} bytes exceeds {MAX_LINE}")
    return line


def unframe(line: bytes) -> str:
    """The body of one received line (newline optional); ``ChecksumError``/``ProtocolError`` if malformed."""
    line = line.rstrip(b"\r\n")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise ChecksumError("no *HH checksum at the end of the line")
    body, digits = line[:star], line[star + 1 :]
    if not all(c in b"0123456789abcdefABCDEF" for c in digits):
        raise ChecksumError(f"checksum {digits!r} is not two hexadecimal digits")
    if checksum(body) != int(digits, 16):
        raise ChecksumError(f"checksum {digits.decode()} does not match (expected {checksum(body):02X})")
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as exc:
        raise ProtocolError("line is not ASCII") from exc
    if not text.isprintable() or not text:
        raise ProtocolError("line holds control characters or nothing")
    return text


def peek_seq(line: bytes) -> int | None:
    """The sequence number a line starts with, or None; read even when the rest is damaged."""
    head = line.split(b" ", 1)[0]
    if head.isdigit() and len(head) <= 5 and int(head) < SEQ_MODULUS:
        return int(head)
    return None


def _seq(token: str) -> int:
    if not token.isdigit() or int(token) >= SEQ_MODULUS:
        raise ProtocolError(f"sequence number {token!r} is not in 0..{SEQ_MODULUS - 1}")
    return int(token)


@dataclass(frozen=True)
class Command:
    """One command: ``seq`` echoed by the reply, ``verb`` (a ``Verb``) and its arguments as text."""

    seq: int
    verb: str
    args: tuple[str, ...] = ()

    def encode(self) -> bytes:
        return frame(" ".join((str(self.seq), self.verb, *self.args)))


def parse_command(line: bytes) -> Command:
    """A received command line; ``ProtocolError`` if malformed (``ChecksumError`` for a bad checksum)."""
    tokens = unframe(line).split(" ")
    if len(tokens) < 2 or "" in tokens:
        raise ProtocolError("a command is SEQ VERB [ARG ...] separated by single spaces")
    return Command(_seq(tokens[0]), tokens[1], tuple(tokens[2:]))


@dataclass(frozen=True)
class Reply:
    """``SEQ OK FIELD...``: the command ``seq`` succeeded; ``fields`` as text."""

    seq: int
    fields: tuple[str, ...] = ()


@dataclass(frozen=True)
class ErrorReply:
    """``SEQ ERR CODE TEXT``; ``seq`` is None when the controller could not read the command's sequence."""

    seq: int | None
    code: int
    text: str


@dataclass(frozen=True)
class Boot:
    """``! BOOT MODEL FIRMWARE SERIAL BOOTNUMBER``: the controller (re)started and forgot its state."""

    model: str
    firmware: str
    serial: str
    boot: int


def parse_reply(line: bytes) -> Reply | ErrorReply | Boot:
    """A received reply or unsolicited line; ``ProtocolError`` if malformed."""
    body = unframe(line)
    tokens = body.split(" ")
    if len(tokens) < 2:
        raise ProtocolError(f"reply {body!r} has no status")
    head, status = tokens[0], tokens[1]
    if head == UNSOLICITED:
        if status == "BOOT" and len(tokens) == 6 and tokens[5].isdigit():
            return Boot(tokens[2], tokens[3], tokens[4], int(tokens[5]))
        raise ProtocolError(f"unknown unsolicited line {body!r}")
    seq = None if head == UNKNOWN_SEQ else _seq(head)
    if status == "ERR":
        if len(tokens) < 3 or not tokens[2].isdigit():
            raise ProtocolError(f"error reply {body!r} has no code")
        return ErrorReply(seq, int(tokens[2]), " ".join(tokens[3:]))
    if status == "OK" and seq is not None:
        return Reply(seq, tuple(tokens[2:]))
    raise ProtocolError(f"reply {body!r} is neither OK nor ERR")


def format_ok(seq: int, *fields: object) -> bytes:
    return frame(" ".join((str(seq), "OK", *map(str, fields))))


def format_error(seq: int | None, code: ErrorCode, text: str) -> bytes:
    head = UNKNOWN_SEQ if seq is None else str(seq)
    return frame(f"{head} ERR {int(code)} {text}".rstrip())


def format_boot(model: str, firmware: str, serial: str, boot: int) -> bytes:
    """The boot line, led by a newline so that it starts a line even after a reply cut short by the reset."""
    return b"\n" + frame(f"{UNSOLICITED} BOOT {model} {firmware} {serial} {boot}")


# Values on the wire ------------------------------------------------------------------------------------


def format_power(watts: float) -> str:
    """Watts with four decimals (0.1 mW resolution)."""
    return f"{watts:.4f}"


def parse_int(token: str, *, low: int, high: int, what: str) -> int:
    """A decimal integer in ``[low, high]``: else ``ValueError`` (``RangeError`` if out of range)."""
    body = token[1:] if token[:1] in ("-", "+") else token
    if not body.isdigit():
        raise ValueError(f"{what} {token!r} is not an integer")
    value = int(token)
    if not low <= value <= high:
        raise RangeError(f"{what} {value} outside {low}..{high}")
    return value


def parse_flag(token: str, *, what: str) -> bool:
    if token not in ("0", "1"):
        raise ValueError(f"{what} {token!r} is not 0 or 1")
    return token == "1"


def parse_float(token: str, *, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise ValueError(f"{what} {token!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} {token!r} is not finite")
    return value
