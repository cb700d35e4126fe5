"""What ``dualstage verify`` and File > Verify a dataset say: a verify report and a repair, as lines to read.

One wording for the command line and the window. Each line starts with a label a column wide
(``DAMAGED``, ``repaired``, ``next``...), as ``dualstage info`` prints its summary.
"""

from __future__ import annotations

from dualstage.instrument.dataset_repair import RepairReport
from dualstage.instrument.dataset_verify import VerifyReport, next_steps

#: Damaged chunks listed one a line before the rest are counted.
LISTED = 20


def report_lines(report: VerifyReport, *, listed: int = LISTED) -> list[str]:
    """The report: what was checked and how fast, each problem and damaged chunk, notes, what to do."""
    rate = f", {report.bytes / 1e6 / report.seconds:.0f} MB/s" if report.seconds > 0 else ""
    check = "sizes and headers" if report.quick else "checksums"
    lines = [
        f"{report.path}: {report.chunks} chunks, {report.bytes / 1e6:.1f} MB checked ({check}) in "
        f"{report.seconds:.1f} s{rate}: " + ("sound" if report.ok else "DAMAGED")
    ]
    lines += [f"DAMAGED     {problem}" for problem in report.problems]
    lines += [f"DAMAGED     {d.line()}" for d in report.damage[:listed]]
    if len(report.damage) > listed:
        lines.append(f"DAMAGED     and {len(report.damage) - listed} more chunks (--json lists them all)")
    if report.partial:
        lines.append(
            f"note        {len(report.partial)} half-written *.partial file(s) a stopped writer left "
            "(harmless; a repair or the next scan removes them)"
        )
    if report.without_checksums:
        lines.append(
            f"note        {len(report.without_checksums)} array(s) written before checksums "
            f"({', '.join(report.without_checksums[:3])}...): checked by decoding them"
        )
    if not report.ok:
        lines.append(f"what to do  {next_steps(report)}")
    return lines


def repair_lines(repaired: RepairReport) -> list[str]:
    """What a repair found, did, could not mend, and the commands to run next."""
    lines = [line for line in report_lines(repaired.found) if not line.startswith("what to do")]
    lines += [f"repaired    {line}" for line in repaired.actions]
    lines += [f"NOT MENDED  {line}" for line in repaired.left]
    lines += [f"next        {step}" for step in repaired.next_steps()]
    return lines
