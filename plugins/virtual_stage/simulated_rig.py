"""The simulated optical rig the virtual galvo, camera and laser share.

It owns the simulated clock (seconds since the rig was built; devices advance it by move, settle and
exposure times, and with ``realtime = true`` wait for the wall clock to catch up), the galvo's reached
position, the laser's state, the hardware trigger line, and the renderer. Random numbers come from
``rng(stream, *key)``: a generator seeded by the configuration's seed, the stream and the key alone, never
by how many draws came before. The devices key each draw by what is being done (the galvo target; the
command, exposure, gain, laser power and how many frames were taken since the mirrors last moved), so a
given seed gives the same frames, and a scan resumed from its middle in a new process records exactly
what an uninterrupted scan records there.
"""

from __future__ import annotations

import math
import threading
import time
import zlib
from collections import OrderedDict, deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.fisheye import FisheyeCalibration

from .camera_model import Sensor
from .config import StageConfig
from .galvo_model import enters_port, laser_port_direction, scanner_from_config
from .reflectance import PixelGeometry, ReflectanceRenderer
from .scenes import build_scene
from .sphere_optics import IntegratingSphere, sphere_ports

FloatArray = NDArray[np.float64]

RENDER_CACHE_SIZE = 8


def true_calibration(config: StageConfig) -> FisheyeCalibration:
    """The fisheye calibration the simulated camera really has (what the calibration wizard must find)."""
    c = config.camera
    return FisheyeCalibration(
        width=c.width,
        height=c.height,
        cx=c.cx,
        cy=c.cy,
        radius=c.radius,
        roll=math.radians(c.roll_deg),
        radial=tuple(c.radial),
    )


@dataclass(frozen=True)
class TriggerEvent:
    """One pulse of the galvo's trigger output: its count, simulated time and where the beam was."""

    index: int
    time: float
    command: tuple[int, int]
    position: tuple[float, float]


class Optics:
    """Everything needed to render a frame, independent of device state (shared with ``truth``)."""

    def __init__(self, config: StageConfig) -> None:
        self.config = config
        self.scene = build_scene(config.scene)
        self.calib = true_calibration(config)
        self.ports = sphere_ports(config.sphere)
        self.pixels = PixelGeometry.build(self.calib, self.ports, self.scene)
        laser = config.laser
        radius_m = config.sphere.radius_m
        self.renderer = ReflectanceRenderer(
            self.scene,
            self.pixels,
            beam_radius=0.5 * laser.beam_diameter_m / radius_m,
            divergence=laser.divergence_mrad * 1e-3,
            beam_samples=laser.beam_samples,
        )
        self.sphere = IntegratingSphere(config.sphere, self.pixels, self.scene)
        self.sensor = Sensor(config.camera, self.calib, self.pixels.valid)
        self.galvo = scanner_from_config(config.galvo, config.sphere)
        self._port = laser_port_direction(config.sphere)
        self._port_half_angle = math.radians(config.sphere.laser_port_half_angle_deg)
        self._cache: OrderedDict[tuple[float, float], NDArray[np.float32]] = OrderedDict()
        self._lock = threading.Lock()
        self._last_radiance: tuple[tuple[float, float, float], NDArray[np.float32]] | None = None

    def ray(self, x: float, y: float) -> tuple[FloatArray, FloatArray, bool]:
        """World origin and direction at galvo command (x, y), and whether the ray enters the port."""
        origins, directions = self.galvo.rays([x], [y])
        inside = bool(enters_port(origins, directions, self._port, self._port_half_angle)[0])
        return origins[0], directions[0], inside

    def reflectance(self, x: float, y: float) -> NDArray[np.float32]:
        """The recorded reflectance function (N, 3), 1/sr, at galvo (x, y); zero if the port blocks it."""
        key = (round(x, 6), round(y, 6))
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        origin, direction, inside = self.ray(x, y)
        if inside:
            value = self.renderer.reflectance(origin, direction)
        else:
            value = np.zeros((self.pixels.walls.shape[0], 3), dtype=np.float32)
        with self._lock:
            self._cache[key] = value
            while len(self._cache) > RENDER_CACHE_SIZE:
                self._cache.popitem(last=False)
        return value

    def frame_radiance(self, position: tuple[float, float], watts: float) -> NDArray[np.float32]:
        """Full-frame radiance (H, W, 3), W m^-2 sr^-1, with the galvo at ``position`` and ``watts`` emitted.

        The last result is kept: the exposures of a bracket at one point share it."""
        key = (round(position[0], 6), round(position[1], 6), watts)
        with self._lock:
            if self._last_radiance is not None and self._last_radiance[0] == key:
                return self._last_radiance[1]
        if watts > 0:
            reflectance = self.reflectance(*position)
        else:
            reflectance = np.zeros((self.pixels.walls.shape[0], 3), dtype=np.float32)
        frame = self.sensor.full_frame(self.sphere.radiance(reflectance, self.channel_power(watts)))
        with self._lock:
            self._last_radiance = (key, frame)
        return frame

    def channel_power(self, watts: float) -> FloatArray:
        return watts * np.asarray(self.config.laser.rgb_weights, dtype=np.float64)


