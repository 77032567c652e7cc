"""The ttc-assist command line: config, ttc --scenario, replay; one-line errors."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from daemon import config

ROOT = Path(__file__).resolve().parent.parent
LOG = ROOT / "data" / "carmen" / "aces-corrected.log.gz"


def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "daemon", *args], capture_output=True, text=True, cwd=cwd)


def write(tmp_path, data, name="scene.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return str(path)


def test_config_prints_the_effective_configuration_with_overrides():
    proc = cli("config", "--json", "--set", "proposed.T_th=5.0")
    assert proc.returncode == 0
    assert json.loads(proc.stdout)["proposed"]["T_th"] == 5.0


def test_ttc_scenario_with_points(tmp_path):
    pts = [[0.5, -0.6 + 0.01 * k] for k in range(66)]  # a block ahead, free on the left
    proc = cli("ttc", "--scenario", write(tmp_path, {"v": 0.4, "omega": 0.0, "points": pts}))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["case"] == 1 and out["f_v"] == 0.0 and out["f_omega"] > 0.0
    assert out["ttc"] == pytest.approx((0.5 - 0.225) / 0.4)
    assert len(out["arcs"]) == 21


def test_ttc_scenario_with_a_scan_and_the_conventional_method(tmp_path):
    n = 1081
    inc = math.radians(270) / (n - 1)
    a0 = -math.radians(135)
    ranges = [(1.0 / math.cos(a0 + k * inc)) if math.cos(a0 + k * inc) > 0.2 else None for k in range(n)]
    data = {
        "v": 0.4,
        "omega": 0.0,
        "method": "conventional",
        "scan": {"angle_min": a0, "angle_increment": inc, "ranges": ranges, "mount": [0.0, 0.0, 0.0]},
    }
    out = json.loads(cli("ttc", "--scenario", write(tmp_path, data)).stdout)
    assert out["method"] == "conventional" and out["case"] == 2
    c = config.load().conventional  # eq. 11: the wall 0.3 m inside the detection distance D_p
    assert out["f_v"] == pytest.approx(-c.K_p * c.L_p * (c.D_p - 0.3), rel=1e-3)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"v": "fast", "omega": 0.0, "points": []}, "v"),
        ({"v": 0.4, "points": []}, "omega"),
        ({"v": 0.4, "omega": 0.0}, "points"),
        ({"v": 0.4, "omega": 0.0, "points": [[1.0, "x"]]}, "points"),
        ({"v": 0.4, "omega": 0.0, "points": [], "colour": 1}, "colour"),
        ({"v": 0.4, "omega": 0.0, "points": [], "method": "magic"}, "method"),
        ("{not json", "JSON"),
    ],
)
def test_bad_scenario_is_one_line_naming_the_field(tmp_path, data, field):
    proc = cli("ttc", "--scenario", write(tmp_path, data))
    assert proc.returncode == 2
    assert field in proc.stderr and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_replay_prints_a_summary_and_writes_csv(tmp_path):
    csv_path = tmp_path / "t.csv"
    proc = cli("replay", str(LOG), "--csv", str(csv_path), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["scans"] == 440 and set(summary["methods"]) == {"proposed", "conventional"}
    assert csv_path.read_text().count("\n") == 441
    text = cli("replay", str(LOG)).stdout
    assert "proposed" in text and "case 0/1/2" in text


def test_replay_of_a_missing_log_is_one_line(tmp_path):
    proc = cli("replay", str(tmp_path / "nope.log"))
    assert proc.returncode == 2 and "nope.log" in proc.stderr and "Traceback" not in proc.stderr
