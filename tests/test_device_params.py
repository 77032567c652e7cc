"""[device] / [operator] parameter declarations and validation."""

from __future__ import annotations

import dataclasses

import pytest

from daemon.params import ParamError, build, check, describe
from device_sim import DeviceParams, HapticDevice, OperatorParams


def test_defaults_are_valid():
    check(DeviceParams(), "device")
    check(OperatorParams(), "operator")


@pytest.mark.parametrize(
    "field, value",
    [
        ("M", 0.0),
        ("M_n", -0.5),
        ("K_t", 0.0),
        ("g_dob", 0.0),
        ("g_rfob", -1.0),
        ("L_max", 0.0),
        ("encoder_resolution", 0.0),
        ("f_max", 0.0),
        ("I_max", -1.0),
        ("coulomb_friction", -0.1),
        ("rate_hz", 10.0),
        ("K_f", 0.0),
        ("B_v", -1.0),
        ("ramp_s", -0.01),
    ],
)
def test_check_rejects_out_of_range_naming_the_field(field, value):
    bad = dataclasses.replace(DeviceParams(), **{field: value})
    with pytest.raises(ParamError) as e:
        check(bad, "device")
    assert e.value.key == f"device.{field}"
    assert field in str(e.value)


@pytest.mark.parametrize("field, value", [("K_h", -1.0), ("B_h", 1.0e4)])
def test_operator_check_rejects(field, value):
    with pytest.raises(ParamError) as e:
        check(dataclasses.replace(OperatorParams(), **{field: value}), "operator")
    assert e.value.key == f"operator.{field}"


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"I_max": 0.5}, "device.I_max"),  # 8 N/A·0.5 A < f_max = 5 N
        ({"end_stop_stiffness": 1.0e6}, "device.end_stop_stiffness"),  # unstable plant step
        ({"friction_v_eps": 1e-5}, "device.friction_v_eps"),
        ({"g_dob": 5000.0}, "device.g_dob"),  # above π·rate_hz
    ],
)
def test_cross_field_validation(changes, key):
    with pytest.raises(ParamError) as e:
        check(dataclasses.replace(DeviceParams(), **changes), "device")
    assert e.value.key == key


def test_device_constructor_validates():
    with pytest.raises(ParamError, match="g_vel"):
        HapticDevice(dataclasses.replace(DeviceParams(), g_vel=0.0), V_max=0.45, Omega_max=1.5)
    with pytest.raises(ParamError, match="operator.K_h"):
        # hand + end stop too stiff for the 1 ms plant step even though K_h is in range
        HapticDevice(
            dataclasses.replace(DeviceParams(), end_stop_stiffness=9.5e5, M=1.0),
            OperatorParams(K_h=1.0e5),
            V_max=0.45,
            Omega_max=1.5,
        )


def test_build_from_config_values():
    p = build(DeviceParams, {"K_f": 2.5, "L_max": 0.04}, "device")
    assert p.K_f == 2.5 and p.L_max == 0.04
    with pytest.raises(ParamError) as e:
        build(DeviceParams, {"Kf": 2.5}, "device")
    assert e.value.key == "device.Kf"


def test_every_parameter_has_unit_and_doc():
    for cls in (DeviceParams, OperatorParams):
        for row in describe(cls):
            # numbers carry a unit; choices and switches (str, bool) need none
            assert row["unit"] or row["type"] in ("str", "bool"), row["name"]
            assert len(row["doc"]) > 20, row["name"]
    names = {r["name"] for r in describe(DeviceParams)}
    # paper names where the paper names the quantity
    assert {"K_f", "L_max", "M", "M_n", "K_t", "K_tn", "f_max", "I_max", "B_v"} <= names
    assert "V_max" not in names and "Omega_max" not in names  # robot section


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DeviceParams().M = 1.0  # type: ignore[misc]
