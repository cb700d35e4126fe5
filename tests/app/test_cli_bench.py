"""dualstage bench simulate: one JSON object on stdout, progress on stderr, one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def _run(*args):
    return subprocess.run([DUALSTAGE, *map(str, args)], capture_output=True, text=True, check=False)


def test_bench_simulate_prints_one_json_object():
    result = _run(
        "bench", "simulate", "--grid", "3", "--scene", "diffuse-sphere", "--exposures", "0.001,0.01"
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["benchmark"] == "simulate"
    assert summary["frames"] == 3 * 3 * 2
    assert summary["frame_shape"] == [384, 384, 3]
    assert summary["frames_per_second_median"] > 0
    assert summary["projected_64x64x3_seconds"] == round(64 * 64 * 3 / summary["frames_per_second_median"], 1)


def test_bench_errors_are_one_line():
    for args, word in (
        (("bench", "simulate", "--grid", "1"), "--grid must be between 2 and 256"),
        (("bench", "simulate", "--exposures", "0.1,x"), "--exposures: expected comma-separated seconds"),
        (("bench", "simulate", "--grid", "2", "--scene", "teapot"), "scene: Input should be"),
        (("bench", "nothing"), "invalid choice"),
    ):
        result = _run(*args)
        assert result.returncode == 2, result
        assert len(result.stderr.strip().splitlines()) == 1 and word in result.stderr, result.stderr
        assert "Traceback" not in result.stderr


def test_bench_ingest_quick_prints_one_json_object_and_loses_no_frame():
    result = _run("bench", "ingest", "--quick")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["benchmark"] == "ingest" and summary["frames_lost"] == 0
    runs = summary["runs"]
    assert [(r["dtype"], r["grid"]) for r in runs] == [
        ("uint8", [4, 4]),
        ("uint8", [6, 6]),
        ("uint16", [4, 4]),
        ("uint16", [6, 6]),
    ]
    for run in runs:
        assert run["frames"] == run["grid"][0] * run["grid"][1] and run["frames_lost"] == 0
        assert run["blocks_verified"] >= 1 and run["checksum_mismatches"] == 0
        for key in (
            "frames_per_second",
            "raw_MB_per_second",
            "plain_write_MB_per_second",
            "tracemalloc_peak_MB",
        ):
            assert run[key] > 0, key
        assert run["rss_high_water_MB"] > run["tracemalloc_peak_MB"]
