"""Configuration: one schema, validated on load, errors naming the key and the file."""

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from daemon import config

ROOT = Path(__file__).resolve().parent.parent


def test_shipped_config_toml_is_the_schema_defaults():
    shipped = config.load(ROOT / "config.toml")
    assert shipped.to_dict() == config.load().to_dict()
    # and it is literally what `ttc-assist config` generates (units and docs included)
    assert (ROOT / "config.toml").read_text() == config.to_toml(config.load()) + "\n"


def test_every_table_parameter_appears_under_its_paper_name():
    d = config.load().to_dict()
    table1 = {
        "V_max": 0.45,
        "V_min": 0.0,
        "Omega_max": 1.5,
        "Omega_min": -1.5,
        "dV_max": 1.0,
        "dOmega_max": 2.0,
        "D": 0.19,
    }
    assert {k: d["robot"][k] for k in table1} == table1
    table2 = {"Omega_th": 0.01, "R_th": 0.7, "N": 21, "T_th": 10.0, "G_LPF": 1.0}
    assert {k: d["proposed"][k] for k in table2} == table2
    assert {k: d["conventional"][k] for k in ("L_p", "D_p")} == {"L_p": 0.7, "D_p": 0.7}
    # the gains are there under their paper names, in newtons (derived in docs/interpretation.md)
    assert {"K_v", "K_omega"} <= set(d["proposed"]) and "K_p" in d["conventional"]


@pytest.mark.parametrize(
    "toml, key, words",
    [
        ("[robot]\nV_max = 'fast'\n", "robot.V_max", "expected a number"),
        ("[proposed]\nN = 2.5\n", "proposed.N", "expected an integer"),
        ("[proposed]\nT_th = -1.0\n", "proposed.T_th", "must be >"),
        ("[lrf]\nbeams = 0\n", "lrf.beams", "must be >="),
        ("[assist]\nmethod = 'magic'\n", "assist.method", "must be one of"),
        ("[robot]\nV_maxx = 1.0\n", "robot.V_maxx", "unknown key"),
        ("[robto]\nV_max = 1.0\n", "robto", "unknown section"),
        ("[zenoh]\nmulticast_scouting = 1\n", "zenoh.multicast_scouting", "true or false"),
        ('[latency."robot/scann"]\ndelay_ms = 5.0\n', "latency.robot/scann", "unknown link"),
        ('[latency."robot/scan"]\nloss = 2.0\n', 'latency."robot/scan".loss', "must be <="),
        ("[proposed]\nN = 20\n", "proposed.N", "odd"),
        ("[timeouts]\ncmd_vel = 1e9\n", "timeouts.cmd_vel", "must be <= 0.5 s"),
        ("[timeouts]\nforce = 3600\n", "timeouts.force", "must be <= 0.5 s"),
        ("[timeouts]\nscan = inf\n", "timeouts.scan", "must be finite"),
    ],
)
def test_bad_values_are_rejected_naming_key_and_file(tmp_path, toml, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(config.ConfigError) as err:
        config.load(path)
    assert err.value.key == key
    assert str(path) in str(err.value) and words in str(err.value)


def test_toml_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[robot\n")
    with pytest.raises(config.ConfigError, match="broken.toml.*not valid TOML"):
        config.load(path)


def test_set_overrides_any_key_and_is_validated():
    cfg = config.load(None, ["robot.V_max=0.3", "assist.method=conventional", "latency.robot/scan.delay_ms=80"])
    assert cfg.robot.V_max == 0.3 and cfg.assist.method == "conventional"
    assert cfg.latency.of("robot/scan").delay_ms == 80.0
    with pytest.raises(config.ConfigError) as err:
        config.load(None, ["proposed.T_th=zero"])
    assert err.value.key == "proposed.T_th"


def test_cli_reports_bad_config_in_one_line_with_exit_2(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[device]\nL_max = -0.1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "daemon", "config", "--config", str(path)], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "device.L_max" in proc.stderr and str(path) in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "value, words",
    [
        ("[" * 3000, "nested deeper than 8"),
        ("{a=" * 1000, "nested deeper than 8"),
        ("1" * 5000, "value too long (5000 characters"),
    ],
)
def test_a_value_too_long_or_too_deep_is_refused_before_the_toml_parser(monkeypatch, value, words):
    monkeypatch.setattr(config.tomllib, "loads", lambda *a: pytest.fail("the value reached the TOML parser"))
    with pytest.raises(config.ConfigError) as err:
        config.parse_override(f"timeouts.cmd_vel={value}")
    assert err.value.key == "timeouts.cmd_vel" and words in err.value.message


@pytest.mark.parametrize("value", ["{" + ".".join(["a"] * 1500) + " = 1}", "[{a.b.c.d.e.f.g.h = 1}]"])
def test_a_value_nested_by_dotted_keys_is_refused_after_parsing_without_recursion(value):
    with pytest.raises(config.ConfigError) as err:
        config.load(None, [f"timeouts.cmd_vel={value}"])
    assert err.value.key == "timeouts.cmd_vel" and "nested deeper than 8" in err.value.message


def test_a_config_file_nested_too_deeply_is_one_error_naming_the_file(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("[timeouts]\ncmd_vel = " + "[" * 3000 + "]" * 3000 + "\n")
    with pytest.raises(config.ConfigError, match="deep.toml: nested too deeply"):
        config.load(path)


def test_values_within_the_limits_still_parse():
    assert config.parse_override("proposed.T_th=5") == (["proposed", "T_th"], 5)
    assert config.parse_override("x.y=" + "[" * 8 + "]" * 8)[1] == [[[[[[[[]]]]]]]]
    assert config.nesting_depth('[1, {a = "]"}]') == 2


def test_every_timeout_is_bounded_by_the_safe_limit_and_says_why():
    for row in config.describe(config.TimeoutParams):
        if row["name"] != "force_ramp":
            assert row["hi"] == config.SAFE_TIMEOUT_S and "safety" in row["doc"], row


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet='[]{}.a=,1 "', max_size=3000), st.sampled_from([1, 7, 8, 9, 100, 1500]))
def test_no_value_text_raises_anything_but_a_config_error(text, dots):
    """Brackets, inline tables, dotted keys and strings in any mix: parsed or one ConfigError."""
    for value in (text, "{" + ".".join(["a"] * dots) + " = 1}", "[" + text[:50] + "]"):
        try:
            config.load(None, [f"timeouts.cmd_vel={value}"])  # parsed and validated
        except config.ConfigError as err:
            assert err.key == "timeouts.cmd_vel"
