"""Velocity command generator, eq. 7-8."""

from __future__ import annotations

import pytest

from device_sim import VelocityCommandGenerator

V_MAX, W_MAX, L_MAX = 0.45, 1.5, 0.05  # Table 1 maxima, 50 mm stroke


@pytest.fixture
def gen():
    return VelocityCommandGenerator(V_MAX, W_MAX, L_MAX)


@pytest.mark.parametrize(
    "x1, x2, v, w",
    [
        (0.0, 0.0, 0.0, 0.0),
        (0.025, 0.0, 0.225, 0.0),  # half stroke → half V_max: 0.45·0.025/0.05
        (0.01, -0.01, 0.09, -0.3),  # 0.45·0.2, 1.5·(−0.2)
        (0.05, 0.05, 0.45, 1.5),  # full stroke → the maxima
        (-0.02, 0.04, -0.18, 1.2),  # reverse is passed through (the robot clips at V_min)
        (0.0512, -0.06, 0.45, -1.5),  # beyond the stroke (end-stop pad) → saturated
        (-1.0, 1.0, -0.45, 1.5),
    ],
)
def test_eq_7_8_hand_values(gen, x1, x2, v, w):
    vc, wc = gen.command(x1, x2)
    assert vc == pytest.approx(v, abs=1e-12)
    assert wc == pytest.approx(w, abs=1e-12)


def test_signs(gen):
    v, w = gen.command(0.001, 0.001)
    assert v > 0.0  # pushing axis 1 forward drives forward
    assert w > 0.0  # pushing axis 2 left turns left (counter-clockwise)
    v, w = gen.command(-0.001, -0.001)
    assert v < 0.0 and w < 0.0


def test_linear_inside_the_stroke(gen):
    for k in range(-50, 51):
        x = k * 1e-3
        v, w = gen.command(x, x)
        assert v == pytest.approx(V_MAX * x / L_MAX, abs=1e-12)
        assert w == pytest.approx(W_MAX * x / L_MAX, abs=1e-12)


@pytest.mark.parametrize("args", [(0.0, 1.5, 0.05), (0.45, -1.0, 0.05), (0.45, 1.5, 0.0)])
def test_rejects_nonpositive_limits(args):
    with pytest.raises(ValueError):
        VelocityCommandGenerator(*args)
