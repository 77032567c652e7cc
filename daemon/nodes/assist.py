"""The assist node: TTC force commands computed on every scan, as soon as it arrives.

Reads ``robot/scan``, ``robot/odom`` (the response velocities v_res, omega_res of eq. 22-23)
and ``device/cmd_vel`` (the commanded velocities, which the conventional method uses); publishes
``assist/force`` for every scan and ``assist/debug`` (the candidate arcs and their TTCs).  When
no scan has arrived for ``timeouts.scan`` seconds it publishes zero force with state ``stale``
(20 Hz) and resets the law's filters, so forces restart from zero when scans return.
"""

from __future__ import annotations

import math

import numpy as np

from daemon.assist.compensation import compensation_horizon, propagate_points
from daemon.laws import make_assist
from daemon.messages import AssistDebug, AssistForce, CmdVel, Odom, Scan
from daemon.nodes.base import Node, Task, json_float
from robot_sim.lrf import scan_to_points

STALE_PUBLISH_PERIOD_S = 0.05  # zero-force messages while stale, so the device sees the state


class AssistNode(Node):
    name = "assist"
    runtime_sections = ("assist", "proposed", "conventional", "timeouts")

    def __init__(self, config, bus, clock):
        super().__init__(config, bus, clock)
        self.scan_in = self.subscribe("robot/scan", Scan)
        self.odom_in = self.subscribe("robot/odom", Odom)
        self.cmd_in = self.subscribe("device/cmd_vel", CmdVel)
        self.force_out = self.publisher("assist/force")
        self.debug_out = self.publisher("assist/debug")
        self.law = make_assist(config)
        # a throwaway law loads the compiled TTC (when on) before READY=1 (numba: ~1 s first call)
        make_assist(config, "proposed").step(np.ones((1, 2)), 0.0, 0.0, 0.0)
        self.method = config.assist.method
        self.out = None
        self.assist_state = "stale"
        self.last_step_ns: int | None = None
        self.last_stale_pub_ns = -(10**18)
        self.case_time_s = {0: 0.0, 1: 0.0, 2: 0.0}
        self.compensation_s = 0.0
        self.seq = 0

    def tasks(self) -> list[Task]:
        # event-driven in real time: a scan's arrival runs poll at once (the period is the
        # staleness check); the virtual executor keeps the periodic poll
        return [Task("assist", 1.0 / self.config.assist.poll_hz, self.poll, wake=self.scan_in.mailbox)]

    def deactivate(self, t_ns: int) -> None:
        self.publish_zero(t_ns, "off")
        super().deactivate(t_ns)

    def poll(self, t_ns: int, dt: float) -> None:
        if self.state != "active":
            self.activate(t_ns)
        self.odom_in.poll()
        self.cmd_in.poll()
        scan = self.scan_in.poll()
        if scan is not None:
            self.assist_on(scan, t_ns)
        elif self.scan_in.age_s(t_ns) > self.config.timeouts.scan:
            if self.assist_state != "stale":
                self.law.reset()
                self.last_step_ns = None
                self.assist_state = "stale"
            if t_ns - self.last_stale_pub_ns >= STALE_PUBLISH_PERIOD_S * 1e9:
                self.publish_zero(t_ns, "stale")

    def velocities(self) -> tuple[float, float]:
        """(v, omega) the law works on: response (odometry) or, for the conventional method,
        the device's command; (0, 0) until anything arrived."""
        src = self.cmd_in.last if self.method == "conventional" and self.cmd_in.last else self.odom_in.last
        return (src.v, src.omega) if src is not None else (0.0, 0.0)

    def assist_on(self, scan, t_ns: int) -> None:
        pts = scan_to_points(scan.angles, scan.ranges, scan.mount_x, scan.mount_y, scan.mount_yaw)
        dt = 0.0 if self.last_step_ns is None else (t_ns - self.last_step_ns) * 1e-9
        self.last_step_ns = t_ns
        v, omega = self.velocities()
        a = self.config.assist
        if a.latency_compensation:
            # scan age (arrival - stamp, same clock only) + the expected force-link delay
            lat = self.scan_in.last_latency_ns
            self.compensation_s = compensation_horizon(
                None if lat is None else lat * 1e-9, a.force_delay_ms * 1e-3, self.config.timeouts.scan
            )
            pts = propagate_points(pts, v, omega, self.compensation_s)
        out = self.law.step(pts, v, omega, dt)
        self.out = out
        self.assist_state = "ok"
        self.case_time_s[out.case] += dt
        self.seq += 1
        self.force_out.put(
            AssistForce(
                seq=self.seq,
                t=t_ns,
                f_v=out.f_v,
                f_omega=out.f_omega,
                case=out.case,
                ttc=out.ttc,
                state="ok",
                method=self.method,
                scan_t=scan.t,
                scan_clock=scan.clock,
            ).to_bytes()
        )
        if out.arc_omega.size:
            self.debug_out.put(
                AssistDebug(
                    seq=self.seq,
                    t=t_ns,
                    arc_omega=out.arc_omega,
                    arc_ttc=out.arc_ttc,
                    chosen=out.chosen,
                    tracks=out.tracks,
                ).to_bytes()
            )

    def publish_zero(self, t_ns: int, state: str) -> None:
        self.last_stale_pub_ns = t_ns
        self.seq += 1
        self.force_out.put(
            AssistForce(
                seq=self.seq,
                t=t_ns,
                f_v=0.0,
                f_omega=0.0,
                case=0,
                ttc=math.inf,
                state=state,
                method=self.method,
                scan_t=0,
            ).to_bytes()
        )

    def on_config(self, section: str) -> None:
        if section == "assist" and self.config.assist.method != self.method:
            self.method = self.config.assist.method
            self.law = make_assist(self.config)  # a new law starts from zero force
        elif section == self.method:
            self.law.update_params(getattr(self.config, section))  # bumpless: filters kept

    def node_status(self, now_ns: int) -> dict:
        out = self.out
        d = {
            "method": self.method,
            "assist_state": self.assist_state,
            "case_time_s": dict(self.case_time_s),
            "latency_compensation": self.config.assist.latency_compensation,
            "compensation_s": self.compensation_s,
        }
        if out is not None:
            d.update(
                {
                    "case": out.case,
                    "ttc_s": json_float(out.ttc),
                    "f_v": out.f_v,
                    "f_omega": out.f_omega,
                    "v_avo": json_float(out.v_avo),
                    "chosen_arc": out.chosen,
                    "velocities": list(self.velocities()),
                }
            )
        return d

    def summary(self) -> str:
        out = self.out
        if out is None or self.assist_state != "ok":
            return f"{self.state} {self.method} {self.assist_state}"
        return f"{self.state} {self.method} case={out.case} ttc={out.ttc:.2f}s f=({out.f_v:+.2f},{out.f_omega:+.2f})N"
