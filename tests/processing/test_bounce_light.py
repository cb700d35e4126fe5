"""Bounce light against a numerical solution of the integrating sphere's radiosity equation.

The sphere wall is cut into ~12,700 near-square patches; the exchange kernel cos_i cos_o / (pi d^2) dA is
built from the patches' positions and inward normals (the diagonal, a patch lighting itself, by quadrature
over sub-points of the patch), ports are black patches, a laser spot gives a few patches direct radiance, and
B = E + rho K B is solved by GMRES with a chunked, matrix-free kernel. Nothing here uses the closed form
``rho L_avg``: the uniformity of the indirect light is what the test checks.
"""

import math

import numpy as np
import pytest
from scipy.sparse import linalg as sparse_linalg

from dualstage.processing import fisheye
from dualstage.processing.bounce_light import average_radiance, estimate_albedo, subtract_bounce_light
from dualstage.processing.errors import InputError

RHO = 0.85
PORTS = (
    fisheye.Port("camera", (0.0, 0.0, 1.0), math.radians(5.0)),
    fisheye.Port("laser", (math.cos(math.radians(15)), 0.0, math.sin(math.radians(15))), math.radians(4.0)),
    fisheye.Port("stand", (0.0, 0.0, -1.0), math.radians(6.0)),
)
SPOT_DIRECTION = (math.radians(120.0), math.radians(10.0))  # azimuth from +x, elevation
SPOT_SIGMA = math.radians(2.0)  # a laser spot with a soft rim: ~12 patches above half its peak
BANDS = 100  # 1.8 deg bands in polar angle -> ~12,700 patches
CALIB = fisheye.FisheyeCalibration.centred(256)
OBJECT_RADIUS = 0.25  # sphere radii: hides the wall within 29 deg of the nadir from the camera


def _unit(azimuth, elevation):
    return np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )


def _band_sizes():
    """Patches per band of polar angle: as many as keep the patches near square."""
    theta_c = (np.arange(BANDS) + 0.5) * math.pi / BANDS
    return np.maximum(4, np.round(2 * np.sin(theta_c) * BANDS)).astype(int)


def _patch_of(directions):
    """Index of the patch whose cell holds each unit direction (the tiling is exact, unlike Voronoi cells)."""
    sizes = _band_sizes()
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    theta = np.arccos(np.clip(directions[..., 2], -1, 1))
    band = np.clip((theta / math.pi * BANDS).astype(int), 0, BANDS - 1)
    azimuth = np.mod(np.arctan2(directions[..., 1], directions[..., 0]), 2 * math.pi)
    column = np.minimum((azimuth / (2 * math.pi) * sizes[band]).astype(int), sizes[band] - 1)
    return offsets[band] + column


def _patches(sub=4):
    """Centres (N, 3), areas (N,), sub-points (N, sub^2, 3) of a near-square grid that tiles the sphere."""
    theta_edges = np.linspace(0.0, math.pi, BANDS + 1)
    centres, areas, subs = [], [], []
    frac = (np.arange(sub) + 0.5) / sub
    for t0, t1, n_az in zip(theta_edges[:-1], theta_edges[1:], _band_sizes(), strict=True):
        z0, z1 = math.cos(t0), math.cos(t1)
        az_edges = np.linspace(0.0, 2 * math.pi, n_az + 1)
        # Uniform in (z, azimuth) is uniform in area (Archimedes), so cell centres and sub-points in those
        # coordinates are area-centres and an equal-weight quadrature.
        zc = 0.5 * (z0 + z1)
        azc = 0.5 * (az_edges[:-1] + az_edges[1:])
        r = math.sqrt(1 - zc * zc)
        centres.append(np.stack([r * np.cos(azc), r * np.sin(azc), np.full_like(azc, zc)], axis=-1))
        areas.append(np.full(n_az, (z0 - z1) * 2 * math.pi / n_az))
        zs = z0 + (z1 - z0) * frac
        daz = 2 * math.pi / n_az
        az_s = az_edges[:-1, None] + daz * frac[None, :]
        zz, aa = np.meshgrid(zs, np.arange(sub), indexing="ij")
        zz = np.broadcast_to(zz.reshape(-1), (n_az, sub * sub))
        aa = az_s[:, aa.reshape(-1)]
        rr = np.sqrt(1 - zz * zz)
        subs.append(np.stack([rr * np.cos(aa), rr * np.sin(aa), zz], axis=-1))
    return np.concatenate(centres), np.concatenate(areas), np.concatenate(subs)


