"""``process_dataset`` on scans recorded from the virtual stage, against the simulator's ground truth.

The datasets are 3 x 3 scan pixels (blocks of 2 x 2, so edge blocks are smaller) of a 112 px camera with
the default optics (off-centre circle, roll, radial deviation, vignetting), three exposures and dark frames:
the four corner rays miss the diffuse ball and light the wall (a spot of unit integral), the others hit it.
Tolerances come from the noise model: the HDR merge predicts each texel's variance, and the measured error
must be that noise and nothing more.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import zarr
from distributed import LocalCluster

from dualstage.app.cli import main as cli
from dualstage.instrument import field_graph
from dualstage.instrument import process_dataset as process_module
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_info import dataset_info, field_state, missing_field_chunks
from dualstage.instrument.field_kernel import FieldKernel, FieldRecipe
from dualstage.instrument.process_dataset import ProcessingCancelled, process_dataset
from dualstage.processing import fisheye
from dualstage.processing.errors import InputError

from ..virtual_datasets import record


def _kernel(dataset: Dataset) -> FieldKernel:
    return FieldKernel(FieldRecipe.from_dataset(dataset.calibration, dataset.plan))


def _field(dataset: Dataset) -> tuple[np.ndarray, np.ndarray]:
    group = zarr.open_group(dataset.path, mode="r")
    return group["field/reflectance"][...], group["field/clipped"][...]


def _truth_field(dataset: Dataset, truth, kernel: FieldKernel) -> np.ndarray:
    """The exact reflectance functions (R, C, N, 3) at the dataset's commands (the galvo has no jitter)."""
    commands = np.asarray(dataset.telemetry("command")[0])
    rows, cols = commands.shape[:2]
    out = np.zeros((rows, cols, kernel.texels, 3))
    for i in range(rows):
        for j in range(cols):
            x, y = commands[i, j]
            out[i, j] = truth.reflectance_function(float(x), float(y))[kernel.valid]
    return out


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    dataset, truth = record(tmp_path_factory.mktemp("noisy") / "scan")
    summary = process_dataset(dataset.path)
    return dataset, truth, summary


@pytest.fixture(scope="module")
def noiseless(tmp_path_factory):
    # Gain 2: the noise model, the clip level (the ADC's 4095 here, not the full well) and k all scale.
    dataset, truth = record(
        tmp_path_factory.mktemp("noiseless") / "scan", camera={"noise": False}, gain=2.0, dark_frames=0
    )
    process_dataset(dataset.path)
    return dataset, truth


@pytest.fixture(scope="module")
def local_cluster():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster


def test_field_has_the_documented_layout(noisy) -> None:
    dataset, _, summary = noisy
    kernel = _kernel(dataset)
    group = zarr.open_group(dataset.path, mode="r")
    n = int(fisheye.valid_mask(kernel.calibration.fisheye_calibration()).sum())
    reflectance, clipped = group["field/reflectance"], group["field/clipped"]
    assert reflectance.shape == (3, 3, n, 3) and reflectance.dtype == np.float16
    assert reflectance.chunks == (2, 2, n, 3)
    assert clipped.shape == (3, 3, n) and clipped.dtype == np.bool_
    rows, cols = np.nonzero(kernel.valid)
    np.testing.assert_array_equal(group["field/texels"][...], np.stack([rows, cols], axis=-1))
    assert group["field/texels"].dtype == np.int32
    # The stored texels are the whole image circle: their solid angles sum to the sphere.
    assert math.isclose(float(group["field/solid_angle"][...].sum()), 4 * math.pi, rel_tol=1e-3)
    attrs = group["field"].attrs
    assert attrs["units"] == "1/sr" and attrs["scheduler"] == "threads" and attrs["dtype"] == "float16"
    assert attrs["calibration"] == dataset.calibration
    assert attrs["masks"]["ports"] == ["camera", "laser", "stand"]
    assert attrs["masks"]["object_texels"] > 0 and attrs["software_version"]
    assert summary["texels"] == n and summary["scan_pixels"] == 9 and summary["blocks"] == 4
    assert summary["raw_bytes"] == dataset.frames.nbytes + dataset.dark.nbytes
    assert summary["notes"] == []
    # Unmeasured texels (ports, the wall the ball hides) hold no light.
    assert not np.any(reflectance[...][:, :, ~kernel.measured])


