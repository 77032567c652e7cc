"""The proposed assist (Fig. 6, eq. 22-33): cases, forces, filter, hysteresis, safety."""

import math

import numpy as np
import pytest

from daemon.assist import ProposedAssist, ProposedParams
from daemon.assist.lpf import FirstOrderLowPass
from daemon.assist.proposed import candidate_angles, candidate_curvatures, candidate_ranges
from daemon.params import ParamError
import scenes

DT = 0.025  # one 40 Hz scan


def run(assist, points, v, omega, steps, dt=DT):
    out = None
    for _ in range(steps):
        out = assist.step(points, v, omega, dt)
    return out


def test_candidate_arcs_follow_eq_24_to_27():
    theta = candidate_angles(21)
    assert theta[0] == pytest.approx(-math.pi / 2) and theta[10] == 0.0 and theta[20] == pytest.approx(math.pi / 2)
    k = candidate_curvatures(21, 0.7)
    # r_i = R_th / (2 sin theta_i): the tightest arcs have radius R_th / 2
    assert 1.0 / k[20] == pytest.approx(0.35) and 1.0 / k[0] == pytest.approx(-0.35) and k[10] == 0.0
    # omega_i = v_res / r_i
    out = ProposedAssist().step(scenes.block_ahead_right(), 0.4, 0.0, DT)
    np.testing.assert_allclose(out.arc_omega, 0.4 * k)
    # each chord has length R_th: centre-path length R_th * theta / sin(theta)
    assert candidate_ranges(21, 0.7)[10] == pytest.approx(0.7)
    assert candidate_ranges(21, 0.7)[20] == pytest.approx(0.7 * math.pi / 2)


@pytest.mark.parametrize("v, omega", [(0.4, 0.0), (0.45, 0.2)])
def test_open_space_is_case_0_with_zero_force(v, omega):
    out = run(ProposedAssist(), scenes.open_space(), v, omega, 40)
    assert (out.case, out.f_v, out.f_omega, out.ttc) == (0, 0.0, 0.0, math.inf)


def test_far_wall_beyond_t_th_is_case_0():
    out = ProposedAssist().step(scenes.scene(scenes.segment(5.0, -2, 5.0, 2)), 0.45, 0.0, DT)
    assert out.ttc == pytest.approx(5.0 / 0.45) and out.case == 0 and out.f_v == out.f_omega == 0.0


# Canonical scenes: robot at 0.4 m/s going straight, default parameters (T_th = 10 s, so
# v * T_th = 4 m ahead is where the assist starts to care).


@pytest.mark.parametrize("distance", [0.5, 1.0, 2.0, 3.5])
def test_obstacle_ahead_with_one_side_free_is_case_1_turning_to_the_free_side(distance):
    assist = ProposedAssist()
    pts = scenes.block_ahead_right(distance)
    out = assist.step(pts, 0.4, 0.0, DT)
    assert out.case == 1 and out.ttc <= assist.params.T_th
    assert out.f_v == 0.0  # eq. 28
    assert out.f_omega > 0.0  # pushes toward a left turn, where it is free
    assert out.arc_omega[out.chosen] > 0.0
    assert out.arc_ttc[out.chosen] >= assist.params.T_th
    # the chosen arc is the safe one closest to the current motion (minimal change)
    safe = np.flatnonzero(out.arc_ttc >= assist.params.T_th)
    assert out.chosen == safe[np.argmin(np.abs(out.arc_omega[safe]))]
    # the force grows through the LPF toward K_omega (omega_p - omega_res) (eq. 29-30): after one
    # time constant 1 / G_LPF it has covered 1 - 1/e of the way, monotonically
    target = assist.params.K_omega * out.arc_omega[out.chosen]
    tau_steps = round(1.0 / assist.params.G_LPF / DT)
    forces = [out.f_omega] + [assist.step(pts, 0.4, 0.0, DT).f_omega for _ in range(tau_steps - 1)]
    assert all(b > a for a, b in zip(forces, forces[1:]))
    assert forces[-1] == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=1e-9)


@pytest.mark.parametrize("depth", [0.45, 1.0, 2.0, 3.5])
def test_corridor_closed_ahead_is_case_2_slowing_down(depth):
    assist = ProposedAssist()
    out = run(assist, scenes.dead_end(depth=depth), 0.4, 0.0, 4)
    assert out.case == 2 and out.f_v < 0.0
    assert np.all(out.arc_ttc < assist.params.T_th)


@pytest.mark.parametrize(
    "scene", [scenes.block_ahead_right, lambda d: scenes.dead_end(depth=d)], ids=["block", "dead end"]
)
def test_the_same_obstacle_beyond_v_t_th_is_case_0(scene):
    out = run(ProposedAssist(), scene(0.225 + 0.4 * 10.0 + 0.05), 0.4, 0.0, 10)
    assert out.ttc > 10.0 and (out.case, out.f_v, out.f_omega) == (0, 0.0, 0.0)


