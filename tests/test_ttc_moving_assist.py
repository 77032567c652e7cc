"""The moving-obstacle prediction in the proposed assist (proposed.moving_obstacles): off is
today's assist bit for bit, on only ever shortens the TTC and reacts to a crossing person earlier.

The drive is scripted (open loop, so that both settings see the same scans and motions): a robot
at 0.3 m/s weaving slightly down a 6 m wide hall with a pillar, while a person 2 m ahead walks
slowly (0.25 m/s) into its way: in the robot's band from 3.4 s, where the front meets it at ~5.4 s.  The scans come from a ray caster written out here (circles and horizontal walls), so
that the reference outputs in tests/data/proposed_today.json depend only on this file and on the
assist.  They were written by ``python tests/test_ttc_moving_assist.py`` from the assist as it was
before the prediction existed (commit in the file).
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from daemon import config as config_mod
from daemon.assist import ProposedAssist
from daemon.assist.tracking import TrackerParams
from daemon.laws import make_assist
from robot_sim.kinematics import integrate_arc

GOLDEN = Path(__file__).parent / "data" / "proposed_today.json"
BEAMS = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 361)
WALL_Y = (3.0, -3.0)
PILLAR = (5.5, 0.45, 0.2)
DT = 0.025


def person_at(t: float) -> tuple[float, float, float]:
    return (2.0, 1.2 - 0.25 * t, 0.15)


def cast(pose, circles) -> np.ndarray:
    """Robot-frame points of the beams' first hits (walls y = +-1.5, circles), no-hit beams dropped."""
    x0, y0, th = pose
    a = th + BEAMS
    dx, dy = np.cos(a), np.sin(a)
    r = np.full(a.shape, np.inf)
    for wy in WALL_Y:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wy - y0) / dy
        r = np.where((t > 0) & (t < r), t, r)
    for cx, cy, rad in circles:
        wx, wy = x0 - cx, y0 - cy
        b = dx * wx + dy * wy
        disc = b * b - (wx * wx + wy * wy - rad * rad)
        t = -b - np.sqrt(np.maximum(disc, 0.0))
        r = np.where((disc >= 0) & (t > 0) & (t < r), t, r)
    keep = np.isfinite(r) & (r < 10.0)
    return np.column_stack([r[keep] * np.cos(BEAMS[keep]), r[keep] * np.sin(BEAMS[keep])])


def drive(steps: int = 200, person: bool = True):
    """The scripted inputs: [(points, v, omega, dt)]."""
    pose = (0.0, 0.0, 0.0)
    out = []
    for k in range(steps):
        t = k * DT
        omega = 0.05 * math.sin(0.8 * t)
        circles = [PILLAR, person_at(t)] if person else [PILLAR]
        out.append((cast(pose, circles), 0.3, omega, DT if k else 0.0))
        pose = integrate_arc(*pose, 0.3, omega, DT)
    return out


def outputs(law, inputs) -> list[dict]:
    rows = []
    for pts, v, w, dt in inputs:
        o = law.step(pts, v, w, dt)
        rows.append(
            {
                "f_v": o.f_v,
                "f_omega": o.f_omega,
                "case": o.case,
                "ttc": o.ttc,
                "arc_ttc": o.arc_ttc.tolist(),
                "chosen": o.chosen,
                "v_avo": o.v_avo,
            }
        )
    return rows


def law(**params) -> ProposedAssist:
    return ProposedAssist(half_width=0.19, length=0.45, f_max=5.0, compiled=False, **params)


def as_json(rows) -> str:
    return json.dumps(rows, allow_nan=True)


def test_off_reproduces_today_bit_for_bit():
    golden = json.loads(GOLDEN.read_text())
    got = json.loads(as_json(outputs(law(moving_obstacles=False), drive())))
    assert len(golden["rows"]) == len(got) == 200
    assert {r["case"] for r in golden["rows"]} >= {0, 1}  # the drive reaches the assist
    for k, (a, b) in enumerate(zip(golden["rows"], got)):
        assert a == b, f"step {k}"  # floats round-trip through repr: equal means bit for bit


def test_on_without_movers_is_off():
    inputs = drive(person=False)
    on = outputs(law(moving_obstacles=True), inputs)
    assert on == outputs(law(moving_obstacles=False), inputs)


def test_on_never_lengthens_the_ttc_and_sees_the_crossing_earlier():
    inputs = drive()
    on_law = law(moving_obstacles=True)
    on, off = outputs(on_law, inputs), outputs(law(moving_obstacles=False), inputs)
    assert all(a["ttc"] <= b["ttc"] for a, b in zip(on, off))
    first = lambda rows: next(k for k, r in enumerate(rows) if r["case"] != 0)  # noqa: E731
    assert first(on) < first(off)
    assert on_law.moving.tracks.state.shape[0] >= 1


def test_the_switch_is_declared_once_with_the_tracker_section():
    cfg = config_mod.load()
    assert cfg.proposed.moving_obstacles is False
    assert cfg.tracking == TrackerParams()
    assert make_assist(cfg).moving is None
    on = make_assist(cfg.replace("proposed", moving_obstacles=True).replace("tracking", horizon=2.0))
    assert on.moving.tracker.params.horizon == 2.0


@pytest.mark.parametrize(
    "override, key",
    [
        ("tracking.gate=-1", "tracking.gate"),
        ("tracking.confirm_hits=9", "tracking.confirm_hits"),
        ("proposed.moving_obstacles=1", "proposed.moving_obstacles"),
    ],
)
def test_bad_settings_are_named(override, key):
    with pytest.raises(config_mod.ConfigError) as err:
        config_mod.load(None, [override])
    assert key in str(err.value)


def test_run_time_toggle_keeps_the_filters():
    a = law(moving_obstacles=False)
    inputs = drive()
    for pts, v, w, dt in inputs[:60]:
        a.step(pts, v, w, dt)
    before = a.step(*inputs[60])
    a.update_params(type(a.params)(**{**vars(a.params), "moving_obstacles": True}))
    assert a.moving is not None
    after = a.step(*inputs[61])
    assert abs(after.f_omega - before.f_omega) < 0.5  # bumpless: the filters were not reset


def write_golden() -> None:  # pragma: no cover - run by hand, before the prediction existed
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    rows = outputs(ProposedAssist(half_width=0.19, length=0.45, f_max=5.0, compiled=False), drive())
    GOLDEN.write_text(json.dumps({"commit": commit, "rows": json.loads(as_json(rows))}, allow_nan=True) + "\n")


if __name__ == "__main__":  # pragma: no cover
    write_golden()