def test_noiseless_field_is_the_ground_truth(noiseless) -> None:
    dataset, truth = noiseless
    kernel = _kernel(dataset)
    field, clipped = _field(dataset)
    expected = _truth_field(dataset, truth, kernel)
    m = kernel.measured
    assert not clipped.any()
    for i in range(3):
        for j in range(3):
            error = np.linalg.norm(field[i, j][m] - expected[i, j][m]) / np.linalg.norm(expected[i, j][m])
            # Without noise only whole-DN rounding (0.5 DN of floors of hundreds of DN), float16 (2^-11)
            # and the ring fill of L_avg (docs/radiometry.md: -0.17 %) remain. Measured at most 0.13 %.
            assert error < 0.005, (i, j, error)
    omega = zarr.open_group(dataset.path, mode="r")["field/solid_angle"][...]
    for i, j in ((0, 0), (0, 2), (2, 0), (2, 2)):  # rays that miss: a wall spot of unit integral
        np.testing.assert_allclose(field[i, j][m].astype(np.float64).T @ omega[m], 1.0, rtol=3e-3)


def test_noisy_field_differs_from_the_truth_by_the_predicted_noise(noisy) -> None:
    dataset, truth, _ = noisy
    kernel = _kernel(dataset)
    field, _ = _field(dataset)
    expected = _truth_field(dataset, truth, kernel)
    dark = np.asarray(dataset.dark[...], dtype=np.float32).mean(axis=1)
    m = kernel.measured
    for i in range(3):
        for j in range(3):
            times = np.asarray(dataset.telemetry("exposure")[:, i, j], dtype=np.float64)
            merged = kernel.merge(np.asarray(dataset.frames[:, i, j]), times, dark)
            variance = (merged.variance / kernel.flat[..., None] ** 2 / kernel.scale**2)[kernel.valid][m]
            d2 = (field[i, j][m].astype(np.float64) - expected[i, j][m]) ** 2
            error = math.sqrt(d2.sum() / np.sum(expected[i, j][m] ** 2))
            assert error < 0.03, (i, j, error)  # 1.2-2.0 % measured: the sensor noise at 5 mW
            # The squared error is a sum of independent noise terms of the predicted variances: its mean is
            # sum(v) and its standard deviation sqrt(2 sum(v^2)). Within 5 sigma (|z| < 2.8 measured):
            z = (d2.sum() - variance.sum()) / math.sqrt(2 * np.sum(variance**2))
            assert abs(z) < 5, (i, j, z)


def test_a_two_worker_cluster_writes_the_same_field(noisy, local_cluster) -> None:
    dataset, _, _ = noisy
    threaded, threaded_clipped = _field(dataset)
    calls = []
    summary = process_dataset(
        dataset.path, scheduler=local_cluster.scheduler_address, progress=lambda *a: calls.append(a)
    )
    clustered, clustered_clipped = _field(dataset)
    # The same tasks on the same data: bit-identical, not merely within float16 rounding.
    np.testing.assert_array_equal(clustered, threaded)
    np.testing.assert_array_equal(clustered_clipped, threaded_clipped)
    assert sorted(calls) == [(k, 4) for k in range(5)]
    attrs = zarr.open_group(dataset.path, mode="r")["field"].attrs
    assert attrs["scheduler"] == local_cluster.scheduler_address
    assert summary["dtype"] == "float16"
    # dask's default worker environment slows the merge down; the summary says so.
    assert any("MALLOC_TRIM_THRESHOLD_" in note for note in summary["notes"])