def _self_terms(subs, areas):
    """A patch's kernel onto itself: mean of the pair factor over distinct sub-point pairs, times its area."""
    normals = -subs
    m = subs.shape[1]
    out = np.empty(len(areas))
    for start in range(0, len(areas), 2000):
        p = subs[start : start + 2000]
        n = normals[start : start + 2000]
        diff = p[:, None, :, :] - p[:, :, None, :]  # (b, m, m, 3): p_j - p_i
        d2 = (diff * diff).sum(-1)
        cos_i = np.einsum("bik,bijk->bij", n, diff)
        cos_o = -np.einsum("bjk,bijk->bij", n, diff)
        off = ~np.eye(m, dtype=bool)
        factor = np.where(off, cos_i * cos_o / (math.pi * np.where(off, d2, 1.0) ** 2), 0.0)
        out[start : start + 2000] = factor.sum((1, 2)) / (m * (m - 1))
    return out * areas


class ChunkedKernel:
    """Matrix-free K with (K B)_i = sum_j factor_ij A_j B_j, rows computed a block at a time.

    float32 blocks of 64 rows keep a mat-vec of 12,700 patches near 0.4 s on two cores; the pair factor
    then carries ~1e-4 relative error for neighbouring patches (d^2 from 2 - 2 p_i . p_j), far below the
    0.5 % the tests resolve.
    """

    def __init__(self, centres, areas, self_terms, rows=64):
        self.p = centres.astype(np.float32)
        self.n = -self.p  # inward normals
        self.a = areas.astype(np.float32)
        self.diag, self.rows = self_terms, rows
        self.pp = (self.p * self.p).sum(1)
        self.np_ = (self.n * self.p).sum(1)

    def matvec(self, b):
        out = np.empty(len(b))
        ab = (self.a * b).astype(np.float32)
        for s in range(0, len(b), self.rows):
            e = min(s + self.rows, len(b))
            block = self._factor_rows(s, e)
            out[s:e] = block @ ab + self.diag[s:e] * b[s:e]
        return out

    def _factor_rows(self, s, e):
        """cos_i cos_o / (pi d^2) for rows s:e against every patch, from positions and normals; 0 on d = 0."""
        p_i, n_i = self.p[s:e], self.n[s:e]
        d2 = self.pp[s:e, None] + self.pp[None, :] - 2 * (p_i @ self.p.T)
        cos_i = n_i @ self.p.T  # n_i . (p_j - p_i) = d cos_i
        cos_i -= self.np_[s:e, None]
        cos_o = p_i @ self.n.T  # n_j . (p_i - p_j) = d cos_o
        cos_o -= self.np_[None, :]
        np.maximum(cos_i, 0, out=cos_i)  # a pair that faces away exchanges nothing
        np.maximum(cos_o, 0, out=cos_o)
        cos_i *= cos_o
        d2 *= d2
        d2 *= math.pi
        diag = (np.arange(e - s), np.arange(s, e))
        d2[diag] = 1.0
        cos_i /= d2
        cos_i[diag] = 0.0  # d = 0: the patch's self term comes from the sub-point quadrature instead
        return cos_i


@pytest.fixture(scope="module")
def sphere():
    return _solve_sphere()


def _solve_sphere():
    centres, areas, subs = _patches()
    kernel = ChunkedKernel(centres, areas, _self_terms(subs, areas))
    port = np.zeros(len(areas), bool)
    for p in PORTS:
        port |= centres @ np.asarray(p.direction) >= math.cos(p.half_angle)
    angle = np.arccos(np.clip(centres @ _unit(*SPOT_DIRECTION), -1, 1))
    direct = np.where(angle < 3 * SPOT_SIGMA, 1000.0 * np.exp(-0.5 * (angle / SPOT_SIGMA) ** 2), 0.0)
    reflect = np.where(port, 0.0, RHO)  # ports are holes: they neither emit nor reflect
    n = len(areas)
    op = sparse_linalg.LinearOperator((n, n), matvec=lambda b: b - reflect * kernel.matvec(b), dtype=float)
    radiance, info = sparse_linalg.gmres(op, direct, rtol=1e-6, atol=0.0, restart=10, maxiter=2)
    assert info == 0
    residual = radiance - direct - reflect * kernel.matvec(radiance)
    assert np.abs(residual).max() < 1e-5 * radiance.max()
    return {
        "centres": centres,
        "areas": areas,
        "port": port,
        "direct": direct,
        "radiance": radiance,
        "l_avg": float((radiance * areas).sum() / (4 * math.pi)),
    }


