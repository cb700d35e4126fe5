"""`dualstage info`: a short summary of a real dataset on disk, or one JSON object; bad paths in one line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualstage.app.cli import main as cli
from dualstage.instrument.dataset import TELEMETRY, Dataset, Layout
from dualstage.instrument.dataset_info import dataset_info, field_state
from dualstage.instrument.process_dataset import process_dataset

from ..virtual_datasets import record

DUALSTAGE = Path(sys.executable).with_name("dualstage")


VIRTUAL = {"plugins": {"instrument": {"name": "virtual-stage"}}, "camera": {"model": "fisheye"}}


def _dataset(path, *, complete, instrument=VIRTUAL):
    layout = Layout(
        exposures=2,
        rows=4,
        cols=3,
        height=4,
        width=4,
        block=(2, 2),
        dark_frames=1,
        exposure_times=(0.0005, 0.004),
        dtype="uint16",
    )
    direction = np.broadcast_to([0.0, 0.0, -1.0], (4, 3, 3))
    dataset = Dataset.create(
        path,
        layout,
        plan={"gain": 1.0},
        instrument=instrument,
        calibration={"version": 1, "fisheye": {"cx": 2.0, "cy": 2.0, "radius": 1.9}},
        rays=(np.zeros((4, 3, 3)), direction),
    )
    dataset.journal.append("start")
    blocks = dataset.all_blocks() if complete else dataset.all_blocks()[:3]
    for e, bi, bj in blocks:
        rb, cb = layout.block_shape(bi, bj)
        frames = np.full((rb, cb, 4, 4, 3), 100 + e, dtype="uint16")
        telemetry = {name: np.ones((rb, cb, *tail), dtype) for name, (dtype, tail, _) in TELEMETRY.items()}
        dataset.write_block(e, bi, bj, frames, telemetry)
    for e in range(2) if complete else ():
        dataset.write_dark(e, np.zeros((1, 4, 4, 3), dtype="uint16"))
    if not complete:
        dataset.journal.append("pause", reason="operator")
    else:
        dataset.journal.append("done")
    return path


def test_info_summarises_a_partial_dataset_and_says_how_to_resume(tmp_path, capsys):
    path = _dataset(tmp_path / "scan", complete=False)
    assert cli.main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert len(lines) <= 12 and all(len(line) <= 160 for line in lines)
    assert lines[0].startswith(f"{path}: dualstage dataset (format 1)")
    text = dict(line.split(maxsplit=1) for line in lines[1:])
    assert text["scan"].startswith(
        "3 x 4 points (width x height) in 2 x 2 blocks; 2 exposures (0.5 ms, 4 ms)"
    )
    assert text["progress"].startswith("38.5 % of frames (10 of 26); 3 of 8 blocks")
    assert text["missing"].startswith(
        "5 blocks (exposure, block row, block column): (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0) and 1 more"
    )
    assert text["missing"].endswith("dark frames of exposure 0, 1")
    assert "1 pause (operator), 0 errors; last event: pause" in text["journal"]
    assert text["instrument"] == "virtual-stage (fisheye)"
    assert text["resume"] == f"dualstage scan --resume {path}"


def test_info_names_the_three_plugins_of_an_instrument_built_from_devices(tmp_path, capsys):
    plugins = {
        role: {"name": name, "version": "1", "options": {}}
        for role, name in (("galvo", "serial-galvo"), ("camera", "basler-camera"), ("laser", "serial-laser"))
    }
    instrument = {"plugins": plugins, "camera": {"model": "acA640-750um"}, "galvo": {"model": "XY2"}}
    path = _dataset(tmp_path / "scan", complete=False, instrument=instrument)
    assert cli.main(["info", str(path)]) == 0
    text = dict(line.split(maxsplit=1) for line in capsys.readouterr().out.strip().splitlines()[1:])
    assert text["instrument"] == "serial-galvo + basler-camera + serial-laser (acA640-750um, XY2)"


def test_info_of_a_complete_dataset_says_so_and_what_comes_next(tmp_path, capsys):
    path = _dataset(tmp_path / "scan", complete=True)
    assert cli.main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "progress    complete: all 26 frames" in out
    assert f"not processed yet: dualstage process {path}" in out
    assert "missing" not in out and "resume" not in out


def test_info_json_is_one_object_with_everything(tmp_path, capsys):
    path = _dataset(tmp_path / "scan", complete=False)
    assert cli.main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info.pop("frame_audit")["frames"] == 10  # tests/app/test_cli_info_frames.py
    integrity = info.pop("integrity")  # tests/instrument/test_dataset_integrity.py
    assert integrity["ok"] and integrity["chunks"] > 0 and not integrity["quick"]
    assert info == json.loads(json.dumps(dataset_info(Dataset.open(path))))
    assert info["layout"]["rows"] == 4 and info["plan"] == {"gain": 1.0}
    assert info["blocks"] | {"missing": None} == {"done": 3, "total": 8, "missing": None, "missing_count": 5}
    assert info["journal"]["events"] == {"start": 1, "block": 3, "pause": 1}
    assert info["raw_bytes_on_disk"] > 0 and info["field"] is False and info["complete"] is False


@pytest.mark.parametrize("kind", ["missing", "plain directory", "file"])
def test_a_bad_path_is_one_line_and_exit_status_2(tmp_path, kind):
    path = tmp_path / "thing"
    if kind == "plain directory":
        path.mkdir()
    elif kind == "file":
        path.write_text("x")
    result = subprocess.run([DUALSTAGE, "info", str(path)], capture_output=True, text=True, check=False)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and str(path) in result.stderr, result.stderr
    assert result.stderr.startswith("dualstage info: error: ") and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_an_interrupted_processing_is_reported_as_such_not_as_processed(tmp_path, capsys):
    # `dualstage process` removes the old field, then writes the new one block by block and its attributes
    # last; stopped between, the field is unusable (render refuses it), and info must not call it processed.
    dataset, _ = record(tmp_path / "scan", rows=4, cols=4)
    process_dataset(dataset.path)
    assert field_state(dataset.path) == "processed"

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        process_dataset(dataset.path, progress=stop)
    assert field_state(dataset.path) == "interrupted"
    assert cli.main(["info", str(dataset.path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["field"] is False and info["field_state"] == "interrupted"
    assert cli.main(["info", str(dataset.path)]) == 0
    assert f"processing was interrupted: run dualstage process {dataset.path} again" in (
        capsys.readouterr().out
    )
    render = ["render", str(dataset.path), "--env", "builtin:studio", "--out", str(tmp_path / "x.exr")]
    assert cli.main(render) == 2
    assert "run `dualstage process" in capsys.readouterr().err