def test_progress_counts_blocks_on_the_threaded_scheduler(noiseless) -> None:
    dataset, _ = noiseless
    calls = []
    process_dataset(dataset.path, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, 4) for k in range(5)]


def test_values_beyond_float16_are_stored_as_float32(noiseless, monkeypatch) -> None:
    dataset, _ = noiseless
    before, _ = _field(dataset)
    monkeypatch.setattr(process_module, "FLOAT16_MAX", 100.0)  # the wall spots peak at ~200 1/sr
    summary = process_dataset(dataset.path)
    after, _ = _field(dataset)
    attrs = zarr.open_group(dataset.path, mode="r")["field"].attrs
    assert summary["dtype"] == "float32" and after.dtype == np.float32
    assert attrs["dtype"] == "float32" and "overflows float16" in attrs["dtype_reason"]
    np.testing.assert_allclose(after, before.astype(np.float32), rtol=2**-11, atol=1e-7)


def test_preview_writers_run_after_the_field(noiseless, monkeypatch) -> None:
    dataset, _ = noiseless
    seen = []

    def writer(written: Dataset) -> None:
        seen.append(zarr.open_group(written.path, mode="r")["field"].attrs["units"])

    monkeypatch.setattr(process_module, "PREVIEW_WRITERS", [writer])
    process_dataset(dataset.path)
    assert seen == ["1/sr"]


def test_incomplete_scans_are_refused(tmp_path) -> None:
    dataset, _ = record(tmp_path / "scan", rows=2, cols=3, skip=((1, 0, 1),))
    with pytest.raises(InputError, match=r"incomplete \(1 of 6 blocks missing\).*dualstage scan --resume"):
        process_dataset(dataset.path)
    assert "field" not in zarr.open_group(dataset.path, mode="r")


def test_eight_bit_scans_without_the_camera_response_are_refused(tmp_path) -> None:
    dataset, _ = record(
        tmp_path / "scan",
        rows=1,
        cols=1,
        block=(1, 1),
        dark_frames=0,
        camera={"bit_depth": 8, "black_level_dn": 0},
    )
    calibration = dataset.calibration
    calibration["camera"]["response"] = []  # as a design calibration, before the response step
    zarr.open_group(dataset.path, mode="r+").attrs["calibration"] = calibration
    with pytest.raises(
        InputError, match=r"non-linear response, .* has none \(camera\.response\): .*`dualstage calibrate`"
    ):
        process_dataset(dataset.path)
    assert "field" not in zarr.open_group(dataset.path, mode="r")


def test_an_eight_bit_scan_agrees_with_the_same_scan_on_a_linear_camera(noisy, tmp_path) -> None:
    # The same stage, seed and rays on an 8-bit camera (gamma 2.2), processed through the true response.
    linear, truth, _ = noisy
    dataset, _ = record(tmp_path / "scan", dark_frames=0, camera={"bit_depth": 8, "black_level_dn": 0})
    process_dataset(dataset.path)
    kernel = _kernel(dataset)
    field, clipped = (np.asarray(a, dtype=np.float64) for a in _field(dataset))
    reference = np.asarray(_field(linear)[0], dtype=np.float64)
    expected = _truth_field(dataset, truth, kernel)
    m = kernel.measured
    assert not clipped.any()
    assert zarr.open_group(dataset.path, mode="r")["field"].attrs["dark_frames"].startswith("not used")
    for i in range(3):
        for j in range(3):
            error = np.linalg.norm(field[i, j][m] - expected[i, j][m]) / np.linalg.norm(expected[i, j][m])
            assert error < 0.03, (i, j, error)  # as for the linear camera: its noise (0.9-2.1 % measured)
            # Both cameras see the same electrons (same seed), so they differ by the 8-bit camera's rounding
            # to codes, which its merge predicts, and by the shared shot noise that the two merges weigh
            # differently (by the noise model, by the rounding): within twice the rounding (measured 0.90 to
            # 1.57 times it; a relative difference of 0.50-0.85 %).
            times = np.asarray(dataset.telemetry("exposure")[:, i, j], dtype=np.float64)
            merged = kernel.merge(np.asarray(dataset.frames[:, i, j]), times, None)
            rounding = (merged.variance / kernel.flat[..., None] ** 2 / kernel.scale**2)[kernel.valid][m]
            difference = np.sum((field[i, j][m] - reference[i, j][m]) ** 2)
            assert difference < 4.0 * rounding.sum(), (i, j, math.sqrt(difference / rounding.sum()))


