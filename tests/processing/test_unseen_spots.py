"""unseen_spots: a mirror's light lost into a port, inferred from the neighbours that saw theirs whole."""

from __future__ import annotations

import numpy as np

from dualstage.processing.unseen_spots import unseen_spots

SIZE = 16
REFLECTANCE = 0.9
HOLE = (slice(6, 9), slice(7, 10))  # a 3 x 3 patch whose reflected beam went into a port


def _directions() -> np.ndarray:
    """(R, C, 3): a mirror's smooth map from scan position to reflected direction (0.05 rad a step)."""
    r, c = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    d = np.stack([0.05 * (r - 7.5), 0.05 * (c - 7.5), np.ones_like(r)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _mirror(seen_in_hole: float = 0.3) -> dict[str, np.ndarray]:
    alpha = np.ones((SIZE, SIZE))
    seen = np.full((SIZE, SIZE, 3), REFLECTANCE)
    seen[HOLE] = seen_in_hole
    count = np.ones((SIZE, SIZE), dtype=np.uint8)
    count[HOLE] = 0  # nothing of a spot left where the stage sees
    directions = np.zeros((SIZE, SIZE, 2, 3))
    directions[:, :, 0] = _directions()
    energy = np.zeros((SIZE, SIZE, 2, 3))
    energy[:, :, 0] = REFLECTANCE
    return {
        "alpha": alpha,
        "seen": seen,
        "count": count,
        "directions": directions,
        "energy": energy,
        "hidden": _everywhere_hidden,
    }


def _everywhere_hidden(directions: np.ndarray) -> np.ndarray:
    return np.ones(directions.shape[0], dtype=bool)


def test_a_hole_in_a_mirror_is_filled_with_its_neighbours_reflectance_and_continued_direction() -> None:
    found = unseen_spots(**_mirror())
    expected = np.zeros((SIZE, SIZE), dtype=bool)
    expected[HOLE] = True
    np.testing.assert_array_equal(found.filled, expected)
    np.testing.assert_allclose(found.lost[HOLE], REFLECTANCE - 0.3, rtol=1e-12)
    np.testing.assert_allclose(found.reflectance[HOLE], REFLECTANCE, rtol=1e-12)
    assert np.all(found.lost[~expected] == 0.0) and np.all(found.reflectance[~expected] == 0.0)
    # A plane through the whole neighbours' directions, 1-4 steps away, misses the normalised map only by
    # its curvature, second order in the 0.05 rad step (the neighbours surround the hole, so much of it
    # cancels): measured 0.0004 rad. The nearest neighbour's direction would be 0.05 rad off.
    cosine = np.einsum("rck,rck->rc", found.direction[HOLE], _directions()[HOLE])
    angle = np.arccos(np.clip(cosine, -1.0, 1.0))
    print(f"direction error: max {angle.max():.5f} rad")
    assert angle.max() < 0.002
    np.testing.assert_allclose(np.linalg.norm(found.direction[HOLE], axis=-1), 1.0, rtol=1e-12)


def test_a_mirror_that_saw_everything_is_left_alone() -> None:
    found = unseen_spots(**_mirror(seen_in_hole=REFLECTANCE * 0.95))
    assert not found.filled.any()


def test_a_deficit_towards_a_direction_the_stage_sees_is_the_objects_own() -> None:
    """Glass near its rim sends part of the beam into lobes too wide for spots: its field holds less in
    spots, and the direction its neighbours continue to is one the stage sees. Nothing is inferred."""
    seen_by_stage = _mirror()
    seen_by_stage["hidden"] = lambda directions: directions[:, 0] > 0.5  # only far off to +x is hidden
    assert not unseen_spots(**seen_by_stage).filled.any()


def test_diffuse_and_glossy_points_are_never_filled() -> None:
    diffuse = _mirror()
    diffuse["count"][:] = 0  # no compact spots: a diffuse object, with a darker patch of its own
    assert not unseen_spots(**diffuse).filled.any()
    glossy = _mirror()
    glossy["energy"][:, :, 0] = 0.5 * REFLECTANCE  # a spot with half the light: not a mirror's
    assert not unseen_spots(**glossy).filled.any()


def test_edges_and_isolated_points_are_left_alone() -> None:
    edge = _mirror()
    edge["alpha"][HOLE] = 0.5  # the beam partly passed: the deficit is the background's, not lost light
    assert not unseen_spots(**edge).filled.any()
    few = _mirror()
    few["count"][:] = 0
    few["count"][5:10, 6] = 1  # five mirror points in a column: too few to continue a direction from
    assert not unseen_spots(**few).filled.any()
    unknown = _mirror()
    unknown["alpha"][HOLE] = np.nan  # the matte unknown: counted as covered, as relighting counts it
    assert unseen_spots(**unknown).filled[HOLE].all()
