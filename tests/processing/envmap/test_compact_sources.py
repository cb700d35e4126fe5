"""A sun resampled into the fisheye: the texels that hold it are gathered again until converged
(``compact_sources``), a studio's softbox edges are not, and nothing else changes."""

from __future__ import annotations

import dataclasses

import numpy as np

from dualstage.processing import envmap, fisheye
from dualstage.processing.envmap.compact_sources import compact_source_texels
from dualstage.processing.envmap.domains import fisheye_domain
from dualstage.processing.envmap.resample import envmap_to_fisheye, resample_to_domain
from dualstage.processing.rotation import euler_to_matrix

CALIB = fisheye.FisheyeCalibration.centred(256)  # bench relight's fisheye
ROTATION = euler_to_matrix(0.6, 0.3, -0.2)


def _relative(a: np.ndarray, b: np.ndarray, omega: np.ndarray) -> float:
    return float(np.linalg.norm((a - b) * omega[..., None]) / np.linalg.norm(b * omega[..., None]))


def test_a_sun_is_gathered_until_converged() -> None:
    env = envmap.load_envmap("builtin:sun-sky", size=512)
    domain = fisheye_domain(CALIB)
    refined = envmap_to_fisheye(env.image, env.layout, CALIB, rotation=ROTATION)
    plain = resample_to_domain(env.image, env.layout, domain, rotation=ROTATION)
    mask = compact_source_texels(plain, domain.solid_angles)
    assert 1 <= mask.sum() <= 50  # the sun's texels and their neighbours
    np.testing.assert_array_equal(refined[~mask], plain[~mask])  # only those texels change
    # A reference with other, finer sub-samples (96 x 96) over the same texels: the default gather alone
    # is measured 2.1 % off it on those 12 texels, the refined one 0.04 %.
    omega = np.where(mask, domain.solid_angles, 0.0)
    only = dataclasses.replace(domain, solid_angles=omega)
    converged = resample_to_domain(
        env.image, env.layout, only, rotation=ROTATION, supersample=96, conserve_energy=False
    )
    assert _relative(plain, converged, omega) > 0.01
    assert _relative(refined, converged, omega) < 0.003
    # what the texels carry in all moves by what the unbalanced gather loses (measured 0.004 %)
    energy = (refined * domain.solid_angles[..., None]).sum() / (plain * domain.solid_angles[..., None]).sum()
    assert abs(energy - 1) < 0.005


def test_a_smooth_sky_is_left_as_it_is_and_softbox_edges_mostly() -> None:
    calib = fisheye.FisheyeCalibration.centred(128)
    domain = fisheye_domain(calib)
    env = envmap.load_envmap("builtin:white", size=64)
    plain = resample_to_domain(env.image, env.layout, domain, rotation=ROTATION)
    assert not compact_source_texels(plain, domain.solid_angles).any()
    np.testing.assert_array_equal(envmap_to_fisheye(env.image, env.layout, calib, rotation=ROTATION), plain)
    # A studio's softboxes: only the edge texels that carry a large share of the energy (measured 227 of
    # 13 056 on this 128 px fisheye).
    env = envmap.load_envmap("builtin:studio", size=256)
    plain = resample_to_domain(env.image, env.layout, domain, rotation=ROTATION)
    assert compact_source_texels(plain, domain.solid_angles).sum() < 0.03 * (domain.solid_angles > 0).sum()


def test_a_black_map_has_nothing_to_refine() -> None:
    assert not compact_source_texels(np.zeros((4, 4, 3)), np.ones((4, 4))).any()