@pytest.fixture(scope="module")
def frame(sphere):
    return _render(sphere)


def _render(sphere):
    """The camera's view of the solved sphere: the patch under each pixel, ports black, the object hidden."""
    dirs = fisheye.direction_map(CALIB)
    omega = fisheye.solid_angle_map(CALIB)
    port = fisheye.port_mask(CALIB, PORTS)
    hidden = fisheye.object_mask(CALIB, OBJECT_RADIUS)
    # Each pixel shows the patch its direction falls in. (Nearest patch centre would render the spot
    # through Voronoi cells, which on this banded grid differ from the patches by up to ~10 % in area.)
    valid = fisheye.valid_mask(CALIB)
    under = _patch_of(dirs[valid])
    # The camera sees a hole wherever its pixel looks into a port patch, and the port caps as fisheye draws
    # them by pixel centre: the two disagree along the caps' rims, and a hole is a hole either way.
    port[valid] |= sphere["port"][under]
    image = np.zeros(omega.shape)
    direct = np.zeros(omega.shape)
    image[valid] = np.where(port[valid], 0.0, sphere["radiance"][under])
    direct[valid] = np.where(port[valid], 0.0, sphere["direct"][under])
    image[hidden & ~port] = 37.0  # the object's own light: must not leak into L_avg
    return {"image": image, "direct": direct, "omega": omega, "port": port, "hidden": hidden}


def test_numerical_indirect_light_is_uniform_over_the_wall(sphere):
    wall = ~sphere["port"]
    indirect = (sphere["radiance"] - sphere["direct"])[wall]
    deviation = np.abs(indirect / indirect.mean() - 1.0).max()
    assert deviation < 0.005
    # And the level is the one the paper derives, here only as a consistency check on the solution.
    assert indirect.mean() == pytest.approx(RHO * sphere["l_avg"], rel=0.005)


def test_average_radiance_recovers_the_numerical_l_avg(sphere, frame):
    l_avg = average_radiance(
        frame["image"], frame["omega"], port_mask=frame["port"], fill_mask=frame["hidden"]
    )
    # Subtracting rho L_avg must leave < 0.5 % of the floor rho L_avg, so L_avg must be right to 0.5 %.
    # Rendering error budget: port caps drawn by pixel centres vs by patch centres (~1e-4 of 4 pi times the
    # floor) and nearest-patch sampling of the spot (~1 px at its rim): well under 0.5 %.
    assert float(l_avg) == pytest.approx(sphere["l_avg"], rel=0.005)


def test_dropping_the_hidden_wall_instead_of_estimating_it_would_be_wrong(sphere, frame):
    # The object hides ~6 % of the sphere; counting it as black underestimates L_avg by about that much of
    # the floor share, so the test above can tell filling from dropping.
    dropped = average_radiance(frame["image"], frame["omega"], port_mask=frame["port"] | frame["hidden"])
    assert float(dropped) < 0.97 * sphere["l_avg"]


def test_subtracting_bounce_light_leaves_the_direct_spot_only(sphere, frame):
    image, omega = frame["image"], frame["omega"]
    l_avg = average_radiance(image, omega, port_mask=frame["port"], fill_mask=frame["hidden"])
    corrected = subtract_bounce_light(image, RHO, l_avg)
    visible = (omega > 0) & ~frame["port"] & ~frame["hidden"] & fisheye.valid_mask(CALIB)
    residual = (corrected - frame["direct"])[visible]
    floor = RHO * sphere["l_avg"]
    assert np.abs(residual).max() < 0.005 * floor
    assert frame["direct"][visible].max() > 100 * floor  # the spot is there and far above the floor


