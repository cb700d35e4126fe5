"""Reading and writing the camera's GenICam features (its node map), with pylon's errors as device errors.

Which features a camera has varies by model and firmware: SFNC cameras name the exposure ``ExposureTime``
(microseconds) and the gain ``Gain`` (dB); older GigE models ``ExposureTimeAbs`` and ``GainRaw`` (a unit of
their own). ``first_of`` finds the one a camera has. A value outside a feature's range, or a feature that is
locked while grabbing, is ``CommandRefused`` naming the feature; pylon's timeout is ``DeviceTimeout``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any

from pypylon import genicam

from dualstage.instrument.errors import CommandRefused, DeviceError, DeviceTimeout

#: pylon's errors that mean the camera answered and would not take the request.
_REFUSALS = (
    genicam.OutOfRangeException,
    genicam.AccessException,
    genicam.InvalidArgumentException,
    genicam.LogicalErrorException,
)


@contextlib.contextmanager
def pylon_errors(device: str, operation: str) -> Iterator[None]:
    """Turn pylon's exceptions raised inside into ``DeviceError`` subclasses naming ``device`` and
    ``operation``, with pylon's own text as the reason and its exception as the cause."""
    try:
        yield
    except DeviceError:
        raise
    except genicam.TimeoutException as exc:
        raise DeviceTimeout(device, operation, _text(exc)) from exc
    except _REFUSALS as exc:
        raise CommandRefused(device, operation, _text(exc)) from exc
    except genicam.GenericException as exc:
        raise DeviceError(device, operation, _text(exc)) from exc


def _text(exc: BaseException) -> str:
    """pylon's message without the source file and line it appends (``: ... thrown (file 'X', line N)``)."""
    text = str(exc).strip()
    cut = text.find(" : ")
    return text[:cut].strip() if cut > 0 else text


def feature(camera: Any, name: str) -> Any | None:
    """The node ``name`` of ``camera``'s node map if the camera has it and it is available now."""
    node = camera.GetNodeMap().GetNode(name)
    if node is None or not genicam.IsAvailable(node):
        return None
    return node


def required(camera: Any, name: str, device: str, operation: str) -> Any:
    """The node ``name``; ``CommandRefused`` when the camera does not have it available."""
    node = feature(camera, name)
    if node is None:
        raise CommandRefused(device, operation, f"the camera has no {name}")
    return node


def first_of(camera: Any, names: Sequence[str]) -> Any | None:
    """The first of ``names`` that ``camera`` has available, or None."""
    for name in names:
        node = feature(camera, name)
        if node is not None:
            return node
    return None


def writable(node: Any | None) -> bool:
    return node is not None and bool(genicam.IsWritable(node))


def read(node: Any | None) -> Any:
    """A readable node's value (a number, or an enumeration's entry name), else None."""
    if node is None or not genicam.IsReadable(node):
        return None
    return node.GetValue()


def write(device: str, node: Any | None, value: Any, *, what: str) -> Any:
    """Set ``node`` to ``value`` and return what the camera reads back (it may round to its increment);
    ``CommandRefused`` naming ``what`` when it is read-only or refuses the value."""
    operation = f"set {what} {value!r}"
    if node is None:
        raise CommandRefused(device, operation, f"the camera has no {what} feature")
    if not writable(node):
        raise CommandRefused(device, operation, f"the camera's {node_name(node)} cannot be written now")
    with pylon_errors(device, operation):
        node.SetValue(value)
        return node.GetValue()


def set_if_writable(node: Any | None, value: Any) -> bool:
    """Set an enumeration such as ``ExposureAuto`` where the camera has it writable; whether it did."""
    if node is None or not writable(node) or value not in entries(node):
        return False
    node.SetValue(value)
    return True


def entries(node: Any | None) -> tuple[str, ...]:
    """The entry names an enumeration node offers now (empty for none)."""
    if node is None:
        return ()
    return tuple(node.GetSymbolics())


def node_name(node: Any) -> str:
    return str(node.GetNode().GetName())


def float_range(node: Any) -> tuple[float, float]:
    """A number node's (minimum, maximum)."""
    return float(node.GetMin()), float(node.GetMax())
