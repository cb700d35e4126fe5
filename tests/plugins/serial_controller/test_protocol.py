"""Framing, checksum and parsing of the line protocol (docs/serial-protocol.md), with no I/O."""

from functools import reduce

import pytest

from dualstage.plugins.serial_controller.protocol import (
    Boot,
    ChecksumError,
    Command,
    ErrorCode,
    ErrorReply,
    ProtocolError,
    RangeError,
    Reply,
    checksum,
    format_boot,
    format_error,
    format_ok,
    frame,
    parse_command,
    parse_int,
    parse_reply,
    peek_seq,
    unframe,
)


def _xor(text):
    return reduce(lambda acc, byte: acc ^ byte, text.encode(), 0)


@pytest.mark.parametrize(
    ("body", "expected"),
    [  # published NMEA 0183 sentences: the checksum is the same XOR
        ("GPGLL,4916.45,N,12311.12,W,225444,A,", 0x1D),
        ("GPRMC,092750.000,A,5321.6802,N,00630.3372,W,0.02,31.66,280511,,,A", 0x43),
    ],
)
def test_checksum_is_nmea_xor(body, expected):
    assert checksum(body.encode()) == expected


def test_command_frame():
    line = Command(7, "MOV", ("100", "-200")).encode()
    assert line == b"7 MOV 100 -200*%02X\n" % _xor("7 MOV 100 -200")
    assert parse_command(line) == Command(7, "MOV", ("100", "-200"))
    assert parse_command(line.replace(b"\n", b"\r\n")) == Command(7, "MOV", ("100", "-200"))


def test_replies_round_trip():
    assert parse_reply(format_ok(12, 3, -4, 1)) == Reply(12, ("3", "-4", "1"))
    assert parse_reply(format_ok(0)) == Reply(0, ())
    text = "x 40000 outside -32768..32767"
    assert parse_reply(format_error(9, ErrorCode.OUT_OF_RANGE, text)) == ErrorReply(9, 4, text)
    assert parse_reply(format_error(None, ErrorCode.BAD_CHECKSUM, "bad checksum")) == ErrorReply(
        None, 1, "bad checksum"
    )


def test_boot_line_starts_a_line_of_its_own():
    line = format_boot("DSG-2", "1.4.0", "SN1", 3)
    assert line.startswith(b"\n")
    assert parse_reply(line.lstrip(b"\n")) == Boot("DSG-2", "1.4.0", "SN1", 3)


@pytest.mark.parametrize(
    "line",
    [
        b"7 OK",  # no checksum
        b"7 OK*4",  # one digit
        b"7 OK*ZZ",
        b"7 OK*%02X" % (_xor("7 OK") ^ 1),
        b"7 O\xffK*00",
    ],
)
def test_damaged_lines_fail_the_checksum(line):
    with pytest.raises(ChecksumError):
        unframe(line)


@pytest.mark.parametrize("body", ["7 MAYBE", "x OK", "7", "! HELLO", "7 ERR", "? OK", "70000 OK"])
def test_malformed_replies_are_rejected(body):
    with pytest.raises(ProtocolError):
        parse_reply(frame(body))


def test_checksum_accepts_lower_case_digits():
    line = b"5 OK*%02x" % _xor("5 OK")
    assert parse_reply(line) == Reply(5, ())


def test_control_characters_are_rejected():
    with pytest.raises(ProtocolError):
        unframe(b"5 O\tK*%02X" % _xor("5 O\tK"))


def test_lines_have_a_length_limit():
    with pytest.raises(ProtocolError, match="exceeds"):
        frame("1 PTS " + " ".join(["-32768"] * 40))


def test_peek_seq_reads_damaged_lines():
    assert peek_seq(b"42 MOV 1 2*00") == 42
    assert peek_seq(b"garbage") is None
    assert peek_seq(b"99999 OK") is None


def test_parse_int_tells_range_from_form():
    assert parse_int("-32768", low=-32768, high=32767, what="x") == -32768
    with pytest.raises(RangeError, match="x 32768 outside"):
        parse_int("32768", low=-32768, high=32767, what="x")
    with pytest.raises(ValueError, match="not an integer") as info:
        parse_int("1.5", low=0, high=9, what="x")
    assert not isinstance(info.value, RangeError)
