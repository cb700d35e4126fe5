"""The virtual galvo, camera and laser: the ``instrument.devices`` Protocols over one ``SimulatedRig``.

They behave as the hardware does where it matters to the software above them: calls before ``connect``
fail, limits are checked, moves take slew and settle time, the camera respects its frame-rate limit and
exposure range, hardware-triggered frames follow the galvo's waveform, frames can be dropped, and the laser
will not emit with the interlock open. Time is the rig's simulated clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.devices import DEFAULT_TIMEOUT, Frame, FrameMetadata, TriggerMode
from dualstage.instrument.errors import CommandRefused, DeviceDisconnected, DeviceTimeout, OutOfLimits
from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits

from .simulated_rig import SimulatedRig, TriggerEvent

OFFSET = 32768  # command units are signed; random-stream keys are not


class _VirtualDevice:
    _name = "virtual device"

    def __init__(self, rig: SimulatedRig) -> None:
        self.rig = rig
        self._connected = False

    @property
    def name(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        del timeout
        self._connected = True

    def close(self) -> None:
        self._connected = False

    def _require(self, operation: str) -> None:
        if not self._connected:
            raise DeviceDisconnected(self._name, operation, "not connected (connect first)")


class VirtualGalvo(_VirtualDevice):
    """A two-mirror scanner with slew, settle, jitter and a hardware-timed waveform with trigger output."""

    _name = "virtual galvo"

    def __init__(self, rig: SimulatedRig) -> None:
        super().__init__(rig)
        g = rig.config.galvo
        self._limits = GalvoLimits(g.limit_x[0], g.limit_x[1], g.limit_y[0], g.limit_y[1])
        self._waveform: tuple[NDArray[np.int32], float, bool] | None = None
        self._waveform_end = 0.0

    @property
    def limits(self) -> GalvoLimits:
        return self._limits

    @property
    def supports_waveform(self) -> bool:
        return True

    def _reach(self, x: int, y: int) -> tuple[float, float]:
        """Where the mirrors come to rest for target (x, y): the target plus a pointing error.

        The error is Gaussian of ``jitter_units`` rms and drawn per target, so it is the same on every
        visit of that target (a repeatable error field, not visit-to-visit jitter): that keeps the passes
        of a scan, and a scan resumed in another process, at exactly the same rays."""
        sigma = self.rig.config.galvo.jitter_units
        if sigma == 0:
            return float(x), float(y)
        dx, dy = self.rig.rng("galvo-jitter", x + OFFSET, y + OFFSET).normal(0.0, sigma, 2)
        return x + float(dx), y + float(dy)

    def _travel_time(self, start: tuple[float, float], end: tuple[float, float]) -> float:
        g = self.rig.config.galvo
        return max(abs(end[0] - start[0]), abs(end[1] - start[1])) / g.slew_rate + g.settle_s

    def move(self, x: int, y: int, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        del timeout
        self._require(f"move to ({x}, {y})")
        xi, yi = self._limits.check(self._name, x, y)
        rig = self.rig
        with rig.lock:
            start = rig.position_at(rig.clock)
            reached = self._reach(xi, yi)
            rig.waveform_times = np.zeros(0)  # a move ends any waveform
            rig.galvo_start = start
            rig.galvo_target = (xi, yi)
            rig.galvo_position = reached
            rig.move_started = rig.clock
            rig.settled_at = rig.clock + self._travel_time(start, reached)
            rig.move_count += 1

    def wait_settled(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        self._require("wait until settled")
        with self.rig.lock:
            now, settled = self.rig.clock, self.rig.settled_at
        if settled - now > timeout:
            self.rig.advance_to(now + timeout)
            raise DeviceTimeout(self._name, "wait until settled", f"still moving after {timeout:g} s")
        self.rig.advance_to(settled)

    def position(self, *, timeout: float = DEFAULT_TIMEOUT) -> tuple[int, int]:
        del timeout
        self._require("read position")
        with self.rig.lock:
            x, y = self.rig.position_at(self.rig.clock)
        return round(x), round(y)

    def arm_waveform(
        self,
        points: NDArray[np.int32],
        *,
        dwell: float,
        trigger: bool = True,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> None:
        del timeout
        self._require("arm waveform")
        pts = np.asarray(points)
        operation = f"arm waveform of {pts.shape[0] if pts.ndim else 0} points"
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
            raise CommandRefused(self._name, operation, f"points must have shape (N, 2), got {pts.shape}")
        if not np.issubdtype(pts.dtype, np.integer):
            raise CommandRefused(self._name, operation, "points must be whole command units")
        if not (isinstance(dwell, int | float) and 0 < dwell < 60):
            raise CommandRefused(self._name, operation, f"dwell must be in (0, 60) s, got {dwell!r}")
        lim = self._limits
        outside = ~(
            (pts[:, 0] >= lim.x_min)
            & (pts[:, 0] <= lim.x_max)
            & (pts[:, 1] >= lim.y_min)
            & (pts[:, 1] <= lim.y_max)
        )
        if outside.any():
            k = int(np.argmax(outside))
            raise OutOfLimits(
                self._name, operation, f"point {k} ({pts[k, 0]}, {pts[k, 1]}) is outside the limits"
            )
        self._waveform = (pts.astype(np.int32), float(dwell), bool(trigger))

    def start_waveform(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        del timeout
        self._require("start waveform")
        if self._waveform is None:
            raise CommandRefused(self._name, "start waveform", "no waveform armed")
        points, dwell, trigger = self._waveform
        rig = self.rig
        with rig.lock:
            t = rig.clock
            here = rig.position_at(t)
            times, positions = [t], [here]
            for px, py in points.tolist():
                reached = self._reach(px, py)
                t += self._travel_time(here, reached)
                times.append(t)
                positions.append(reached)
                if trigger:
                    rig.triggers.append(TriggerEvent(rig.trigger_count, t, (px, py), reached))
                    rig.trigger_count += 1
                t += dwell
                here = reached
            rig.waveform_times = np.asarray(times)
            rig.waveform_positions = np.asarray(positions)
            rig.galvo_start = rig.galvo_position = here
            rig.galvo_target = (int(points[-1, 0]), int(points[-1, 1]))
            rig.move_started = rig.settled_at = t
            rig.move_count += 1
            self._waveform_end = t

    def wait_waveform(self, *, timeout: float) -> None:
        self._require("wait for waveform")
        with self.rig.lock:
            now = self.rig.clock
        if self._waveform_end - now > timeout:
            self.rig.advance_to(now + timeout)
            raise DeviceTimeout(self._name, "wait for waveform", f"still playing after {timeout:g} s")
        self.rig.advance_to(self._waveform_end)

    def describe(self) -> dict[str, Any]:
        g = self.rig.optics.galvo
        return {
            "model": "virtual two-mirror galvo",
            "limits": vars(self._limits),
            "supports_waveform": True,
            "true_geometry": {
                "position": g.position.tolist(),
                "rotation": g.rotation.tolist(),
                "mirror_separation": g.separation,
                "gain_rad": list(g.gain),
                "offset_rad": list(g.offset),
                "nonlinearity": list(g.nonlinearity),
            },
        }


class VirtualLaser(_VirtualDevice):
    """A laser with power control; it refuses to emit while the sphere's interlock is open."""

    _name = "virtual laser"

    def __init__(self, rig: SimulatedRig) -> None:
        super().__init__(rig)
        self._limits = LaserLimits(rig.config.laser.max_power_w)

    @property
    def limits(self) -> LaserLimits:
        return self._limits

    @property
    def enabled(self) -> bool:
        return self.rig.laser_enabled

    @property
    def power(self) -> float:
        return self.rig.laser_power

    def set_power(self, watts: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        del timeout
        self._require(f"set power {watts!r} W")
        value = self._limits.check(self._name, watts)
        with self.rig.lock:
            self.rig.laser_power = value
        return value

    def set_enabled(self, on: bool, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        del timeout
        self._require("switch on" if on else "switch off")
        with self.rig.lock:
            if on and not self.rig.interlock_closed:
                raise CommandRefused(self._name, "switch on", "the interlock is open: close the sphere")
            self.rig.laser_enabled = bool(on)

    def interlock_closed(self, *, timeout: float = DEFAULT_TIMEOUT) -> bool:
        del timeout
        self._require("read interlock")
        return self.rig.interlock_closed

    def close(self) -> None:
        with self.rig.lock:
            self.rig.laser_enabled = False  # never leave the beam on
        super().close()

    def describe(self) -> dict[str, Any]:
        c = self.rig.config.laser
        return {"model": "virtual laser", "max_power_w": c.max_power_w, "rgb_weights": list(c.rgb_weights)}


class VirtualCamera(_VirtualDevice):
    """The fisheye camera at the top pole; frames are rendered from the rig's state when exposed."""

    _name = "virtual camera"

    def __init__(self, rig: SimulatedRig) -> None:
        super().__init__(rig)
        c = rig.config.camera
        self._limits = CameraLimits(c.exposure_min_s, c.exposure_max_s, 1.0, c.gain_max)
        self._exposure = min(max(0.01, c.exposure_min_s), c.exposure_max_s)
        self._gain = 1.0
        self._trigger = TriggerMode.SOFTWARE
        self._index = 0
        self._last_start = -np.inf
        self._move_seen = -1  # rig.move_count at the last software grab
        self._since_move = 0  # software grabs since the mirrors last moved

    @property
    def shape(self) -> tuple[int, int, int]:
        c = self.rig.config.camera
        return (c.height, c.width, 3)

    @property
    def bit_depth(self) -> int:
        return self.rig.config.camera.bit_depth

    @property
    def limits(self) -> CameraLimits:
        return self._limits

    @property
    def exposure(self) -> float:
        return self._exposure

    @property
    def gain(self) -> float:
        return self._gain

    @property
    def trigger_mode(self) -> TriggerMode:
        return self._trigger

    @property
    def saturation(self) -> float:
        """The value a clipped sample reads at the current gain (DN or code)."""
        return self.rig.optics.sensor.saturation_dn(self._gain)

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        super().connect(timeout=timeout)
        self._index = 0
        with self.rig.lock:  # frame and trigger counts start at connect
            self.rig.trigger_count = 0
            self.rig.triggers.clear()

    def set_exposure(self, seconds: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        del timeout
        self._require(f"set exposure {seconds!r} s")
        self._exposure = self._limits.check_exposure(self._name, seconds)
        return self._exposure

    def set_gain(self, gain: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        del timeout
        self._require(f"set gain {gain!r}")
        self._gain = self._limits.check_gain(self._name, gain)
        return self._gain

    def set_trigger(self, mode: TriggerMode, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        del timeout
        self._require("set trigger")
        try:
            self._trigger = TriggerMode(mode)
        except ValueError:
            choices = ", ".join(m.value for m in TriggerMode)
            reason = f"unknown mode {mode!r} (modes: {choices})"
            raise CommandRefused(self._name, "set trigger", reason) from None
        if self._trigger is TriggerMode.HARDWARE:
            with self.rig.lock:  # only pulses after arming count, and they count from 0
                self.rig.triggers.clear()
                self.rig.trigger_count = 0

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        self._require("grab")
        if self._trigger is TriggerMode.HARDWARE:
            index, start, command, capture = self._next_trigger(timeout)
        else:
            index, start, command, capture = self._software_trigger(timeout)
        rig = self.rig
        rig.advance_to(start + self._exposure)
        self._last_start = start
        # The frame sees the mirrors where they are when the exposure starts (moving or not).
        position = rig.position_at(start)
        image, saturated = self._render(command, position, capture)
        meta = FrameMetadata(
            index=index,
            timestamp=start,
            exposure=self._exposure,
            gain=self._gain,
            saturated_fraction=saturated,
            trigger=self._trigger,
            extra={"galvo_command": list(command), "laser_power_w": rig.emitted_power()},
        )
        return Frame(image=image, meta=meta)

    def _ready_at(self) -> float:
        """When the sensor can start the next exposure: the frame-rate limit and the last exposure."""
        return self._last_start + max(self._exposure, 1.0 / self.rig.config.camera.max_fps)

    def _software_trigger(self, timeout: float) -> tuple[int, float, tuple[int, int], tuple[int, int]]:
        rig = self.rig
        with rig.lock:
            now = rig.clock
            index = self._index
            self._index += 1
            start = max(now, self._ready_at())
            command = rig.galvo_target
            if rig.move_count != self._move_seen:
                self._move_seen, self._since_move = rig.move_count, 0
            capture = (0, self._since_move)
            self._since_move += 1
        if start + self._exposure - now > timeout:
            rig.advance_to(now + timeout)
            raise DeviceTimeout(self._name, "grab", f"the exposure would end after the {timeout:g} s timeout")
        if self._dropped(command, capture):
            rig.advance_to(now + timeout)
            raise DeviceTimeout(self._name, "grab", f"no frame within {timeout:g} s (frame lost)")
        return index, start, command, capture

    def _next_trigger(self, timeout: float) -> tuple[int, float, tuple[int, int], tuple[int, int]]:
        """The next trigger pulse the sensor catches; pulses while it is busy, or lost, leave index gaps."""
        rig = self.rig
        capture = (1, 0)  # hardware: one frame per waveform point
        with rig.lock:
            now = rig.clock
            while rig.triggers:
                event = rig.triggers[0]
                if event.time + self._exposure - now > timeout:
                    break  # it stays queued for a later grab
                rig.triggers.popleft()
                if event.time < self._ready_at() - 1e-12 or self._dropped(event.command, capture):
                    continue
                return event.index, event.time, event.command, capture
        rig.advance_to(now + timeout)
        raise DeviceTimeout(self._name, "grab", f"no trigger within {timeout:g} s")

    def _dropped(self, command: tuple[int, int], capture: tuple[int, int]) -> bool:
        """Whether this frame is lost; ``capture`` = (hardware trigger?, frames since the last move)."""
        rate = self.rig.config.camera.dropped_frame_rate
        if rate == 0:
            return False
        rng = self.rig.rng("dropped-frame", command[0] + OFFSET, command[1] + OFFSET, *capture)
        return bool(rng.random() < rate)

    def _render(
        self, command: tuple[int, int], position: tuple[float, float], capture: tuple[int, int]
    ) -> tuple[Any, float]:
        optics = self.rig.optics
        watts = self.rig.emitted_power()
        radiance = optics.frame_radiance(position, watts)
        key = (
            command[0] + OFFSET,
            command[1] + OFFSET,
            round(self._exposure * 1e9),
            round(self._gain * 1e6),
            round(watts * 1e9),
            *capture,
        )
        rng = self.rig.rng("camera-noise", *key)
        return optics.sensor.expose(radiance, self._exposure, self._gain, rng)

    def describe(self) -> dict[str, Any]:
        c = self.rig.config.camera
        return {
            "model": "virtual fisheye camera",
            "shape": list(self.shape),
            "bit_depth": c.bit_depth,
            "black_level_dn": c.black_level_dn,
            "saturation_dn": self.saturation,
            "electrons_per_dn": 1.0 / (c.dn_per_electron * self._gain),
            "read_noise_dn": c.read_noise_e * c.dn_per_electron * self._gain,
            "exposure_range_s": [c.exposure_min_s, c.exposure_max_s],
            "gain_range": [1.0, c.gain_max],
            "max_fps": c.max_fps,
        }