def test_the_motion_that_triggered_the_assist_is_never_the_chosen_arc():
    # A wall 3 m ahead (TTC 6.9 s): the straight arc has the same TTC as the current motion, so
    # it is not safe; a gentle left or right arc is, and the force asks for it.
    pts = scenes.scene(scenes.segment(3.0, -1, 3.0, 1))
    out = run(ProposedAssist(), pts, 0.4, 0.0, 20)
    assert out.case == 1 and out.chosen != 10 and out.arc_ttc[10] == pytest.approx(out.ttc)
    assert abs(out.f_omega) > 0.0 and out.f_v == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_random_scenes_case_1_and_2_choose_better_arcs_and_ask_for_a_change(seed):
    """Whenever the case is 1 or 2, the chosen arc's TTC exceeds TTC_res (Case 1) or is the
    largest available (Case 2), and the force target is not zero: the chosen omega differs from
    omega_res (Case 1), v_avo < v_res (Case 2).  States carry over (hysteresis bands included)."""
    rng = np.random.default_rng(seed)
    assist = ProposedAssist(length=0.45)
    seen = {0: 0, 1: 0, 2: 0}
    for k in range(300):
        if k % 20 == 0:
            assist.reset()
        kind = rng.integers(3)
        if kind == 0:
            pts = rng.uniform(-5, 5, size=(rng.integers(0, 200), 2))
            pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.4]  # not touching
        elif kind == 1:
            pts = scenes.dead_end(depth=rng.uniform(0.4, 4.0), half_width=rng.uniform(0.3, 1.0))
        else:
            pts = scenes.block_ahead_right(rng.uniform(0.4, 5.0)) * [1, rng.choice([-1, 1])]
        v, w = rng.uniform(0.05, 0.45), rng.choice([0.0, rng.uniform(-1.0, 1.0)])
        out = assist.step(pts, v, w, DT)
        seen[out.case] += 1
        if out.case == 1:
            assert out.arc_ttc[out.chosen] > out.ttc and out.arc_ttc[out.chosen] >= 10.0
            assert out.arc_omega[out.chosen] != w
        elif out.case == 2:
            assert out.arc_ttc[out.chosen] == out.arc_ttc.max()
            assert out.v_avo < v
    assert min(seen.values()) > 20  # every case visited often


def test_mirror_scene_pushes_the_other_way():
    left = run(ProposedAssist(), scenes.block_ahead_right(), 0.4, 0.0, 20)
    right = run(ProposedAssist(), scenes.block_ahead_right() * [1, -1], 0.4, 0.0, 20)
    assert right.case == 1 and right.f_omega == pytest.approx(-left.f_omega)


def test_dead_end_is_case_2_slowing_down():
    assist = ProposedAssist()
    out = run(assist, scenes.dead_end(), 0.4, 0.0, 40)
    assert out.case == 2
    assert out.f_v < 0.0
    assert np.all(out.arc_ttc < assist.params.T_th)
    q = int(np.argmax(out.arc_ttc))
    assert out.arc_ttc[out.chosen] == out.arc_ttc[q]
    # eq. 31: v_avo = v_res * TTC_q / T_th, below v_res, with T_th -> (1 + 0.1) T_th, the TTC at
    # which the assist releases (docs/interpretation.md)
    assert out.v_avo == pytest.approx(0.4 * out.arc_ttc[q] / (1.1 * assist.params.T_th))
    assert out.v_avo < 0.4


def test_case_2_force_converges_to_eq_32_through_the_filter():
    assist = ProposedAssist(K_v=6.0, G_LPF=1.0)
    out = run(assist, scenes.dead_end(), 0.4, 0.0, 400)  # 10 s >> 1 / G_LPF
    assert out.f_v == pytest.approx(6.0 * (out.v_avo - 0.4), rel=1e-3)


def test_case_2_inside_the_hysteresis_band_still_slows_down():
    # The best arc reaches 10.4 s: above T_th but below (1 + 0.1) T_th, so once in Case 2 the
    # assist stays there, and eq. 31 aims at 11 s: v_avo = v * 10.4 / 11 < v (eq. 31 with T_th
    # would ask for more speed).
    assist = ProposedAssist(hysteresis=0.1)
    run(assist, scenes.dead_end(depth=1.0), 0.4, 0.0, 2)
    assert assist.case == 2
    pts = scenes.dead_end(depth=0.225 + 0.4 * 10.4, half_width=0.6)
    out = assist.step(pts, 0.4, 0.0, DT)
    assert out.case == 2 and 10.0 < out.arc_ttc.max() < 11.0
    assert out.v_avo == pytest.approx(0.4 * out.arc_ttc[out.chosen] / 11.0) and out.v_avo < 0.4