def test_a_bad_scheduler_is_a_clear_error(noiseless) -> None:
    dataset, _ = noiseless
    with pytest.raises(InputError, match=r"scheduler: expected threads, sync or a dask\.distributed address"):
        process_dataset(dataset.path, scheduler="cluster-please")
    assert "units" in zarr.open_group(dataset.path, mode="r")["field"].attrs  # the field is untouched


def test_a_cancelled_processing_keeps_its_blocks_and_the_next_run_continues_to_the_same_field(
    noiseless,
) -> None:
    dataset, _ = noiseless
    process_dataset(dataset.path, fresh=True)
    reference, reference_clipped = _field(dataset)
    asked = []

    def after_two() -> bool:  # asked after each stored block
        asked.append(1)
        return len(asked) > 2

    with pytest.raises(ProcessingCancelled, match=r"cancelled after 2 of 4 blocks; run it again") as stop:
        process_dataset(dataset.path, cancelled=after_two, fresh=True)
    assert (stop.value.done, stop.value.total) == (2, 4)
    assert field_state(dataset.path) == "interrupted"
    calls = []
    summary = process_dataset(dataset.path, progress=lambda done, total: calls.append((done, total)))
    assert summary["resumed_blocks"] == 2 and calls == [(2, 4), (3, 4), (4, 4)]  # only the other two ran
    assert field_state(dataset.path) == "processed"
    field, clipped = _field(dataset)
    np.testing.assert_array_equal(field, reference)
    np.testing.assert_array_equal(clipped, reference_clipped)
    assert summary["clipped_texels"] == int(reference_clipped.sum())
    # a finished field is not continued: the next run makes it again
    assert process_dataset(dataset.path)["resumed_blocks"] == 0


def test_a_stopped_field_of_another_calibration_is_not_continued(noiseless) -> None:
    dataset, _ = noiseless
    with pytest.raises(ProcessingCancelled):
        process_dataset(dataset.path, cancelled=lambda: True, fresh=True)
    root = zarr.open_group(dataset.path, mode="r+")
    partial = dict(root["field"].attrs["partial"])
    root["field"].attrs["partial"] = {**partial, "fingerprint": "made with another calibration"}
    assert process_dataset(dataset.path)["resumed_blocks"] == 0


def test_a_cancel_that_comes_with_the_last_block_keeps_the_finished_run(noiseless) -> None:
    dataset, _ = noiseless
    seen = []
    summary = process_dataset(
        dataset.path,
        fresh=True,
        progress=lambda done, total: seen.append(done == total),
        cancelled=lambda: bool(seen) and seen[-1],  # the operator pressed Cancel as the last block ended
    )
    assert summary["resumed_blocks"] == 0 and field_state(dataset.path) == "processed"


