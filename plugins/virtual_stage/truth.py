"""Ground truth of the virtual stage, computed without the stage's camera, noise or bounce light.

- ``reflectance_function``: the exact recorded reflectance function (1/sr, per channel) of a galvo command,
  as an image in the true fisheye geometry: what HDR merging and bounce-light subtraction should recover.
- ``render``: the scene seen along any rays under an environment map, by tracing each ray: diffuse and glossy
  hits integrate ``f_r cos`` times the environment over a fine direction grid; mirror and glass paths look the
  environment up where they leave. ``at="wall"`` (default) puts the environment on the sphere wall, as the
  stage measures it (the lighting direction of a wall point is its direction from the centre, parallax
  included); ``at="infinity"`` is the ideal distant environment. ``footprint=True`` follows the true laser
  beam (``footprint.FOOTPRINT_SAMPLES`` rays) wherever a mirror or glass spreads it or an edge splits it.
- ``coverage``: the true share of each scan point's laser beam that meets an object (``footprint.py``).
- ``direct_scale``, ``flat_field``, ``average_radiance``: the constants that turn camera values into
  reflectance (DESIGN "Units": ``k``), for tests that check the processing chain.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.processing import fisheye
from dualstage.processing.fisheye import FisheyeCalibration

from .config import StageConfig
from .footprint import FOOTPRINT_SAMPLES, beam_bundle, beam_first_objects, coverage, first_objects
from .materials import Glass, Mirror
from .reflectance import PixelGeometry, ReflectanceRenderer, merge_events
from .scenes import Scene
from .simulated_rig import Optics
from .tracer import ScatterEvents, trace

FloatArray = NDArray[np.float64]
#: ``env(directions (M, 3)) -> radiance (M, 3)``: an environment map as a function of world direction.
Environment = Callable[[FloatArray], FloatArray]
#: ``grid(calib) -> radiance (H, W, 3)``: an environment's mean radiance over each texel of a fisheye.
GridEnvironment = Callable[[FisheyeCalibration], FloatArray]


@functools.lru_cache(maxsize=2)
def _quadrature_pixels(size: int) -> PixelGeometry:
    """An ideal fisheye grid over the whole sphere as a quadrature rule: no ports, nothing hides the wall."""
    return PixelGeometry.build(FisheyeCalibration.centred(size), (), Scene("quadrature", "", ()))


class StageTruth:
    """The simulator's ground truth for one configuration (scene, calibration, galvo, sphere)."""

    def __init__(self, config: StageConfig, *, optics: Optics | None = None) -> None:
        self.config = config
        self.optics = optics or Optics(config)

    @property
    def calibration(self) -> FisheyeCalibration:
        """The true fisheye calibration of the camera."""
        return self.optics.calib

    def rays(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World origins and unit directions, shape (..., 3), of galvo commands (x, y) (any floats)."""
        xs, ys = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        origins, directions = self.optics.galvo.rays(xs.ravel(), ys.ravel())
        return origins.reshape(*xs.shape, 3), directions.reshape(*xs.shape, 3)

    def reflectance_function(self, x: float, y: float) -> NDArray[np.float32]:
        """The recorded reflectance function of command (x, y) as an image (H, W, 3), 1/sr; 0 outside the
        circle and in ports, and also computed where the object hides the wall from the camera."""
        values = self.optics.reflectance(x, y)
        return self.optics.sensor.full_frame(values)

    def wall_visible(self) -> NDArray[np.bool_]:
        """(H, W): the camera sees the wall there (in the circle, not a port, not hidden by the object)."""
        out = np.zeros(self.optics.pixels.valid.shape, dtype=bool)
        out[self.optics.pixels.valid] = self.optics.pixels.wall_visible
        return out

    def port_mask(self) -> NDArray[np.bool_]:
        return fisheye.port_mask(self.calibration, self.optics.ports)

    def flat_field(self) -> NDArray[np.float32]:
        """Relative sensitivity (H, W) of the camera (its vignetting)."""
        return self.optics.sensor.vignetting

    def direct_scale(
        self, *, exposure: float = 1.0, gain: float = 1.0, watts: float | None = None
    ) -> FloatArray:
        """DN per second above black at the image centre per unit reflectance (1/sr), per channel, (3,):
        ``responsivity * dn_per_electron * gain * rho * Phi_c / (pi R_s^2)`` (times ``exposure`` seconds)."""
        c = self.config.camera
        power = self.config.laser.power_w if watts is None else watts
        scale = self.optics.sphere.direct_scale(self.optics.channel_power(power))
        return np.asarray(scale * c.responsivity * c.dn_per_electron * gain * exposure)

    def average_radiance(self, x: float, y: float, *, watts: float | None = None) -> FloatArray:
        """The exact ``L_avg`` (3,) of the balance, W m^-2 sr^-1."""
        power = self.config.laser.power_w if watts is None else watts
        return self.optics.sphere.average_radiance(
            self.optics.reflectance(x, y), self.optics.channel_power(power)
        )

    def render(
        self,
        origins: ArrayLike,
        directions: ArrayLike,
        environment: Environment,
        *,
        at: Literal["wall", "infinity"] = "wall",
        grid: int = 384,
        grid_environment: GridEnvironment | None = None,
        beam: bool = False,
        footprint: bool = False,
        background: bool = True,
    ) -> FloatArray:
        """Radiance (P, 3) seen along each ray (origins, directions of shape (P, 3)) under ``environment``.

        ``grid`` is the side of the ideal fisheye grid used as the quadrature for diffuse and glossy
        light (384 px: 0.6 degree steps near the equator). The quadrature takes the environment at each
        grid texel's direction, or with ``grid_environment`` the mean radiance over each texel
        (``grid_environment(FisheyeCalibration.centred(grid))``, e.g. an energy-keeping resampling): the
        better rule for a light smaller than a texel, such as the sun. ``environment`` itself is still
        looked up where specular paths leave.

        ``beam``: where the ray's first hit is a mirror or glass, the pixel is the stage's laser beam (its
        profile and divergence, ``laser.beam_samples`` rays) rather than one thin ray, and the radiance is
        averaged over it, as the stage's renderer records it: a curved mirror spreads the beam widely at
        its rim. Elsewhere the beam, 1 mm across, is far below a pixel and its axis stands for it.

        ``footprint``: the truth at the beam's own footprint: the true beam (``footprint_samples`` rays,
        each an equal share of the power) wherever one of its rays first meets a mirror or glass, and also
        wherever its rays first meet different things (an object's edge, where the beam is only partly
        covered, or the boundary between two objects): the pixel is then the power-weighted mix of what
        its rays see. Elsewhere (the whole beam on one diffuse or glossy surface, or on the wall) the axis,
        as with ``beam``. Overrides ``beam``.

        ``background=False`` leaves out the light of the beam's rays that meet no object (they light the
        wall directly): the object alone over black, premultiplied by its coverage (``coverage``).
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        if at not in ("wall", "infinity"):
            raise ValueError(f"at: expected 'wall' or 'infinity', got {at!r}")
        scene = self.optics.scene
        pixels = _quadrature_pixels(grid)
        renderer = ReflectanceRenderer(scene, pixels, beam_radius=0.0, divergence=0.0, beam_samples=1)
        if grid_environment is None:
            env_grid = np.asarray(environment(pixels.walls), dtype=np.float64)
        else:
            env_grid = np.asarray(grid_environment(pixels.calib), dtype=np.float64)[pixels.valid]
        lit = env_grid * pixels.solid_angle[:, None]
        out = np.zeros((o.shape[0], 3))
        for p in range(o.shape[0]):
            if footprint:
                bo, bd, first = self._footprint_beam(o[p], d[p])
            else:
                # As the stage's renderer does: the beam where a mirror or glass spreads it, else its axis.
                material = renderer.first_material(o[p], d[p])
                samples = (
                    self.config.laser.beam_samples if beam and isinstance(material, Mirror | Glass) else 1
                )
                bo, bd = beam_bundle(self.config, o[p], d[p], samples)
                first = first_objects(scene, bo, bd) if not background else np.zeros(samples, dtype=np.intp)
            weights = np.full((bo.shape[0], 3), 1.0 / bo.shape[0])
            if not background:
                covered = first >= 0
                bo, bd, weights = bo[covered], bd[covered], weights[covered]
            events, escapes = trace(scene, bo, bd, weights)
            events = merge_events(events)
            if escapes.walls.shape[0]:
                where = escapes.walls if at == "wall" else escapes.directions
                out[p] += np.sum(escapes.weights * np.asarray(environment(where), dtype=np.float64), axis=0)
            for k in range(events.positions.shape[0]):
                if at == "wall":
                    values = renderer.gather_event(events, k).astype(np.float64)
                    out[p] += np.einsum("nc,nc->c", values, lit)
                else:
                    out[p] += self._gather_at_infinity(renderer, events, k, pixels, env_grid)
        return out

    @property
    def footprint_samples(self) -> int:
        """Rays per beam for ``coverage`` and ``render(footprint=True)``: ``FOOTPRINT_SAMPLES``, or the
        stage's own ``laser.beam_samples`` if that is more."""
        return max(self.config.laser.beam_samples, FOOTPRINT_SAMPLES)

    def coverage(self, origins: ArrayLike, directions: ArrayLike) -> FloatArray:
        """The true beam coverage (P,) of rays (P, 3): the share of the laser beam's power (its Gaussian
        profile and divergence, ``footprint_samples`` rays) whose first hit is an object; 0 where the whole
        beam reaches the wall directly, 1 where the object takes all of it (glass included)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        return coverage(self.config, self.optics.scene, o, d, count=self.footprint_samples)

    def _footprint_beam(
        self, origin: FloatArray, direction: FloatArray
    ) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
        """The rays ``render(footprint=True)`` traces for one scan point, with each one's first object."""
        scene = self.optics.scene
        bo, bd, first = beam_first_objects(
            self.config, scene, origin[None, :], direction[None, :], self.footprint_samples
        )
        met = np.unique(first[0])
        specular = any(isinstance(scene.objects[k].material, Mirror | Glass) for k in met if k >= 0)
        if specular or met.size > 1:
            return bo[0], bd[0], first[0]
        # One diffuse or glossy surface (or the wall) takes the whole beam: its axis stands for it.
        axis_o, axis_d = beam_bundle(self.config, origin, direction, 1)
        return axis_o, axis_d, first[0, :1]

    @staticmethod
    def _gather_at_infinity(
        renderer: ReflectanceRenderer,
        events: ScatterEvents,
        k: int,
        pixels: PixelGeometry,
        env_grid: FloatArray,
    ) -> FloatArray:
        """``sum f_r cos L(w) dw`` over the grid's directions seen from the hit point (not the centre)."""
        shifted = ScatterEvents(
            np.zeros((1, 3)),
            events.normals[k : k + 1],
            events.w_in[k : k + 1],
            events.weights[k : k + 1],
            events.objects[k : k + 1],
            events.paths[k : k + 1],
        )
        # From the centre, the formula's cos(theta_P) / |P|^2 is 1: it integrates f_r cos over directions.
        values = renderer.gather_event(shifted, 0, visibility_origin=events.positions[k]).astype(np.float64)
        return np.asarray(np.einsum("nc,nc->c", values, env_grid * pixels.solid_angle[:, None]))


def spot_integral(image: NDArray[np.floating], solid_angle: NDArray[np.float64]) -> FloatArray:
    """``sum R dOmega`` per channel of a reflectance-function image (H, W, 3): 1 for a wall spot."""
    return np.asarray(np.einsum("hwc,hw->c", image.astype(np.float64), solid_angle))