class SimulatedRig:
    """Mutable state of the simulated rig, guarded by one lock (devices may be used from several threads)."""

    def __init__(self, config: StageConfig) -> None:
        self.config = config
        self.object_optics = Optics(config)  # the configured scene, with its object in the sphere
        self.optics = self.object_optics  # what the camera sees now (``take_out_object`` swaps it)
        self._empty_optics: Optics | None = None
        self.lock = threading.RLock()
        self.clock = 0.0
        self._wall_origin = time.monotonic()
        # galvo
        self.galvo_target = (0, 0)
        self.galvo_position = (0.0, 0.0)  # where the last move or waveform ends
        self.galvo_start = (0.0, 0.0)
        self.move_started = 0.0
        self.settled_at = 0.0
        # a playing waveform: arrival times (settled) and reached positions of its points
        self.waveform_times = np.zeros(0)
        self.waveform_positions = np.zeros((0, 2))
        self.triggers: deque[TriggerEvent] = deque()
        self.trigger_count = 0
        # laser
        self.laser_enabled = False
        self.laser_power = config.laser.power_w
        self.interlock_closed = config.laser.interlock_closed
        self.move_count = 0  # moves since the rig was built: frames count their captures per move

    def rng(self, stream: str, *key: int) -> np.random.Generator:
        """A generator for one draw of ``stream`` with integer ``key``; see the module docstring."""
        entropy = [self.config.seed, zlib.crc32(stream.encode()), *(k & 0xFFFFFFFFFFFF for k in key)]
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))

    def advance(self, seconds: float) -> None:
        """Move the simulated clock on by ``seconds`` (and with ``realtime``, wait for the wall clock)."""
        with self.lock:
            self.advance_to(self.clock + seconds)

    def advance_to(self, when: float) -> None:
        """Move the simulated clock to ``when`` unless it is already later (safe from several threads)."""
        with self.lock:
            self.clock = max(self.clock, when)
            target = self._wall_origin + self.clock
        if self.config.realtime:
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def position_at(self, when: float) -> tuple[float, float]:
        """Where the mirrors point at simulated time ``when``: slewing linearly during a move, at each
        waveform point from its arrival until the next one's, at rest otherwise."""
        with self.lock:
            times = self.waveform_times
            if times.size and times[0] - 1e-12 <= when < times[-1]:
                k = int(np.searchsorted(times, when, side="right")) - 1
                x, y = self.waveform_positions[k]
                return float(x), float(y)
            if when >= self.settled_at or self.settled_at <= self.move_started:
                return self.galvo_position
            f = min(1.0, max(0.0, (when - self.move_started) / (self.settled_at - self.move_started)))
            (x0, y0), (x1, y1) = self.galvo_start, self.galvo_position
            return x0 + f * (x1 - x0), y0 + f * (y1 - y0)

    def set_interlock(self, closed: bool) -> None:
        """Simulation control: close or open the sphere; opening it switches the laser off (an interlock)."""
        with self.lock:
            self.interlock_closed = closed
            if not closed:
                self.laser_enabled = False

    @property
    def holds_object(self) -> bool:
        """Whether the configured scene's object is in the sphere now (never for the ``empty`` scene)."""
        return bool(self.optics.config.scene != "empty")

    def take_out_object(self) -> None:
        """Simulation control: take the object out, as an operator does for a calibration; the camera
        then sees the empty sphere (the ``empty`` scene, built once, about 0.5 s)."""
        if self._empty_optics is None:  # built outside the lock: the devices keep working meanwhile
            self._empty_optics = Optics(self.config.model_copy(update={"scene": "empty"}))
        with self.lock:
            self.optics = self._empty_optics

    def put_back_object(self) -> None:
        """Simulation control: put the configured scene's object back in the sphere."""
        with self.lock:
            self.optics = self.object_optics

    def emitted_power(self) -> float:
        with self.lock:
            return self.laser_power if (self.laser_enabled and self.interlock_closed) else 0.0
