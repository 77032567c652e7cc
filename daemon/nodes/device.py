"""The device node: the 1 kHz haptic loop at the operator's station.

Reads ``assist/force`` (force commands) and ``robot/odom`` (what the operator sees on the
display); runs the plant, DOB, RFOB, force controller and velocity command generator with the
simulated operator's hand; publishes ``device/cmd_vel`` and ``device/state`` at 100 Hz.
When no assist force has arrived for ``timeouts.force`` seconds the force is ramped to zero over
``timeouts.force_ramp`` (and ramped back in the same way when forces return).

A device process restarted after a crash resumes the simulated operator's route where its
predecessor was (progress along the course and laps): :meth:`sim_state` / :meth:`resume`, kept by
:mod:`daemon.runtime.simstate`.
"""

from __future__ import annotations

import math

import numpy as np

from daemon.messages import CLOCK_DOMAIN, AssistForce, CmdVel, DeviceState, Movers, Odom
from daemon.nodes.base import Node, SampleWindow, Subscription, Task, json_float
from daemon.runtime.simstate import count, finite
from device_sim.device import HapticDevice
from device_sim.operator import handle_targets
from device_sim.subject import SimulatedOperator
from robot_sim.lrf import caster as lrf_caster
from robot_sim.world import load_world

PUBLISH_PERIOD_S = 0.01  # cmd_vel and state at 100 Hz: 10x the 25 ms scan, so the assist never waits on the device
OPERATOR_PERIOD_S = 0.01  # the simulated operator looks at the display at 100 Hz
SCALE_SNAP = 0.999  # a force scale this close to 1 is 1 (the first-order ramp never gets there)


