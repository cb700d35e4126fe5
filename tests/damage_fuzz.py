"""Damage chunks of a dataset and run every command on it: the fuzz of test_dataset_integrity.

Run as ``python -m tests.damage_fuzz CLEAN WORK SEED [all]``, a subprocess of the test, so that a crash of
the decompressor (a segmentation fault) fails the test rather than killing pytest. With ``all``: every
array of the processed dataset CLEAN (25) with every kind of damage (``KINDS``), 100 cases, 6 minutes here;
without: two kinds for each group of arrays (raw, telemetry, rays, field, spots, preview), each on an array
of the group chosen at random, 12 cases, for the suite. Each case's copy under WORK has one chunk file of its
array, chosen at random, damaged; then ``info``, ``verify``, ``render`` (exact, and the preview for damage
to the preview), ``truth`` (for damage to the rays) and ``process`` run on it in this process through
``dualstage.app.cli.main``. Each case is printed as one JSON line as soon as it is
done: the array, the chunk, the kind, and each command's exit status, output, seconds, and the exception
that escaped it (a traceback would have been printed), if any.
"""

from __future__ import annotations

import contextlib
import io
import json
import random
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from dualstage.app.cli import main as cli

KINDS = ("truncated", "emptied", "deleted", "flipped")


def damage(file: Path, kind: str, rng: random.Random) -> None:
    """Damage one chunk file in place: cut to half, cut to nothing, removed, or one bit flipped."""
    data = file.read_bytes()
    if kind == "truncated":
        file.write_bytes(data[: len(data) // 2])
    elif kind == "emptied":
        file.write_bytes(b"")
    elif kind == "deleted":
        file.unlink()
    else:
        changed = bytearray(data)
        changed[rng.randrange(len(changed))] ^= 1 << rng.randrange(8)
        file.write_bytes(bytes(changed))


def chunk_files(dataset: Path) -> dict[str, list[Path]]:
    """Every array of ``dataset`` (``raw/frames``) with its chunk files."""
    arrays: dict[str, list[Path]] = {}
    for meta in sorted(dataset.rglob("zarr.json")):
        if json.loads(meta.read_text()).get("node_type") != "array":
            continue
        files = sorted(p for p in (meta.parent / "c").rglob("*") if p.is_file())
        if files:
            arrays[str(meta.parent.relative_to(dataset))] = files
    return arrays


def run(argv: list[str]) -> dict[str, Any]:
    """One command in this process: its exit status, stdout, stderr, and an exception that escaped."""
    out, err = io.StringIO(), io.StringIO()
    escaped = None
    started = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main(argv)
        except BaseException as exc:  # what escapes is what the fuzz looks for
            status, escaped = -1, f"{type(exc).__name__}: {exc}"
    seconds = round(time.perf_counter() - started, 3)
    return {
        "status": status,
        "stdout": out.getvalue(),
        "stderr": err.getvalue(),
        "escaped": escaped,
        "seconds": seconds,
    }


def commands(path: Path, array: str, kind: str, out: Path) -> dict[str, list[str]]:
    """The commands run on a case. ``render`` reads only the field: for damage elsewhere it runs once a
    group (for flipped bytes), to show that an intact field still relights."""
    chosen = {"info": ["info", str(path)], "verify": ["verify", str(path)]}
    if array.startswith(("field/", "preview/")) or kind == "flipped":
        chosen["render"] = ["render", str(path), "--env", "builtin:studio", "--out", str(out / "exact.exr")]
    if array.startswith("preview/"):
        preview = ["--env", "builtin:studio", "--method", "preview", "--out", str(out / "preview.exr")]
        chosen["render_preview"] = ["render", str(path), *preview]
    if array.startswith("rays/"):
        chosen["truth"] = ["truth", str(path), "--env", "builtin:studio", "--out", str(out / "truth.exr")]
    chosen["process"] = ["process", str(path)]
    chosen["verify_after"] = ["verify", str(path)]
    return chosen


def cases(clean: Path, rng: random.Random, every: bool) -> list[tuple[str, str]]:
    """``(array, kind)`` pairs: every array with every kind, or for each group two kinds, each on an array
    of the group chosen at random (the kinds taken in turn, so that each kind meets two or three groups)."""
    arrays = chunk_files(clean)
    if every:
        return [(array, kind) for array in arrays for kind in KINDS]
    groups: dict[str, list[str]] = {}
    for array in arrays:
        groups.setdefault(array.split("/")[0], []).append(array)
    return [
        (rng.choice(names), KINDS[(g + step) % len(KINDS)])
        for g, names in enumerate(groups.values())
        for step in (0, 2)
    ]


def main(clean: Path, work: Path, seed: int, every: bool) -> None:
    rng = random.Random(seed)
    files_of = chunk_files(clean)
    for array, kind in cases(clean, rng, every):
        case = work / f"{array.replace('/', '_')}-{kind}"
        shutil.copytree(clean, case)
        relative = rng.choice(files_of[array]).relative_to(clean)
        damage(case / relative, kind, rng)
        results = {name: run(argv) for name, argv in commands(case, array, kind, case.parent).items()}
        print(
            json.dumps({"array": array, "file": str(relative), "kind": kind, "results": results}), flush=True
        )
        shutil.rmtree(case)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4:] == ["all"])
