"""``ttc-assist record`` / ``plot`` and the virtual-time recording: MCAP files read back with the
``mcap`` reader (channels, schemas, message counts, monotonic log times) and paper-style PNGs."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from daemon import config as config_mod
from daemon.messages import AssistDebug, AssistForce, Scan
from daemon.viz import convert
from daemon.viz.cli import layout_path
from daemon.viz.plot import PlotError, recording_to_trace
from daemon.viz.record import record_virtual_run

PROTO = {
    "/tf": "foxglove.FrameTransform",
    "/scan": "foxglove.LaserScan",
    "/world": "foxglove.SceneUpdate",
    "/robot/footprint": "foxglove.SceneUpdate",
    "/robot/trail": "foxglove.SceneUpdate",
    "/assist/arcs": "foxglove.SceneUpdate",
}
JSON = {
    "/device/state": "ttc_assist.DeviceState",
    "/device/cmd_vel": "ttc_assist.CmdVel",
    "/robot/odom": "ttc_assist.Odom",
    "/assist/force": "ttc_assist.AssistForce",
    "/assist/debug": "ttc_assist.AssistDebug",
    "/system/params": "ttc_assist.Params",
}


def read_mcap(path):
    """(channels {topic: (schema name, schema encoding, message encoding)}, statistics counts by
    topic, counts by iterating, log times in file order, metadata, first message per topic)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        chans = {
            c.topic: (
                summary.schemas[c.schema_id].name if c.schema_id else "",
                summary.schemas[c.schema_id].encoding if c.schema_id else "",
                c.message_encoding,
            )
            for c in summary.channels.values()
        }
        stats = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        counted, times, first = {}, [], {}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            counted[channel.topic] = counted.get(channel.topic, 0) + 1
            times.append(message.log_time)
            first.setdefault(channel.topic, message)
    return chans, stats, counted, times, meta, first


def recorded_seqs(path, topics):
    """The senders' sequence numbers of the JSON messages on ``topics``, in file order."""
    out = {t: [] for t in topics}
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(topics=list(topics), log_time_order=False):
            out[channel.topic].append(json.loads(message.data)["seq"])
    return out


def check_file(path, expect_events=False):
    chans, stats, counted, times, meta, first = read_mcap(path)
    for topic, name in PROTO.items():
        assert chans[topic] == (name, "protobuf", "protobuf"), topic
    for topic, name in JSON.items():
        assert chans[topic] == (name, "jsonschema", "json"), topic
    assert stats == counted  # the index/statistics agree with the messages
    assert times == sorted(times) and times[0] >= 0  # non-decreasing log times, in file order
    assert stats["/tf"] == stats["/robot/odom"]  # one transform per odometry message
    assert stats["/assist/arcs"] >= stats["/assist/force"] + stats["/assist/debug"]
    assert stats["/world"] == 1 and stats["/system/params"] >= 1
    assert b"base_link" in first["/scan"].data  # LaserScan frame
    force = json.loads(first["/assist/force"].data)
    assert {"f_v", "f_omega", "case", "ttc", "ttc_plot", "T_th", "method"} <= set(force)
    params = json.loads(first["/system/params"].data)
    assert params["assist"]["method"] in ("proposed", "conventional", "none") and "latency" in params
    assert meta["ttc-assist"]["world"] == "course" and "config" in meta["ttc-assist"]
    return chans, stats, times, meta


