"""The simulated optical bench the virtual galvo, camera and laser share.

It owns the simulated clock (seconds since the bench was built; devices advance it by move, settle and
exposure times, and with ``realtime = true`` wait for the wall clock to catch up), the galvo's reached
position, the laser's state, the hardware trigger line, and the renderer. Random numbers come from
``rng(stream, *key)``: a generator seeded by the configuration's seed, the stream and the key, and the
number of times that same key was drawn before, so that a given seed gives the same frames in the same
order, and a scan resumed from its middle repeats exactly what an uninterrupted scan records there.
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
from .galvo_model import GalvoGeometry, enters_port, laser_port_direction
from .reflectance import PixelGeometry, ReflectanceRenderer
from .scenes import build_scene
from .sphere_optics import IntegratingSphere, sphere_ports

FloatArray = NDArray[np.float64]

RENDER_CACHE_SIZE = 8


def true_calibration(config: StageConfig) -> FisheyeCalibration:
    """The fisheye calibration the simulated camera really has (what the calibration wizard must find)."""
    c = config.camera
    return FisheyeCalibration(
        width=c.width, height=c.height, cx=c.cx, cy=c.cy, radius=c.radius,
        roll=math.radians(c.roll_deg), radial=tuple(c.radial),
    )  # fmt: skip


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
        self.galvo = GalvoGeometry.from_config(config.galvo, config.sphere)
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


class Bench:
    """Mutable state of the simulated rig, guarded by one lock (devices may be used from several threads)."""

    def __init__(self, config: StageConfig) -> None:
        self.config = config
        self.optics = Optics(config)
        self.lock = threading.RLock()
        self.clock = 0.0
        self._wall_origin = time.monotonic()
        # galvo
        self.galvo_target = (0, 0)
        self.galvo_position = (0.0, 0.0)
        self.galvo_start = (0.0, 0.0)
        self.move_started = 0.0
        self.settled_at = 0.0
        self.triggers: deque[TriggerEvent] = deque()
        self.trigger_count = 0
        # laser
        self.laser_enabled = False
        self.laser_power = config.laser.power_w
        self.interlock_closed = config.laser.interlock_closed
        self._draws: dict[tuple[object, ...], int] = {}

    def rng(self, stream: str, *key: int) -> np.random.Generator:
        """A generator for one draw of ``stream`` with integer ``key``; see the module docstring."""
        with self.lock:
            full = (stream, *key)
            count = self._draws.get(full, 0)
            self._draws[full] = count + 1
        entropy = [self.config.seed, zlib.crc32(stream.encode()), *(k & 0xFFFFFFFFFFFF for k in key), count]
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))

    def advance(self, seconds: float) -> None:
        """Move the simulated clock on (and with ``realtime``, wait until the wall clock gets there)."""
        with self.lock:
            self.clock += max(0.0, seconds)
            target = self._wall_origin + self.clock
        if self.config.realtime:
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def advance_to(self, when: float) -> None:
        self.advance(when - self.clock)

    def set_interlock(self, closed: bool) -> None:
        """Simulation control: close or open the sphere; opening it switches the laser off (an interlock)."""
        with self.lock:
            self.interlock_closed = closed
            if not closed:
                self.laser_enabled = False

    def emitted_power(self) -> float:
        with self.lock:
            return self.laser_power if (self.laser_enabled and self.interlock_closed) else 0.0
