"""Moving obstacles in the running system (virtual time, the real node code): a mover walking
into a stopped robot is a collision, runs are deterministic, the recording holds the movers and
their ground truth, and a restarted robot continues the movers' clock."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from daemon import config
from daemon.messages import CmdVel, Movers, RobotEvent, Scan
from daemon.virtual import VirtualSystem

# A robot at the origin facing +x; a person walks along y = 0 from x = 3 m towards -x at 1 m/s
# ("once"): it touches the 0.45 m long footprint when its centre is 0.225 + 0.15 m from the
# robot's, at t = 3 - 0.375 = 2.625 s, and leaves it 0.75 m later, at 3.375 s.
WALK_IN = """
start_pose = [0.0, 0.0, 0.0]
start_line = [[0.5, -1.0], [0.5, 1.0]]
finish_line = [[4.0, -1.0], [4.0, 1.0]]
route = [[0.0, 0.0], [4.0, 0.0]]

[[segments]]
a = [-5.0, 2.0]
b = [5.0, 2.0]

[[movers]]
name = "walker"
shape = "circle"
radius = 0.15
waypoints = [[3.0, 0.0], [-3.0, 0.0]]
speed = 1.0
mode = "once"
"""


def make(*overrides: str, nodes=None, seed: int = 0) -> VirtualSystem:
    kw = {} if nodes is None else {"nodes": nodes}
    return VirtualSystem(config.load(None, list(overrides)), seed=seed, **kw)


def drain(box) -> list:
    out = []
    while (m := box.try_recv()) is not None:
        out.append(m)
    return out


@pytest.fixture()
def walk_in(tmp_path):
    p = tmp_path / "walk_in.toml"
    p.write_text(WALK_IN)
    return str(p)


@pytest.mark.parametrize("compiled", ["true", "false"])  # the numba kernels and the readable ones
def test_a_mover_walking_into_a_stopped_robot_is_one_collision(walk_in, compiled):
    over = (f"robot.compiled={compiled}", f"lrf.compiled={compiled}")
    vs = make(f"robot.world={walk_in}", *over, nodes=("robot",))  # nobody commands: the robot stands
    events = vs.bus().inbox(f"{vs.ns}/robot/event", size=100)
    vs.run(2.6)
    assert vs.robot.collisions == 0 and not vs.robot.in_contact
    vs.run(2.65)  # 2.625 s passed within this step
    assert vs.robot.collisions == 1 and vs.robot.in_contact
    vs.run(3.3)
    assert vs.robot.collisions == 1 and vs.robot.in_contact  # one contact, counted once
    vs.run(6.0)
    assert vs.robot.collisions == 1 and not vs.robot.in_contact  # it walked on through
    kinds = [RobotEvent.from_bytes(p).kind for _k, p, _t in drain(events)]
    assert kinds == ["collision"]
    x, y, th = vs.robot.state_xy.pose
    assert (x, y, th) == (0.0, 0.0, 0.0)  # the robot never moved
    st = vs.status("robot")
    assert st["collisions"] == 1 and st["movers"] == [[-3.0, 0.0, 0.0, 0.0]]
    assert st["mover_collisions"] == 1 and st["struck_by_mover"] == 1  # it walked into the robot


STANDING = WALK_IN.replace("waypoints = [[3.0, 0.0], [-3.0, 0.0]]", "waypoints = [[1.0, 0.0], [1.0, 1.0]]").replace(
    'mode = "once"', 'mode = "once"\ndelay = 3600.0'
)


def test_driving_into_a_standing_person_is_a_mover_collision_not_a_strike(tmp_path):
    """A person stands at (1, 0) (it waits out a long delay); the robot drives at it at 0.3 m/s:
    one collision, a mover's, and not a strike (the robot's own step made the contact)."""
    p = tmp_path / "standing.toml"
    p.write_text(STANDING)
    vs = make(f"robot.world={p}", nodes=("robot",))
    cmd = vs.bus().publisher(f"{vs.ns}/device/cmd_vel")
    seq = iter(range(1, 10**6))
    vs.on_sample(0.01, lambda s: cmd.put(CmdVel(seq=next(seq), t=s.now_ns, v=0.3, omega=0.0).to_bytes()))
    vs.run(6.0)
    r = vs.robot
    assert (r.collisions, r.mover_collisions, r.struck_by_mover) == (1, 1, 0)
    front = r.state_xy.x + 0.5 * vs.config.robot.length
    assert 0.84 < front < 0.85 + 1e-9  # stopped at the person's near side (1 - 0.15 m)


def test_the_scan_and_the_ground_truth_follow_the_mover(walk_in):
    vs = make(f"robot.world={walk_in}", "lrf.noise_sigma=0", nodes=("robot",))
    scans = vs.bus().inbox(f"{vs.ns}/robot/scan", size=1000)
    truth = vs.bus().inbox(f"{vs.ns}/robot/movers", size=1000)
    vs.run(2.0)
    s = [Scan.from_bytes(p) for _k, p, _t in drain(scans)]
    m = [Movers.from_bytes(p) for _k, p, _t in drain(truth)]
    assert len(s) == len(m) >= 70 and [a.t for a in s] == [b.t for b in m]  # one truth per scan
    lrf = vs.config.lrf
    for scan, gt in zip(s, m):
        x = float(gt.x[0])
        assert x == pytest.approx(3.0 - gt.world_t, abs=1e-6)  # float32 on the wire
        ahead = np.abs(scan.angles) < 1e-3  # the beam along the robot's axis
        # it hits the person's near side: 0.15 m before its centre, from the LRF mount
        assert float(scan.ranges[ahead][0]) == pytest.approx(x - 0.15 - lrf.mount_x, abs=1e-4)


def test_crossing_runs_are_deterministic():
    """Two runs of the whole system on the crossing course: the same scans, odometry and
    movers, bit for bit (the movers are functions of virtual time, no draw)."""
    runs = []
    for _ in range(2):
        vs = make("robot.world=crossing", "assist.method=proposed", seed=3)
        boxes = {k: vs.bus().inbox(f"{vs.ns}/{k}", size=100_000) for k in ("robot/scan", "robot/odom", "robot/movers")}
        vs.run(15.0)
        runs.append({k: [p for _k, p, _t in drain(b)] for k, b in boxes.items()} | {"pose": vs.robot.state_xy.pose})
    a, b = runs
    for k in ("robot/scan", "robot/odom", "robot/movers"):
        assert len(a[k]) == len(b[k]) > 100, k
        assert a[k] == b[k], k  # payloads byte for byte (one process: the same incarnation)
    assert a["pose"] == b["pose"] and a["pose"][0] > 1.5  # it drove
    first, last = Movers.from_bytes(a["robot/movers"][0]), Movers.from_bytes(a["robot/movers"][-1])
    assert len(first.x) == 4 and np.all(np.hypot(last.x - first.x, last.y - first.y) > 0.1)  # they all walked


def test_the_recording_contains_the_movers(tmp_path):
    from daemon.viz.record import read_messages, record_virtual_run

    vs = make("robot.world=crossing", seed=0)
    rec = record_virtual_run(vs, tmp_path / "run.mcap")
    vs.run(3.0)
    vs.close()
    rec.close()
    _meta, rows, complete = read_messages(tmp_path / "run.mcap", ["/robot/movers", "/world/movers", "/scan"])
    assert complete
    truth = [json.loads(d) for topic, _e, _t, d in rows if topic == "/robot/movers"]
    scenes = [d for topic, _e, _t, d in rows if topic == "/world/movers"]
    scans = [d for topic, _e, _t, d in rows if topic == "/scan"]
    assert len(truth) == len(scenes) == len(scans) >= 100
    spec = vs.robot.world_spec
    for doc in truth[::10]:
        want = spec.mover_states(doc["world_t"])
        np.testing.assert_allclose(doc["x"], want[:, 0], atol=1e-5)
        np.testing.assert_allclose(doc["vy"], want[:, 3], atol=1e-5)
    # the last scene labels every mover with its name and its speed (protobuf strings are UTF-8)
    speeds = np.hypot(*np.array([truth[-1]["vx"], truth[-1]["vy"]]))
    for m, v in zip(spec.movers, speeds):
        assert f"{m.name} {v:.1f} m/s".encode() in scenes[-1]
    assert b"movers" in scenes[-1]


def test_a_restarted_robot_continues_the_movers_clock(walk_in):
    a = make(f"robot.world={walk_in}", nodes=("robot",))
    a.run(1.5)
    doc = a.robot.sim_state()
    assert doc["world_t"] == pytest.approx(1.5)
    b = make(f"robot.world={walk_in}", nodes=("robot",))
    b.robot.resume(json.loads(json.dumps(doc)))
    assert b.robot.world_time(b.now_ns) == pytest.approx(1.5)
    assert b.robot.world.circles[-1, 0] == pytest.approx(1.5)  # the walker where it was
    with pytest.raises(ValueError, match="world_t"):
        b.robot.resume({**doc, "world_t": math.nan})


def test_the_subjects_camera_sees_the_movers_where_they_are():
    """The simulated subject's camera is cast on the world file's walls with the movers where
    the robot last reported them (robot/movers, at its latest scan): a person in view shortens
    the lines of sight through it, and every frame shows the movers of at most one scan ago."""
    vs = make("robot.world=crossing", seed=0)
    vs.run(1.0)
    dev = vs.device
    op, spec = dev.operator, dev.world_spec
    t = vs.robot.world_time(vs.now_ns)
    (x, y), r = spec.movers[0].position(t), spec.movers[0].radius  # crossing-top
    people = op.world.circles[-3:]  # the world's three people (the cart is a box)
    assert np.min(np.hypot(people[:, 0] - x, people[:, 1] - y)) < 0.05 and r in people[:, 2]
    pose = vs.robot.state_xy.pose
    seen, static = op.camera.exact(op.world, pose), op.camera.exact(spec, pose)
    assert np.all(seen <= static) and np.any(seen < static - 0.2)
    cam, frames = op.camera, []
    capture = cam.capture

    def spy(t_ns, world, pose):
        capture(t_ns, world, pose)
        if cam._last_ns == t_ns:  # a frame was taken
            frames.append((t_ns, world.circles.copy(), world.boxes.copy(), dev.movers_in.last.world_t))

    cam.capture = spy
    vs.run(4.0)
    assert len(frames) >= 0.9 * 3.0 / (cam.frame_ns * 1e-9)
    scan_s = 1.0 / vs.config.lrf.rate_hz
    for t_ns, circles, boxes, reported_t in frames:
        assert 0.0 <= vs.robot.world_time(t_ns) - reported_t <= scan_s + 1e-9  # at most one scan old
        shown = spec.at(reported_t)
        np.testing.assert_allclose(circles, shown.circles, atol=1e-6)  # float32 on the wire
        np.testing.assert_allclose(boxes, shown.boxes, atol=1e-6)


def test_the_converter_refuses_bad_movers_and_draws_unknown_ones():
    """A malformed ``robot/movers`` payload produces nothing and is counted; a mover the world
    file does not list is drawn as a default person with its index for a name."""
    from daemon.viz.convert import Converter

    conv = Converter(config.load(None, ["robot.world=crossing"]))
    bad = Movers(seq=1, t=1, world_t=0.0, x=[0.0], y=[0.0], vx=[0.0], vy=[0.0], yaw=[0.0]).to_bytes()
    assert conv.convert("robot/movers", bad[:-2], 5) == [] and conv.rejected == {"robot/movers": 1}
    five = Movers(seq=2, t=2, world_t=1.0, x=[1.0] * 5, y=[2.0] * 5, vx=[0.5] * 5, vy=[0.0] * 5, yaw=[0.0] * 5)
    outs = conv.convert("robot/movers", five.to_bytes(), 6)
    assert [o.topic for o in outs] == ["/robot/movers", "/world/movers"]
    scene = outs[1].data
    assert b"mover 4 0.5 m/s" in scene and b"crossing-top 0.5 m/s" in scene
    assert json.loads(outs[0].data)["x"] == [1.0] * 5


def test_the_trajectory_figures_draw_the_movers_paths():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from daemon.report.figures import draw_world
    from robot_sim.world import load_world

    w = load_world("crossing")
    fig, ax = plt.subplots()
    draw_world(ax, w)
    paths = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    plt.close(fig)
    assert len(paths) == len(w.movers)
    for ln, m in zip(paths, w.movers):
        np.testing.assert_array_equal(np.column_stack(ln.get_data()), m.waypoints)  # back and forth: no closing leg


@pytest.mark.parametrize("world, listed", [("course", False), ("crossing", True)])
def test_the_devices_movers_link_is_in_its_status_only_where_movers_are(world, listed):
    """The device always declares robot/movers (the ACL grants it); its status lists the link
    only in a world with movers, where messages come (a never-fed link would look dead)."""
    vs = make(f"robot.world={world}", seed=0)
    vs.run(0.5)
    links = vs.status("device")["links"]
    assert ("robot/movers" in links) is listed
    if listed:
        assert links["robot/movers"]["received"] > 0