def test_record_during_a_real_zenoh_run_reads_back_and_plots(make_system, tmp_path):
    sut = make_system()
    sut.run_nodes()
    path = tmp_path / "live.mcap"
    duration = 3.0
    proc = sut.cli("record", str(path), "--duration", str(duration))
    assert proc.returncode == 0, proc.stderr
    assert "[########################]" in proc.stderr  # progress
    chans, stats, _times, meta = check_file(path)
    assert meta["ttc-assist"]["source"] == "real" and meta["ttc-assist"]["namespace"] == sut.namespace
    # what the recording holds against what the real senders sent meanwhile (their sequence
    # numbers), not against a rate over wall time: every message of a stream between its first
    # and its last recorded one, in order, less only what the recorder says it dropped
    dropped = next((int(line.split()[-1]) for line in proc.stderr.splitlines() if "dropped" in line), 0)
    for topic, seqs in recorded_seqs(path, ("/robot/odom", "/device/state", "/assist/force")).items():
        assert seqs == sorted(set(seqs)) and len(seqs) > 1, topic
        assert len(seqs) >= seqs[-1] - seqs[0] + 1 - dropped, (topic, len(seqs), seqs[0], seqs[-1], dropped)
    assert stats["/scan"] > 1 and stats["/assist/arcs"] > 1
    # the counts the command printed are the file's
    for topic in ("/scan", "/robot/odom", "/assist/force"):
        assert any(line.split() == [topic, str(stats[topic])] for line in proc.stderr.splitlines()), topic
    # plot: the same figures as the experiment's, from this recording
    out = tmp_path / "plots"
    p = sut.cli("plot", str(path), "--out", str(out))
    assert p.returncode == 0, p.stderr
    for name in ("forces.png", "ttc.png", "velocities.png", "trajectory.png"):
        f = out / name
        assert f.stat().st_size > 5000 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_record_without_a_system_is_one_clear_line(make_system, tmp_path):
    sut = make_system()
    proc = sut.cli("record", str(tmp_path / "none.mcap"), "--duration", "0.5")
    assert proc.returncode == 1
    assert "nothing arrived" in proc.stderr and "Traceback" not in proc.stderr
    bad = sut.cli("record", str(tmp_path / "x.txt"), "--duration", "1")
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("ttc-assist: error:")
    bad = sut.cli("plot", str(tmp_path / "missing.mcap"))
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_a_virtual_experiment_run_records_the_same_way_and_plots(tmp_path):
    from daemon.experiment import RunSpec
    from daemon.report.figures import plot_run
    from daemon.virtual import VirtualSystem

    spec = RunSpec("B", "proposed")
    cfg = config_mod.load(None, spec.overrides())
    system = VirtualSystem(cfg, seed=spec.seed)
    path = tmp_path / "B_proposed.mcap"
    rec = record_virtual_run(system, path, metadata={"subject": spec.subject, "method": spec.method})
    system.run(4.0)
    system.close()
    summary = rec.close()
    chans, stats, times, meta = check_file(path)
    m = meta["ttc-assist"]
    assert m["source"] == "virtual" and m["subject"] == "B"
    # virtual time is exact: scans at lrf.rate_hz and device state at 100 Hz over [0, 4] s, both ends
    # included; odometry at the motion rate, plus the robot's safe-stop message
    from daemon.nodes.device import PUBLISH_PERIOD_S

    assert stats["/scan"] == round(4.0 * cfg.lrf.rate_hz) + 1
    assert stats["/device/state"] == round(4.0 / PUBLISH_PERIOD_S) + 1
    assert stats["/robot/odom"] == round(4.0 * cfg.robot.motion_rate_hz) + 2
    assert times[0] == 0 and times[-1] == 4_000_000_000
    assert summary["messages"] == sum(stats.values()) and summary["dropped"] == 0
    trace = recording_to_trace(path)
    assert trace.subject == "B" and trace.method == "proposed" and trace.meta["T_th"] == cfg.proposed.T_th
    assert len(trace) == pytest.approx(400, abs=3) and trace.t[0] == pytest.approx(0.0, abs=0.02)
    assert np.isfinite(trace.x).all() and trace.x[-1] > trace.x[0]  # it drove
    # a recording cut short (the recorder killed before it finished the file) still reads, up to its end
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(0.7 * path.stat().st_size)])
    partial = recording_to_trace(cut)
    assert 0 < len(partial) < len(trace) and partial.subject == "B"
    files = plot_run(trace, None, tmp_path / "fig")
    assert [f.name for f in files] == ["forces.png", "ttc.png", "velocities.png", "trajectory.png"]
    assert all(f.stat().st_size > 5000 for f in files)