def test_two_datasets_processed_at_once_each_count_their_own_blocks(tmp_path, monkeypatch) -> None:
    # dask's registry of active callbacks is shared by every thread: a reporter registered there by the
    # second processing was lost when the first one's compute ended before the second's began, and its
    # field was written with a zero summary. The second compute is held until the first has returned.
    first, _ = record(tmp_path / "first", rows=4, cols=4)
    second, _ = record(tmp_path / "second", rows=4, cols=4, scene="glossy-sphere")
    alone = {path: process_dataset(path)["peak_per_sr"] for path in (first.path, second.path)}
    first_done, real_compute = threading.Event(), field_graph.compute

    def staggered(*args, **kwargs):
        if threading.current_thread().name == "second":
            assert first_done.wait(60)
            return real_compute(*args, **kwargs)
        try:
            return real_compute(*args, **kwargs)
        finally:
            first_done.set()

    monkeypatch.setattr(field_graph, "compute", staggered)
    counts: dict = {first.path: [], second.path: []}
    results: dict = {}

    def run(path) -> None:
        results[path] = process_dataset(path, progress=lambda done, total: counts[path].append(done))

    threads = [
        threading.Thread(target=run, args=(path,), name=name)
        for path, name in ((first.path, "first"), (second.path, "second"))
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    for path in (first.path, second.path):
        assert counts[path][-1] == 4 and results[path]["peak_per_sr"] == alone[path] > 0


@pytest.mark.parametrize("address", ["tcp://localhost:abc", "foo://host:1", "tcp://"])
def test_a_malformed_scheduler_address_is_refused_before_any_connection(noiseless, address) -> None:
    dataset, _ = noiseless
    with pytest.raises(InputError, match=r"^scheduler: .*tcp://host:8786"):
        process_dataset(dataset.path, scheduler=address)


def test_a_chunk_file_deleted_after_the_scan_is_named_not_read_as_zeros(tmp_path, capsys) -> None:
    dataset, _ = record(tmp_path / "scan", rows=2, cols=3)
    chunk = next(
        p for p in (dataset.path / "raw" / "frames").rglob("*") if p.is_file() and p.name != "zarr.json"
    )
    chunk.unlink()
    assert Dataset.open(dataset.path).missing_chunks() == [f"raw/frames: {chunk.relative_to(dataset.path)}"]
    named = (
        f"{chunk.relative_to(dataset.path)}: missing (deleted after it was written): frames of scan pixels"
    )
    with pytest.raises(InputError, match=r"damaged: 1 damaged chunk\(s\) \(raw/frames/c/") as caught:
        process_dataset(dataset.path)
    assert named in str(caught.value) and f"`dualstage verify --repair {dataset.path}`" in str(caught.value)
    assert "field" not in zarr.open_group(dataset.path, mode="r")
    info = dataset_info(Dataset.open(dataset.path))
    assert info["missing_chunks"] == [f"raw/frames: {chunk.relative_to(dataset.path)}"]
    assert cli.main(["info", str(dataset.path)]) == 1  # a damaged dataset, as verify says
    out = capsys.readouterr().out
    assert f"DAMAGED     1 chunk, e.g. {named}" in out
    assert "complete: all" in out and "(but damaged)" in out


def test_a_field_chunk_deleted_after_processing_is_named_by_render_and_info(tmp_path, capsys) -> None:
    dataset, _ = record(tmp_path / "scan", rows=2, cols=3)
    process_dataset(dataset.path)
    assert missing_field_chunks(dataset.path) == []  # every chunk is there, the edge block's too
    chunk = next(p for p in (dataset.path / "field" / "reflectance" / "c").rglob("*") if p.is_file())
    chunk.unlink()
    gone = f"field/reflectance: {chunk.relative_to(dataset.path)}"
    assert missing_field_chunks(dataset.path) == [gone]
    out = tmp_path / "relit.exr"
    assert cli.main(["render", str(dataset.path), "--env", "builtin:studio", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and f"damaged: 1 damaged chunk(s) ({chunk.relative_to(dataset.path)}: missing" in err[0]
    )
    assert f"`dualstage process {dataset.path}` makes the field again" in err[0] and not out.exists()
    assert cli.main(["info", str(dataset.path)]) == 1
    assert "field       DAMAGED: 1 chunk, e.g. field/reflectance/c/" in capsys.readouterr().out
    process_dataset(dataset.path)  # made again
    assert missing_field_chunks(dataset.path) == []
