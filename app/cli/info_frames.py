"""The lines of ``dualstage info`` that audit the frames: which session wrote them, and what was taken again
(``instrument/frame_audit.py`` says what each figure measures)."""

from __future__ import annotations

from typing import Any

#: Blocks written more than once named before the rest are counted.
REWRITTEN_SHOWN = 3


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _values(n: int) -> str:
    return f"{n} frame_index value" + ("" if n == 1 else "s")


def _sessions(audit: dict[str, Any]) -> str:
    journaled = _plural(audit["journaled_sessions"], "session")
    if not audit["has_sessions"]:
        repeated = audit["duplicate_indices"]
        return (
            f"{journaled}; written before frames recorded their session: frame_index starts again each "
            f"session ({_values(repeated)} held by more than one frame), so drops cannot be told"
        )
    written = ", ".join(f"{s['session']}: {s['frames']}" for s in audit["sessions"])
    text = f"{journaled}; frames written by session {written}" if written else f"{journaled}; no frames yet"
    if audit["frames"]:
        text += (
            "; every frame_index once"
            if audit["duplicate_indices"] == 0
            else f"; {_values(audit['duplicate_indices'])} held by more than one frame"
        )
    return text


def _retaken(audit: dict[str, Any]) -> str:
    parts = []
    if audit["lost"]:
        parts.append(
            f"{_plural(audit['lost'], 'grab')} lost by the camera and made again "
            f"({_plural(audit['regrabbed'], 'frame')})"
        )
    if audit["has_sessions"] and audit["discarded"]:
        parts.append(f"{_plural(audit['discarded'], 'frame')} discarded and taken again after a fault")
    rewritten = audit["rewritten_blocks"]
    if rewritten:
        shown = ", ".join(
            f"({b['exposure']}, {b['block'][0]}, {b['block'][1]}) {b['times']} times"
            for b in rewritten[:REWRITTEN_SHOWN]
        )
        more = len(rewritten) - REWRITTEN_SHOWN
        parts.append(f"{_plural(len(rewritten), 'block')} written more than once: {shown}")
        if more > 0:
            parts[-1] += f" and {more} more"
    if audit["unreadable_blocks"]:
        unreadable = _plural(audit["unreadable_blocks"], "block")
        parts.append(f"{unreadable}' telemetry unreadable (damaged: dualstage verify), left out")
    return "; ".join(parts)


def frame_audit_lines(audit: dict[str, Any]) -> list[str]:
    """The summary's ``sessions`` line from ``FrameAudit.to_dict()``, and a ``retaken`` line when a frame
    was lost, discarded or written again (else the first line says that none was)."""
    retaken = _retaken(audit)
    if not retaken:
        return [f"sessions    {_sessions(audit)}; no frame lost or taken again"]
    return [f"sessions    {_sessions(audit)}", f"retaken     {retaken}"]