def test_converter_fills_the_beam_grid_and_keeps_json_finite():
    cfg = config_mod.load(None, [])
    c = convert.Converter(cfg)
    grid = c._grid
    keep = np.arange(0, grid.size, 7)
    start, end, ranges = c.beam_grid(grid[keep].astype(np.float32).astype(float), np.full(keep.size, 2.5))
    assert (start, end, len(ranges)) == (pytest.approx(grid[0]), pytest.approx(grid[-1]), grid.size)
    r = np.array(ranges)
    assert np.all(r[keep] == 2.5) and np.isnan(np.delete(r, keep)).all()
    # a scan off the configured grid still becomes an even grid of its own
    start, end, ranges = c.beam_grid(np.array([0.0, 0.3, 0.9]), np.array([1.0, 2.0, 3.0]))
    assert (start, end) == (0.0, pytest.approx(0.9)) and len(ranges) == 4 and math.isnan(ranges[2])
    f = AssistForce(seq=1, t=5, f_v=0.0, f_omega=0.3, case=1, ttc=math.inf, state="ok", method="proposed", scan_t=4)
    outs = c.convert("assist/force", f.to_bytes(), 10)
    doc = json.loads(outs[0].data)
    assert doc["ttc"] is None and doc["ttc_plot"] == convert.TTC_PLOT_MAX_S and doc["T_th"] == cfg.proposed.T_th
    d = AssistDebug(seq=1, t=6, arc_omega=np.linspace(-1, 1, 21), arc_ttc=np.r_[np.arange(20.0), np.inf], chosen=4)
    outs = c.convert("assist/debug", d.to_bytes(), 11)
    assert [o.topic for o in outs] == ["/assist/debug", "/assist/arcs"]
    assert json.loads(outs[0].data)["arc_ttc"][-1] is None
    # a rejected payload produces nothing and is counted; an unknown key becomes schemaless JSON
    assert c.convert("robot/scan", b"\x93junk", 12) == [] and c.rejected == {"robot/scan": 1}
    import msgpack

    (o,) = c.convert("extra/thing", msgpack.packb({"n": 1, "t": 7, "a": np.ones(2, "<f4").tobytes()}), 13)
    assert o.topic == "/extra/thing" and json.loads(o.data) == {"n": 1, "t": 7, "a": [1.0, 1.0]}
    assert c.extra["extra/thing"].message_encoding == "json"
    s = Scan(seq=1, t=8, angles=grid[:3], ranges=np.ones(3), mount_x=0.15, mount_y=0.0, mount_yaw=0.0)
    (o,) = c.convert("robot/scan", s.to_bytes(), 14)
    assert o.topic == "/scan" and o.publish_time == 8


def test_the_shipped_layout_shows_channels_and_fields_that_exist():
    layout = json.loads(layout_path().read_text())
    chans = convert.channels()
    panels = layout["configById"]
    kinds = {k.split("!")[0] for k in panels}
    assert {"3D", "Plot", "StateTransitions", "Parameters"} <= kinds

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel is placed, once
    for topic in panels["3D!scene"]["topics"]:
        assert topic in chans and chans[topic].message_encoding == "protobuf"
    plotted = [p["value"] for k, v in panels.items() if k.startswith(("Plot", "StateTransitions")) for p in v["paths"]]
    assert len(plotted) >= 10
    for value in plotted:
        topic, field = value.rsplit(".", 1)
        schema = json.loads(chans[topic].schema_data)
        assert field in schema["properties"], value
    titles = " ".join(v.get("title", "") for v in panels.values())
    for what in ("translational force", "angular force", "TTC", "velocity"):
        assert what in titles


