"""TTC (paper Fig. 5, eq. 14-21): hand-derived cases, and the compiled kernel against the readable one."""

import math

import numpy as np
import pytest

from daemon.assist import arcs_time_to_collision, time_to_collision, ttc, ttc_numba

D = 0.19


def wall_ahead(distance, half_span=2.0, spacing=0.01):
    ys = np.arange(-half_span, half_span + spacing / 2, spacing)
    return np.column_stack([np.full_like(ys, distance), ys])


@pytest.mark.parametrize("d, v", [(1.0, 0.5), (2.5, 0.45), (4.0, 0.1), (0.3, 0.2)])
def test_straight_toward_wall_is_distance_over_speed(d, v):
    assert time_to_collision(wall_ahead(d), v, 0.0) == pytest.approx(d / v)


@pytest.mark.parametrize("y", [0.19, -0.19, 0.25, -1.0])
def test_points_outside_the_band_never_collide_going_straight(y):
    pts = np.array([[1.0, y], [3.0, y]])
    assert time_to_collision(pts, 0.4, 0.0) == math.inf


def test_points_behind_are_ignored_going_straight():
    assert time_to_collision(np.array([[-1.0, 0.0]]), 0.4, 0.0) == math.inf


def test_small_omega_below_threshold_counts_as_straight():
    pts = np.array([[2.0, 0.15]])
    assert time_to_collision(pts, 0.5, 0.009) == pytest.approx(4.0)


@pytest.mark.parametrize("turn", [+1, -1], ids=["left", "right"])
@pytest.mark.parametrize("theta", [0.3, 1.0, math.pi / 2, 2.5])
def test_point_on_known_arc(turn, theta):
    v, radius = 0.4, 1.5
    omega = turn * v / radius
    # a point on the centre path after sweeping theta around the centre (0, turn*radius)
    pt = np.array([[radius * math.sin(theta), turn * radius * (1.0 - math.cos(theta))]])
    assert time_to_collision(pt, v, omega) == pytest.approx(radius * theta / v)


@pytest.mark.parametrize("turn", [+1, -1], ids=["left", "right"])
def test_arc_band_edges(turn):
    v, radius = 0.4, 1.5
    omega = turn * v / radius
    theta = 0.8
    for rho, hit in [(radius - 0.18, True), (radius + 0.18, True), (radius - 0.2, False), (radius + 0.2, False)]:
        pt = np.array([[rho * math.sin(theta), turn * (radius - rho * math.cos(theta))]])
        expected = radius * theta / v if hit else math.inf
        assert time_to_collision(pt, v, omega) == pytest.approx(expected)


def test_left_and_right_are_mirror_images():
    rng = np.random.default_rng(7)
    pts = rng.uniform(-3, 3, size=(500, 2))
    mirrored = pts * [1.0, -1.0]
    for omega in [0.05, 0.3, 1.2]:
        assert time_to_collision(pts, 0.4, omega) == pytest.approx(time_to_collision(mirrored, 0.4, -omega))


def test_turning_toward_an_obstacle_beside_the_robot():
    pts = np.array([[0.0, 1.0]])  # 1 m to the left
    assert time_to_collision(pts, 0.3, 0.0) == math.inf
    # a left circle of radius 0.5 passes through (0, 1) after half a turn
    assert time_to_collision(pts, 0.3, 0.6) == pytest.approx(0.5 * math.pi / 0.3)
    assert time_to_collision(pts, 0.3, -0.6) == math.inf


def test_touching_footprint_gives_zero():
    pts = np.array([[0.2, 0.1], [3.0, 0.0]])
    assert time_to_collision(pts, 0.3, 0.0, length=0.45) == 0.0
    assert time_to_collision(pts, 0.3, 0.8, length=0.45) == 0.0
    # just outside the bumper: distance from the front edge
    assert time_to_collision(np.array([[0.325, 0.0]]), 0.2, 0.0, length=0.45) == pytest.approx(0.1 / 0.2)


@pytest.mark.parametrize("v", [0.0, -0.2, -1e-9])
def test_stopped_rotating_or_reversing_is_inf(v):
    pts = wall_ahead(0.5)
    assert time_to_collision(pts, v, 1.0) == math.inf
    assert time_to_collision(pts, v, 0.0) == math.inf


def test_slow_spin_tends_to_rotation_time():
    # v -> 0+ with omega fixed: |r| -> 0, the swept area is a disc of radius ~D and
    # TTC = |r| theta / v -> theta / omega, the time to turn until the point is abeam (right
    # side, for a left turn).  A point straight behind is 3/4 of a turn away.
    pts = np.array([[-0.15, 0.0]])
    ttc = time_to_collision(pts, 1e-4, 1.0)
    assert ttc == pytest.approx(1.5 * math.pi / 1.0, rel=1e-3)


def test_empty_scan_is_inf():
    assert time_to_collision(np.zeros((0, 2)), 0.4, 0.2) == math.inf


def test_bad_points_shape_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        time_to_collision(np.zeros((3, 3)), 0.4, 0.0)
    with pytest.raises(ValueError, match="finite"):
        time_to_collision(np.array([[np.nan, 0.0]]), 0.4, 0.0)


def test_compiled_kernel_matches_the_readable_one_on_random_scenes():
    """Tolerance rtol 1e-12: the two evaluate the same operations, in the same order per pair."""
    import numba  # noqa: F401  (a test dependency: without it this test errors, it does not skip)

    rng = np.random.default_rng(2020)
    for _ in range(200):
        pts = rng.uniform(-4, 4, size=(rng.integers(0, 300), 2))
        v = rng.uniform(-0.05, 0.5)
        omegas = rng.uniform(-1.5, 1.5, size=9)
        omegas[0], omegas[1] = 0.0, 0.005  # straight, and below Omega_th
        kw = dict(length=rng.choice([0.0, 0.45]))
        want = arcs_time_to_collision(pts, v, omegas, **kw)
        got = ttc_numba.arcs_time_to_collision(pts, v, omegas, **kw)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)
        assert ttc_numba.time_to_collision(pts, v, omegas[2]) == pytest.approx(
            time_to_collision(pts, v, omegas[2]), rel=1e-12
        )


@pytest.mark.parametrize("pairs", [1, 50, 997])
def test_arcs_in_chunks_give_the_same_lengths_as_all_at_once(monkeypatch, pairs):
    """The chunk size bounds the temporaries only: any chunking gives bit-identical lengths."""
    rng = np.random.default_rng(13)
    pts = rng.uniform(-4, 4, size=(300, 2))
    radii = 1.0 / rng.uniform(-3, 3, size=41)
    radii[:3] = [0.1, -0.15, 50.0]  # the disc case |r| < D, and a near-straight arc
    monkeypatch.setattr(ttc, "PAIRS_PER_CHUNK", 10**9)
    whole = ttc.arc_path_lengths(pts, radii, D)
    assert np.isfinite(whole).sum() > 30  # most arcs hit a point: the comparison means something
    monkeypatch.setattr(ttc, "PAIRS_PER_CHUNK", pairs)
    np.testing.assert_array_equal(ttc.arc_path_lengths(pts, radii, D), whole)
