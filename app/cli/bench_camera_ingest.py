"""``dualstage bench ingest --camera NAME``: a real camera plugin's frames, grabbed and written durably.

The camera plugin (``--option KEY=VALUE`` its options, as ``scan --camera`` takes them) is connected and
software-triggered, and every frame of a one-exposure scan of ``--frames`` frames (whole blocks of the
dataset's default size, or ``--block``) is grabbed and written block by block through
``Dataset.write_block``, as the scan runner does: a block of frames is grabbed, then written and fsync'ed,
then the next is grabbed. Reported: frames/s of the grabs alone (``grab_frames_per_second``), of the
writes alone, and sustained over the whole (``frames_per_second``); ``dropped_frames``, the gaps in the
camera's frame counter (``FrameMetadata.index``: a frame the camera took that never arrived);
``timeouts``, grabs that gave no frame in time and were asked again; and ``frames_lost``, frames the
dataset does not hold afterwards (its journal). With pylon's emulator (``PYLON_CAMEMU=2``) the rate is the
emulator's, not a real camera's.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from dualstage.instrument.dataset import TELEMETRY, Dataset, Layout
from dualstage.instrument.devices import TriggerMode
from dualstage.instrument.errors import DeviceTimeout
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry

#: Grabs of one frame asked again after a timeout before the run gives up.
RETRIES = 3


def camera_ingest_run(
    name: str, options: dict[str, Any], *, frames: int, block: tuple[int, int], directory: Path
) -> dict[str, Any]:
    """Grab ``frames`` frames (rounded up to whole blocks) from camera plugin ``name`` and write them.

    Raises ``PluginError`` for a plugin missing or not a camera, ``ValueError`` for a bad option, and the
    camera's ``DeviceError`` when it cannot be opened or a frame stays away after ``RETRIES`` timeouts.
    """
    camera = PluginRegistry().create_device(name, PluginKind.CAMERA, options)
    camera.connect()
    try:
        camera.set_trigger(TriggerMode.SOFTWARE)
        height, width, channels = camera.shape
        if channels != 3:
            raise ValueError(f"camera {name}: frames of {channels} channels; a dataset holds RGB frames")
        br, bc = block
        blocks = max(1, -(-frames // (br * bc)))
        layout = Layout(
            exposures=1,
            rows=br,
            cols=bc * blocks,
            height=height,
            width=width,
            block=block,
            exposure_times=(float(camera.exposure),),
            dtype="uint8" if camera.bit_depth <= 8 else "uint16",
        )
        path = Path(tempfile.mkdtemp(prefix="camera-ingest-", dir=directory)) / "scan.zarr"
        origin = np.zeros((layout.rows, layout.cols, 3))
        direction = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (layout.rows, layout.cols, 3))
        dataset = Dataset.create(
            path, layout, plan={}, instrument=camera.describe(), calibration={}, rays=(origin, direction)
        )
        grab_s = write_s = 0.0
        indices: list[int] = []
        timeouts = 0
        started = time.perf_counter()
        buffer = np.empty((br, bc, height, width, 3), dtype=layout.dtype)
        for bj in range(blocks):
            telemetry = {
                n: np.zeros((br, bc, *tail), dtype=dtype) for n, (dtype, tail, _) in TELEMETRY.items()
            }
            t0 = time.perf_counter()
            for k in range(br * bc):
                frame, missed = _grab(camera)
                timeouts += missed
                i, j = divmod(k, bc)
                buffer[i, j] = frame.image
                indices.append(frame.meta.index)
                telemetry["exposure"][i, j] = frame.meta.exposure
                telemetry["frame_index"][i, j] = frame.meta.index
                telemetry["timestamp"][i, j] = frame.meta.timestamp
                telemetry["attempts"][i, j] = 1 + missed
            t1 = time.perf_counter()
            dataset.write_block(0, 0, bj, buffer, telemetry)
            grab_s, write_s = grab_s + t1 - t0, write_s + time.perf_counter() - t1
        total_s = time.perf_counter() - started
        reopened = Dataset.open(path)
        lost = reopened.frames_total() - reopened.frames_done()
        description = camera.describe()
    finally:
        camera.close()
    count = len(indices)
    return {
        "camera": name,
        "model": description.get("model"),
        "frame_shape": [height, width, 3],
        "bit_depth": int(camera.bit_depth),
        "dtype": layout.dtype,
        "frames": count,
        "blocks": blocks,
        "grab_frames_per_second": round(count / grab_s, 1),
        "write_frames_per_second": round(count / write_s, 1),
        "frames_per_second": round(count / total_s, 1),
        "dropped_frames": int(np.clip(np.diff(indices) - 1, 0, None).sum()) if count > 1 else 0,
        "timeouts": timeouts,
        "frames_lost": int(lost),
        "dataset_bytes_per_frame": int(layout.frame_nbytes),
    }


def _grab(camera: Any) -> tuple[Any, int]:
    """The next frame and the timeouts before it (``DeviceTimeout`` after ``RETRIES`` of them)."""
    missed = 0
    while True:
        try:
            return camera.grab(), missed
        except DeviceTimeout:
            missed += 1
            if missed > RETRIES:
                raise