def test_plot_refuses_a_file_that_is_not_a_recording(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(PlotError, match="not a readable MCAP"):
        recording_to_trace(bad)


def test_a_recorder_killed_mid_write_loses_at_most_the_last_flush_interval(tmp_path):
    """What a killed recorder leaves is what it had handed to the OS: read a copy of the file
    taken while it is still open (no summary, no index) -- every complete chunk comes back, and
    the newest recovered message is at most FLUSH_S of log time behind the newest written one."""
    import shutil

    from daemon.messages import Odom
    from daemon.viz.record import FLUSH_S, McapRecorder, read_messages

    cfg = config_mod.load()
    path = tmp_path / "open.mcap"
    rec = McapRecorder(path, cfg, source="virtual")
    period_ns = 10_000_000  # odometry at 100 Hz of log time
    for n in range(1, 1001):  # 10 s
        rec.record(
            "robot/odom",
            Odom(seq=n, t=n * period_ns, x=0.01 * n, y=0.0, theta=0.0, v=0.3, omega=0.0, collided=False).to_bytes(),
            n * period_ns,
        )
        if n in (250, 1000):  # a "kill" at 2.5 s and at 10 s: the bytes on disk right now
            shutil.copy(path, tmp_path / f"killed_at_{n}.mcap")
    for n in (250, 1000):
        cut = tmp_path / f"killed_at_{n}.mcap"
        with pytest.raises(Exception), open(cut, "rb") as fh:  # the indexed reader refuses it
            list(make_reader(fh).iter_messages())
        meta, rows, complete = read_messages(cut, ["/robot/odom"])
        assert not complete and meta["source"] == "virtual"
        times = [r[2] for r in rows]
        assert times == [k * period_ns for k in range(1, len(times) + 1)]  # nothing lost before the cut
        assert n * period_ns - times[-1] <= FLUSH_S * 1e9, (n, len(times))
    rec.close()
    meta, rows, complete = read_messages(path, ["/robot/odom"])
    assert complete and len(rows) == 1000


def test_a_sigkilled_recorder_leaves_a_file_that_plot_reads(make_system, tmp_path):
    import os
    import signal

    from daemon.viz.plot import STREAMS, plot_recording, read_recording
    from daemon.viz.record import read_messages
    from system import wait_for

    sut = make_system()
    sut.run_nodes()
    path = tmp_path / "killed.mcap"
    rec = sut.start("record", str(path))

    def odom_span_ns() -> int:  # of what is on disk now (the file is open: streamed)
        t = [r[2] for r in read_messages(path, ["/robot/odom"])[1]]
        return t[-1] - t[0]

    # each poll parses the whole file so far: every 0.5 s, not wait_for's 0.05 s
    seen = wait_for(
        lambda: path.exists() and (s := odom_span_ns()) > 3e9 and s, interval_s=0.5, what="3 s of odometry on disk"
    )
    os.kill(rec.pid, signal.SIGKILL)
    rec.wait(10)
    with pytest.raises(Exception), open(path, "rb") as fh:
        list(make_reader(fh).iter_messages())  # no summary: the indexed reader refuses the file
    meta, series = read_recording(path)
    assert meta["namespace"] == sut.namespace
    for topic in STREAMS:
        t = [r[0] for r in series[topic]]
        assert len(t) > 50 and (t[-1] - t[0]) > 2.5e9, topic  # the flushed seconds of each stream
    assert series["/robot/odom"][-1][0] - series["/robot/odom"][0][0] >= seen  # nothing on disk was lost
    # what `ttc-assist plot` runs (the command itself is run on the live recording above)
    written = plot_recording(str(path), str(tmp_path / "plots"))
    assert (tmp_path / "plots" / "forces.png") in map(Path, written)
    assert (tmp_path / "plots" / "forces.png").stat().st_size > 5000