def test_case_2_turns_toward_the_opening():
    # dead end whose end wall is slanted, deeper on the left: the best arc is a left one
    pts = scenes.scene(
        scenes.segment(-0.6, 0.6, 0.65, 0.6),
        scenes.segment(0.65, 0.6, 0.3, -0.6),
        scenes.segment(0.3, -0.6, -0.6, -0.6),
    )
    out = run(ProposedAssist(), pts, 0.4, 0.0, 40)
    assert out.case == 2 and out.arc_omega[out.chosen] > 0.0 and out.f_omega > 0.0


@pytest.mark.parametrize("seed", range(5))
def test_case_2_never_pushes_toward_the_obstacle(seed):
    """f_v <= 0 always in Case 2, and reversing or turning on the spot gets no force."""
    rng = np.random.default_rng(seed)
    assist = ProposedAssist()
    for _ in range(100):
        depth = rng.uniform(0.3, 0.7)
        pts = scenes.dead_end(depth=depth, half_width=rng.uniform(0.25, 0.6))
        v = rng.uniform(0.05, 0.45)
        out = assist.step(pts, v, rng.uniform(-1.0, 1.0), DT)
        if out.case == 2:
            assert out.f_v <= 0.0 and out.v_avo <= v
    for v_back in (0.0, -0.1):
        fresh = ProposedAssist()
        out = run(fresh, scenes.dead_end(), v_back, 0.8, 40)
        assert (out.case, out.f_v, out.f_omega) == (0, 0.0, 0.0)


def test_force_decays_through_the_filter_after_danger():
    assist = ProposedAssist(G_LPF=1.0)
    f0 = run(assist, scenes.block_ahead_right(), 0.4, 0.0, 200).f_omega
    assert f0 > 0.1
    forces = [assist.step(scenes.open_space(), 0.4, 0.0, DT).f_omega for _ in range(200)]
    assert assist.case == 0
    assert all(b < a for a, b in zip(forces, forces[1:]))  # monotone, no step
    t = DT * np.arange(1, 201)
    np.testing.assert_allclose(forces, f0 * np.exp(-t), rtol=1e-9)  # exact first-order decay
    assert forces[-1] < 0.01 * f0


def test_case_does_not_chatter_around_t_th():
    # TTC of the straight path hovers within +-3 % of T_th: the case changes once, not per scan.
    assist = ProposedAssist(T_th=10.0, hysteresis=0.1)
    pts = scenes.scene(scenes.segment(4.0, -1, 4.0, 1))
    rng = np.random.default_rng(1)
    cases = []
    for k in range(400):
        ttc_target = 10.0 * (1.0 + 0.03 * math.sin(0.3 * k) + 0.005 * rng.standard_normal())
        cases.append(assist.step(pts, 4.0 / ttc_target, 0.0, DT).case)
    switches = sum(a != b for a, b in zip(cases, cases[1:]))
    assert switches <= 1
    # without hysteresis the same input does chatter (the test would catch its removal)
    bare = ProposedAssist(T_th=10.0, hysteresis=0.0)
    rng = np.random.default_rng(1)
    cases = [
        bare.step(pts, 4.0 / (10.0 * (1.0 + 0.03 * math.sin(0.3 * k) + 0.005 * rng.standard_normal())), 0.0, DT).case
        for k in range(400)
    ]
    assert sum(a != b for a, b in zip(cases, cases[1:])) > 10


@pytest.mark.parametrize("seed", range(3))
def test_forces_never_exceed_the_device_limit(seed):
    rng = np.random.default_rng(seed)
    assist = ProposedAssist(f_max=0.5, K_v=50.0, K_omega=20.0)
    for _ in range(300):
        pts = rng.uniform(-1.5, 1.5, size=(rng.integers(0, 300), 2))
        out = assist.step(pts, rng.uniform(-0.1, 0.45), rng.uniform(-1.5, 1.5), DT)
        assert abs(out.f_v) <= 0.5 and abs(out.f_omega) <= 0.5


@pytest.mark.parametrize("dt", [0.001, 0.025, 0.1, 0.7])
def test_lpf_is_exact_for_any_step(dt):
    lpf = FirstOrderLowPass(cutoff=2.0)
    for k in range(1, 20):
        assert lpf.step(1.0, dt) == pytest.approx(1.0 - math.exp(-2.0 * dt * k), rel=1e-12)


@pytest.mark.parametrize(
    "bad, key", [({"N": 20}, "N"), ({"T_th": 0.0}, "T_th"), ({"K_v": -1.0}, "K_v"), ({"compiled": "yes"}, "compiled")]
)
def test_invalid_parameters_are_rejected_naming_the_key(bad, key):
    with pytest.raises(ParamError) as err:
        ProposedAssist(**bad)
    assert err.value.key == key


def test_paper_defaults():
    p = ProposedParams()  # Table 2, except the gains (in newtons, derived in docs/interpretation.md)
    assert (p.Omega_th, p.R_th, p.N, p.T_th, p.G_LPF) == (0.01, 0.7, 21, 10.0, 1.0)