def test_estimate_albedo_recovers_rho(sphere, frame):
    spot = frame["direct"] > 0
    rho = estimate_albedo(
        frame["image"], frame["omega"], exclude=spot, port_mask=frame["port"], fill_mask=frame["hidden"]
    )
    assert float(rho) == pytest.approx(RHO, rel=0.01)


# --- small analytic cases -------------------------------------------------------------------------------

OMEGA = fisheye.solid_angle_map(fisheye.FisheyeCalibration.centred(64))
PORT = fisheye.port_mask(fisheye.FisheyeCalibration.centred(64), PORTS)


def test_uniform_wall_averages_to_its_radiance_less_the_ports():
    frame = np.full((*OMEGA.shape, 3), 2.0) * np.array([1.0, 0.5, 0.25])
    wall_fraction = OMEGA[~PORT].sum() / (4 * math.pi)
    l_avg = average_radiance(frame, OMEGA, port_mask=PORT)
    np.testing.assert_allclose(l_avg, 2.0 * np.array([1.0, 0.5, 0.25]) * wall_fraction, rtol=1e-12)


def test_masked_region_is_filled_from_its_ring_not_from_its_pixels():
    frame = np.full(OMEGA.shape, 1.0)
    hole = np.zeros(OMEGA.shape, bool)
    hole[20:30, 20:30] = True
    frame[hole] = 1000.0  # whatever is in the hole must not count
    frame[18:20, 20:30] = 3.0  # a bright part of the ring (a spot on it) does not raise the fill: the median
    l_avg = average_radiance(frame, OMEGA, fill_mask=hole, ring_width=2)
    ring = np.zeros(OMEGA.shape, bool)
    ring[18:32, 18:32] = True
    ring &= ~hole
    assert 0 < np.count_nonzero(frame[ring] == 3.0) < ring.sum() / 2
    level = 1.0
    expected = ((OMEGA * frame)[~hole].sum() + level * OMEGA[hole].sum()) / (4 * math.pi)
    assert float(l_avg) == pytest.approx(expected, rel=1e-12)


def test_subtract_handles_stacks_with_per_frame_levels_and_leaves_input_alone():
    stack = np.random.default_rng(0).uniform(1, 2, (5, 8, 8, 3))
    before = stack.copy()
    levels = np.arange(5, dtype=float)
    out = subtract_bounce_light(stack, np.array([0.8, 0.7, 0.6]), levels)
    np.testing.assert_array_equal(stack, before)
    expected = stack - levels[:, None, None, None] * np.array([0.8, 0.7, 0.6])
    np.testing.assert_allclose(out, expected)
    per_channel = subtract_bounce_light(stack, 0.8, np.ones((5, 3)))
    np.testing.assert_allclose(per_channel, stack - 0.8)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: subtract_bounce_light(np.ones((4, 4)), 1.2, 1.0), "rho"),
        (lambda: subtract_bounce_light(np.ones((4, 4)), 0.0, 1.0), "rho"),
        (lambda: subtract_bounce_light(np.ones((4, 4)), 0.5, -1.0), "l_avg"),
        (lambda: subtract_bounce_light(np.ones((2, 4, 4, 1)), 0.5, np.ones(3)), "l_avg"),
        (lambda: subtract_bounce_light(np.full((4, 4), np.nan), 0.5, 1.0), "frame"),
        (lambda: average_radiance(np.ones((4, 4)), OMEGA), "solid_angle"),
        (lambda: average_radiance(np.ones(OMEGA.shape), OMEGA / 2), "solid_angle"),
        (lambda: average_radiance(np.ones(OMEGA.shape), OMEGA, port_mask=np.ones((3, 3), bool)), "port_mask"),
        (lambda: average_radiance(np.ones(OMEGA.shape), OMEGA, fill_mask=OMEGA > 0), "fill_mask"),
        (lambda: average_radiance(np.full(OMEGA.shape, np.inf), OMEGA), "frame"),
        (lambda: estimate_albedo(np.zeros(OMEGA.shape), OMEGA, exclude=np.zeros(OMEGA.shape, bool)), "frame"),
        (lambda: estimate_albedo(np.ones(OMEGA.shape), OMEGA, exclude=OMEGA > 0), "exclude"),
    ],
)
def test_bad_input_names_the_field(call, field):
    with pytest.raises(InputError, match=field):
        call()
