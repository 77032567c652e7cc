"""robot_sim parameters: Table 1 defaults, units, validation."""

import dataclasses

import pytest

from daemon.params import ParamError, build, check, describe
from robot_sim.params import LrfParams, RobotParams

TABLE_1 = [  # name, value, unit (Masaki & Motoi 2020, Table 1)
    ("V_max", 0.45, "m/s"),
    ("V_min", 0.0, "m/s"),
    ("Omega_max", 1.5, "rad/s"),
    ("Omega_min", -1.5, "rad/s"),
    ("dV_max", 1.0, "m/s^2"),
    ("dOmega_max", 2.0, "rad/s^2"),
    ("D", 0.19, "m"),
]


@pytest.mark.parametrize("name, value, unit", TABLE_1)
def test_table1_defaults_and_units(name, value, unit):
    rows = {r["name"]: r for r in describe(RobotParams)}
    assert getattr(RobotParams(), name) == value
    assert rows[name]["unit"] == unit
    assert rows[name]["doc"]


def test_other_defaults():
    p, q = RobotParams(), LrfParams()
    assert (p.length, p.motion_rate_hz, p.world) == (0.45, 100.0, "course")
    assert (q.fov_deg, q.beams, q.rate_hz, q.range_min, q.range_max, q.noise_sigma, q.seed) == (
        270.0,
        1081,
        40.0,
        0.02,
        30.0,
        0.01,
        0,
    )
    assert (q.mount_x, q.mount_y, q.mount_yaw) == (0.15, 0.0, 0.0)
    check(p, "robot")
    check(q, "lrf")


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        RobotParams().V_max = 1.0


@pytest.mark.parametrize(
    "cls, section, values, key",
    [
        (RobotParams, "robot", {"V_min": 0.5}, "robot.V_min"),  # V_min >= V_max
        (RobotParams, "robot", {"Omega_min": 2.0}, "robot.Omega_min"),  # Omega_min >= Omega_max
        (RobotParams, "robot", {"V_max": 0.0}, "robot.V_max"),  # must be > 0
        (RobotParams, "robot", {"D": -0.1}, "robot.D"),
        (RobotParams, "robot", {"dV_max": "fast"}, "robot.dV_max"),
        (RobotParams, "robot", {"wheels": 2}, "robot.wheels"),  # unknown key
        (LrfParams, "lrf", {"range_min": 40.0}, "lrf.range_min"),  # range_min >= range_max
        (LrfParams, "lrf", {"beams": 0}, "lrf.beams"),
        (LrfParams, "lrf", {"beams": 10.5}, "lrf.beams"),
        (LrfParams, "lrf", {"noise_sigma": -0.01}, "lrf.noise_sigma"),
        (LrfParams, "lrf", {"fov_deg": 400.0}, "lrf.fov_deg"),
    ],
)
def test_bad_values_name_the_key(cls, section, values, key):
    with pytest.raises(ParamError) as exc:
        build(cls, values, section)
    assert exc.value.key == key


def test_build_accepts_ints_for_floats():
    p = build(RobotParams, {"V_max": 1, "motion_rate_hz": 200}, "robot")
    assert p.V_max == 1.0 and isinstance(p.V_max, float)
