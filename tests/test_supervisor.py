"""`ttc-assist up` over real processes: the watchdog runs from READY=1 on (as under systemd),
start-up has its own limit, and a hung node is still killed and restarted."""

import signal
import textwrap

from system import node_pids, wait_for


def slow_start_env(tmp_path, seconds: float) -> dict:
    """Every ``ttc-assist run`` process started with this environment spends ``seconds`` in
    start-up before its imports (a ``sitecustomize`` on PYTHONPATH): a cold cache or a loaded
    machine, reproducibly.  The supervisor itself starts at normal speed."""
    (tmp_path / "sitecustomize.py").write_text(
        textwrap.dedent(f"""\
        import sys, time
        if sys.argv[1:2] == ["run"]:
            time.sleep({seconds})
        """)
    )
    return {"PYTHONPATH": str(tmp_path)}


def test_a_node_slow_to_become_ready_is_not_killed_by_its_watchdog(make_system, tmp_path):
    # 3 s between spawn and READY=1, longer than the 2 s watchdog: a timer started at spawn
    # kills every node the moment it says READY=1 (a restart storm: the back-off must hold)
    sut = make_system()
    up = sut.start("up", env=slow_start_env(tmp_path, 3.0))
    out = sut.outputs[up.pid]
    wait_for(lambda: "all nodes ready" in out.text(), what="up: all nodes ready")
    first = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    # each node keeps serving for several watchdog periods after READY=1: the same pids
    wait_for(lambda: min(sut.node(n)["uptime_s"] for n in first) > 6.0, what="6 s of uptime")
    assert node_pids(sut.status()) == first
    text = out.text()
    assert "watchdog expired" not in text and "exited" not in text, text
    assert text.count(" started (pid ") == 3, text


def test_a_node_never_ready_is_killed_at_the_start_timeout_and_restarted(make_system, tmp_path):
    sut = make_system("system.start_timeout_s=5")
    up = sut.start("up", env=slow_start_env(tmp_path, 60.0))
    out = sut.outputs[up.pid]
    wait_for(lambda: out.text().count("not ready 5 s after start: killing it") >= 3, what="start timeouts")
    wait_for(lambda: out.text().count(" started (pid ") >= 6, what="restarted after the start timeout")
    assert "watchdog expired" not in out.text()


def test_a_hung_node_under_up_is_killed_by_its_watchdog_and_restarted(make_system):
    sut = make_system()
    up = sut.up()
    out = sut.outputs[up.pid]
    pid = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))["robot"]
    import os

    os.kill(pid, signal.SIGUSR2)  # fault injection: the loop hangs, the process stays up
    wait_for(lambda: "robot watchdog expired" in out.text(), what="watchdog kill")
    wait_for(lambda: (s := sut.status())["healthy"] and node_pids(s)["robot"] != pid, what="robot back")


def test_a_second_up_on_the_same_ports_exits_2_with_one_line_naming_them(make_system):
    sut = make_system()
    sut.up()
    pids = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    second = sut.cli("up", timeout=30)
    assert second.returncode == 2, second.stderr
    assert second.stderr.count("\n") == 1 and "another system holds" in second.stderr, second.stderr
    from daemon.supervisor import Supervisor

    listen = Supervisor.from_config(sut.config, []).listen
    for node in ("device", "robot", "assist"):  # the default mesh: this user's Unix sockets
        (endpoint,) = listen[node]
        assert endpoint.startswith("unixsock-stream/") and endpoint in second.stderr
    assert "started" not in second.stderr
    assert node_pids(sut.status()) == pids  # the first system is untouched


def test_up_names_only_the_port_that_is_taken(make_system):
    import socket

    sut = make_system("zenoh.local=tcp")  # the loopback TCP mesh
    with socket.socket() as s:  # some other program listens on the robot's port
        s.bind(("127.0.0.1", sut.port_base + 1))
        s.listen()
        out = sut.cli("up", timeout=30)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert f"tcp/127.0.0.1:{sut.port_base + 1}" in out.stderr
    assert f"tcp/127.0.0.1:{sut.port_base}," not in out.stderr and f":{sut.port_base + 2}" not in out.stderr


def test_a_clash_after_the_start_check_also_ends_up_with_status_2(make_system, tmp_path):
    """Another system takes the endpoints between up's check and its children's bind (here: up's
    children spend 4 s in start-up while plain `run` nodes on the same endpoints start at once).
    The children die before READY=1 with their endpoints held: no restart loop, status 2."""
    sut = make_system()
    up = sut.start("up", env=slow_start_env(tmp_path, 4.0))
    out = sut.outputs[up.pid]
    wait_for(lambda: out.text().count(" started (pid ") == 3, what="up's children started")
    sut.run_nodes()  # the other system, on the same endpoints
    assert up.wait(60) == 2, out.text()
    assert "another system holds" in out.text() and "restarting in" not in out.text(), out.text()
    assert sut.status()["healthy"]  # the other system is untouched