class DeviceNode(Node):
    name = "device"
    runtime_sections = ("operator", "timeouts")

    def __init__(self, config, bus, clock):
        super().__init__(config, bus, clock)
        c = config
        self.device = HapticDevice(c.device, c.operator, V_max=c.robot.V_max, Omega_max=c.robot.Omega_max)
        self.force_in = self.subscribe("assist/force", AssistForce)
        self.odom_in = self.subscribe("robot/odom", Odom)
        # where the robot's world has its people (the camera shows them); declared always (the ACL
        # grants it), a link of the status only in a world with movers (nothing comes in others)
        self.movers_in = Subscription(self.bus, self.key("robot/movers"), Movers)
        self.cmd_out = self.publisher("device/cmd_vel")
        self.state_out = self.publisher("device/state")
        self.world_spec = load_world(c.robot.world)  # walls and movers (robot_sim.movers)
        self.world_ns: int | None = None  # when the operator's world was last moved on
        if self.world_spec.movers:
            self.links["robot/movers"] = self.movers_in
        self.operator = SimulatedOperator(
            self.world_spec,
            c.operator,
            omega_max=c.robot.Omega_max,
            half_width=c.robot.D,
            length=c.robot.length,
            ray_caster=lrf_caster(c.lrf),  # the camera casts as the robot's LRF does (same switch)
        )
        self.follower = self.operator.follower
        self.x_des = (0.0, 0.0)
        self.f_target = (0.0, 0.0)  # latest assist force command
        self.force_scale = 0.0  # 1: assist force applied; ramps to 0 when the assist is stale
        self.out = None
        self.seq = 0
        self.scan_to_force = SampleWindow()  # robot's scan stamp -> the tick that applies its force, ns

    def tasks(self) -> list[Task]:
        return [
            Task("haptics", 1.0 / self.config.device.rate_hz, self.haptics),
            Task("operator", OPERATOR_PERIOD_S, self.look_and_intend),
            Task("publish", PUBLISH_PERIOD_S, self.publish),
        ]

    def activate(self, t_ns: int) -> None:
        self.device.activate()
        super().activate(t_ns)

    def deactivate(self, t_ns: int) -> None:
        """Zero force at once, and tell the robot to stop."""
        self.device.deactivate()
        self.f_target, self.force_scale = (0.0, 0.0), 0.0
        self.seq += 1
        self.cmd_out.put(CmdVel(seq=self.seq, t=t_ns, v=0.0, omega=0.0).to_bytes())
        super().deactivate(t_ns)

    # ---- tasks -------------------------------------------------------------------------------
    def haptics(self, t_ns: int, dt: float) -> None:
        """One device tick.  Runs in the 1 kHz path."""
        msg = self.force_in.poll()
        if msg is not None:
            if msg.state == "ok":
                self.f_target = (msg.f_v, msg.f_omega)
                if msg.scan_t > 0 and msg.scan_clock == CLOCK_DOMAIN:  # stamps of one clock only
                    self.scan_to_force.add(t_ns - msg.scan_t)  # end to end: robot's scan -> this tick
            else:
                self.f_target = (0.0, 0.0)
        # Staleness on arrival: the force is ramped linearly to zero over the last force_ramp
        # seconds of the timeout, so it is exactly zero once timeouts.force has passed.
        t = self.config.timeouts
        arrival = self.force_in.last_arrival_ns  # (= force_in.age_s, inlined: this runs every tick)
        age = math.inf if arrival is None else (t_ns - arrival) * 1e-9
        cap = 1.0 if age <= t.force - t.force_ramp else max(0.0, (t.force - age) / t.force_ramp)
        s = self.force_scale
        if cap < 1.0:
            s = min(s, cap)
        elif s != 1.0:  # (at 1 the update below leaves it at 1)
            # back in through the assist's own low-pass (eq. 30): no step the LPF would not make
            s += (1.0 - math.exp(-self.config.proposed.G_LPF * dt)) * (1.0 - s)
            s = 1.0 if s > SCALE_SNAP else s
        self.force_scale = s
        if self.state != "active":
            self.activate(t_ns)
        self.out = self.device.step(dt, s * self.f_target[0], s * self.f_target[1], *self.x_des)

    def look_and_intend(self, t_ns: int, dt: float) -> None:
        """The simulated operator: where the hand wants the handles, from the robot's pose."""
        odom = self.odom_in.poll()
        if odom is not None:
            self.movers_in.poll()
            m, cam = self.movers_in.last, self.operator.camera
            if m is not None and (self.world_ns is None or t_ns - self.world_ns >= cam.frame_ns):
                # the camera's next frame (its rule: frame_ns passed) shows the people where the
                # robot last reported them (at its latest scan), as a video of the robot's world would
                self.operator.world, self.world_ns = self.seen_world(m), t_ns
            self.operator.see(t_ns, (odom.x, odom.y, odom.theta))  # on the display from now on
        op = self.config.operator
        if op.intent == "hold":
            v, w = op.hold_v, op.hold_omega
        else:
            v, w = self.operator.intend(t_ns)
        r = self.config.robot
        intended = handle_targets(v, w, r.V_max, r.Omega_max, self.config.device.L_max)
        felt = (self.out.f_cmd1, self.out.f_cmd2) if self.out is not None else (0.0, 0.0)  # the motor's force
        self.x_des = self.operator.hand_targets(t_ns, intended, felt)

    def seen_world(self, m: Movers):
        """The world file's walls with its movers where ``m`` places them; the walls alone when
        ``m`` has another number of movers than the file (a robot in another world)."""
        if len(m.x) != len(self.world_spec.movers):
            return self.world_spec
        return self.world_spec.placed(np.column_stack([m.x, m.y, m.vx, m.vy, m.yaw]))

    def publish(self, t_ns: int, dt: float) -> None:
        out = self.out
        if out is None:
            return
        self.seq += 1
        v, w = (out.v_cmd, out.omega_cmd) if math.isfinite(out.v_cmd + out.omega_cmd) else (0.0, 0.0)
        self.cmd_out.put(CmdVel(seq=self.seq, t=t_ns, v=v, omega=w).to_bytes())
        self.state_out.put(
            DeviceState(
                seq=self.seq,
                t=t_ns,
                x1=out.x1,
                x2=out.x2,
                f_cmd_v=out.f_cmd1,
                f_cmd_omega=out.f_cmd2,
                f_op_v=out.f_op_hat1,
                f_op_omega=out.f_op_hat2,
                v_cmd=v,
                omega_cmd=w,
            ).to_bytes()
        )

    # ---- the simulated world across a restart ---------------------------------------------------
    def sim_state(self) -> dict:
        f = self.follower
        return {"route_m": f.total, "progress_m": f.progress, "laps": f.laps}

    def resume(self, doc: dict) -> None:
        """Continue the operator's route where a predecessor was (``ValueError`` naming a bad
        field, or a route of another length: another course)."""
        f = self.follower
        if finite(doc, "route_m", 0.0, 1e6) != f.total:
            raise ValueError(f"route_m: {doc['route_m']} m is not this course's {f.total} m")
        f.progress, f.laps = finite(doc, "progress_m", 0.0, f.total), count(doc, "laps")

    # ---- runtime parameters and status -------------------------------------------------------
    def on_config(self, section: str) -> None:
        if section == "operator":
            self.device.set_operator(self.config.operator)
            self.operator.params = self.follower.params = self.config.operator

    def node_status(self, now_ns: int) -> dict:
        out = self.out
        fresh = self.force_in.age_s(now_ns) <= self.config.timeouts.force
        p50, p99 = self.scan_to_force.percentiles_ms()
        d = {
            "assist": "fresh" if fresh else "stale",
            "force_scale": self.force_scale,
            "scan_to_force_ms": {"p50": p50, "p99": p99, "count": self.scan_to_force.count},
            "operator": {
                "intent": self.config.operator.intent,
                "laps": self.follower.laps,
                "route_progress_m": self.follower.progress,
                "backoffs": self.operator.backoffs,
            },
        }
        if out is not None:
            d.update(
                {
                    "handle_m": [out.x1, out.x2],
                    "force_cmd_N": [out.f_cmd1, out.f_cmd2],
                    "force_target_N": list(self.f_target),
                    "operator_force_est_N": [out.f_op_hat1, out.f_op_hat2],
                    "hand_force_N": [out.f_hand1, out.f_hand2],
                    "v_cmd": json_float(out.v_cmd),
                    "omega_cmd": json_float(out.omega_cmd),
                }
            )
        return d

    def summary(self) -> str:
        out = self.out
        if out is None:
            return self.state
        return (
            f"{self.state} v_cmd={out.v_cmd:+.2f} w_cmd={out.omega_cmd:+.2f} "
            f"f=({out.f_cmd1:+.2f},{out.f_cmd2:+.2f})N assist={'ok' if self.force_scale > 0 else 'stale'}"
        )
