"""The gains are derived, not guessed (docs/interpretation.md): through the simulated device
(eq. 7-10, DOB, RFOB, friction, encoder) a hand holding the handle still with a relaxed arm
(van Beek et al. 2015: K = 135 N/m, B = 6.45 N s/m) yields half the velocity change the law
asks for, a stiff grip (3 x K) a sixth; and the conventional gain follows the same rule."""

import dataclasses

import pytest

import scenes
from daemon.config import load
from daemon.laws import make_assist
from device_sim.device import HapticDevice

CFG = load(None)
DT = 0.025
RELAXED, STIFF, B_ARM = 135.0, 405.0, 6.45


def settled_assist(points, steps=400):
    """The proposed law after 10 s (ten LPF time constants) on a static scene at 0.4 m/s."""
    law = make_assist(CFG, "proposed")
    for _ in range(steps):
        out = law.step(points, 0.4, 0.0, DT)
    return out


def device_commands(f_v, f_omega, k_arm, seconds=1.5):
    """(v_cmd, omega_cmd) once the device holding those forces has settled, the hand's intent at
    the handle's centre (so the commands are the change the force makes)."""
    operator = dataclasses.replace(CFG.operator, K_h=k_arm, B_h=B_ARM)
    dev = HapticDevice(CFG.device, operator, V_max=CFG.robot.V_max, Omega_max=CFG.robot.Omega_max)
    dev.activate()
    for _ in range(int(seconds / 1e-3)):
        out = dev.step(1e-3, f_v, f_omega, 0.0, 0.0)
    return out.v_cmd, out.omega_cmd


@pytest.mark.parametrize("k_arm, fraction", [(RELAXED, 0.5), (STIFF, 1 / 6)], ids=["relaxed", "stiff"])
def test_a_case_1_force_turns_the_robot_by_the_stated_fraction(k_arm, fraction):
    out = settled_assist(scenes.block_ahead_right(2.0))  # an obstacle 2 m ahead, left free
    assert out.case == 1
    asked = out.arc_omega[out.chosen] - 0.0
    assert out.f_omega == pytest.approx(CFG.proposed.K_omega * asked, rel=1e-3)
    _, omega_cmd = device_commands(0.0, out.f_omega, k_arm)
    assert omega_cmd == pytest.approx(fraction * asked, rel=0.02)


@pytest.mark.parametrize("k_arm, fraction", [(RELAXED, 0.5), (STIFF, 1 / 6)], ids=["relaxed", "stiff"])
def test_a_case_2_force_slows_the_robot_by_the_stated_fraction(k_arm, fraction):
    out = settled_assist(scenes.dead_end(depth=2.0))  # a corridor closed 2 m ahead
    assert out.case == 2
    asked = out.v_avo - 0.4
    v_cmd, _ = device_commands(out.f_v, 0.0, k_arm)
    assert v_cmd == pytest.approx(fraction * asked, rel=0.02)


def test_the_gains_follow_the_rule_half_through_a_relaxed_arm():
    p, c = CFG.proposed, CFG.conventional
    stroke = CFG.device.L_max
    assert p.K_v == pytest.approx(0.5 * RELAXED * stroke / CFG.robot.V_max)
    assert p.K_omega == pytest.approx(0.5 * RELAXED * stroke / CFG.robot.Omega_max)
    # the conventional method's largest force per obstacle is the proposed one's at full speed
    assert c.K_p * c.L_p * c.D_p == pytest.approx(p.K_v * CFG.robot.V_max, rel=0.01)
    assert p.K_v * CFG.robot.V_max < CFG.device.f_max
