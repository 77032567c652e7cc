"""The robot node: unicycle motion at 100 Hz with Table 1 limits, LRF emulation at 40 Hz.

Reads ``device/cmd_vel``; when no command has arrived for ``timeouts.cmd_vel`` seconds (judged
on arrival, not on stamps) it commands (0, 0), i.e. stops at maximum deceleration, and it does
not move again until a fresh command arrives.  A motion step that would make the footprint touch
an obstacle is not taken: the robot stops (zero translational velocity) and only turns in place
when the turn is free or the contact can push it along its heading by rolling (a few mm per
step, :func:`robot_sim.collision.turn_in_contact`); the contact is counted and a ``collision``
event is published once per contact.

Moving obstacles (robot_sim.movers) are functions of the world time: seconds since this node
was created (the run's start; carried across a restart).  ``world`` is the world at the current
world time as a static world (``world_spec.at(t)``), refreshed before every motion step and every
scan: the scan sees the movers where they are at the scan's stamp, and each motion step checks
the footprint against them where they are at the end of the step.  A mover that walks into the
robot is a collision like the robot driving into a wall: the contact is counted once and the
robot stays blocked (it only turns when the turn is free) while the mover overlaps it.  Of the
collisions, ``mover_collisions`` counts those where the walls alone leave the footprint clear,
and ``struck_by_mover`` those of them where the mover covers the pose the robot stepped from
(it walked into the robot, whatever the robot did).  Movers do not react to the robot; they
walk on through it.  With movers, ``robot/movers`` carries their ground truth at every scan
(:class:`daemon.messages.Movers`).

A robot process restarted after a crash resumes where its predecessor was (pose, collisions,
distance, lines crossed; at rest): :meth:`sim_state` / :meth:`resume`, kept by
:mod:`daemon.runtime.simstate`.
"""

from __future__ import annotations

import math

from daemon.messages import CmdVel, Movers, Odom, RobotEvent, Scan
from daemon.nodes.base import Node, Task
from daemon.runtime.simstate import count, finite
from robot_sim import kinematics
from robot_sim.collision import clearance, collides, exact_clearance, turn_in_contact
from robot_sim.lrf import beam_angles, cast, caster, make_rng
from robot_sim.world import load_world


CONTACT_RELEASE_M = 0.01  # a contact ends once the footprint is 1 cm clear (no recount of one push)
# A starved motion loop (a loaded machine, SIGSTOP) does not integrate the time it missed in one
# step, which could carry the footprint through a wall between two collision checks: a step
# covers at most this many motion periods, and the simulated world waits for its simulator.
MAX_STEP_PERIODS = 2


class RobotNode(Node):
    name = "robot"
    runtime_sections = ("timeouts",)

    def __init__(self, config, bus, clock):
        super().__init__(config, bus, clock)
        self.world_spec = load_world(config.robot.world)  # the file: walls and movers
        self.world_t0 = 0.0  # world time at started_ns, s (a resumed run continues its movers)
        self.world = self.world_spec.at(0.0)  # the world now (refreshed each step and scan) ...
        self.world_at = 0.0  # ... at this world time, s
        self.cmd_in = self.subscribe("device/cmd_vel", CmdVel)
        self.odom_out = self.publisher("robot/odom")
        self.scan_out = self.publisher("robot/scan")
        self.event_out = self.publisher("robot/event")
        self.movers_out = self.publisher("robot/movers")  # put only when the world has movers
        self.rng = make_rng(config.lrf)
        self.state_xy = kinematics.RobotState(*map(float, self.world.start_pose), 0.0, 0.0)
        self.cmd = (0.0, 0.0)
        self.cmd_timeouts, self.cmd_was_stale = 0, True  # times the commands went stale (status)
        self.collisions = 0
        self.mover_collisions = 0  # of the collisions: a mover's (the walls alone were clear)
        self.struck_by_mover = 0  # of those: the mover reached the robot where it stood
        self.in_contact = False
        self.contact_s = 0.0
        self.distance_m = 0.0
        self.crossed = {"start_line": 0, "finish_line": 0}
        self.seq = {"odom": 0, "scan": 0, "event": 0, "movers": 0}
        # load the compiled kernels (when on) before READY=1: numba's first call takes ~1 s
        p, r = self.world.start_pose, config.robot
        self.beam_angles = beam_angles(config.lrf)  # the sensor frame's, the same every scan
        caster(config.lrf)(p[:2], self.beam_angles, self.world.segments, self.world.circles)
        exact_clearance(r.compiled)(self.world, p, r.D, r.length)

    def tasks(self) -> list[Task]:
        return [
            Task("motion", 1.0 / self.config.robot.motion_rate_hz, self.move),
            Task("lrf", 1.0 / self.config.lrf.rate_hz, self.scan),
        ]

    def deactivate(self, t_ns: int) -> None:
        """Stop now and say so: zero velocity in a last odometry message."""
        s = self.state_xy
        self.state_xy = kinematics.RobotState(s.x, s.y, s.theta, 0.0, 0.0)
        self.cmd = (0.0, 0.0)
        self.publish_odom(t_ns)
        super().deactivate(t_ns)

    def world_time(self, t_ns: int) -> float:
        """World time (s) at the node's clock ``t_ns``: the movers' clock."""
        return self.world_t0 + (t_ns - self.started_ns) * 1e-9

    def refresh_world(self, t_ns: int) -> None:
        """``world`` at ``t_ns`` (a no-op without movers, or when it is already at that time)."""
        t = self.world_time(t_ns)
        if self.world_spec.movers and t != self.world_at:
            self.world, self.world_at = self.world_spec.at(t), t

    # ---- tasks -------------------------------------------------------------------------------
    def move(self, t_ns: int, dt: float) -> None:
        dt = min(dt, MAX_STEP_PERIODS / self.config.robot.motion_rate_hz)
        if self.state != "active":
            self.activate(t_ns)
        msg = self.cmd_in.poll()
        if msg is not None:
            self.cmd = (msg.v, msg.omega)
        stale = self.cmd_in.age_s(t_ns) > self.config.timeouts.cmd_vel
        if stale:
            self.cmd = (0.0, 0.0)  # stale: stop at max deceleration, stay stopped until fresh
            self.cmd_timeouts += not self.cmd_was_stale  # a fresh command stream went stale
        self.cmd_was_stale = stale
        r = self.config.robot
        self.refresh_world(t_ns)
        before = self.state_xy
        after = kinematics.step(before, *self.cmd, dt, r)
        if collides(self.world, after.pose, r.D, r.length, compiled=r.compiled):
            if not self.in_contact:
                self.collisions += 1
                self.count_mover_contact(before, after)
                self.event(t_ns, "collision", before.x, before.y)
            self.in_contact = True
            self.contact_s += dt
            after = self.blocked(before, after)
        elif self.in_contact and exact_clearance(r.compiled)(self.world, after.pose, r.D, r.length) < CONTACT_RELEASE_M:
            self.contact_s += dt  # still pressed against it: the same contact, not a new one
            self.distance_m += abs(after.v) * dt
        else:
            self.in_contact = False
            self.distance_m += abs(after.v) * dt
            for kind, crosses in (("start_line", self.world.crosses_start), ("finish_line", self.world.crosses_finish)):
                if crosses(before.pose, after.pose):
                    self.crossed[kind] += 1
                    self.event(t_ns, kind, after.x, after.y)
        self.state_xy = after
        self.publish_odom(t_ns)

    def count_mover_contact(self, before: kinematics.RobotState, after: kinematics.RobotState) -> None:
        """Sort a new contact: a mover's when the walls alone (``world_spec``'s arrays) leave the
        step's end clear; struck when the mover also covers the pose the robot stepped from."""
        r = self.config.robot
        if not self.world_spec.movers or collides(self.world_spec, after.pose, r.D, r.length, compiled=r.compiled):
            return
        self.mover_collisions += 1
        self.struck_by_mover += collides(self.world, before.pose, r.D, r.length, compiled=r.compiled)

    def blocked(self, before: kinematics.RobotState, after: kinematics.RobotState) -> kinematics.RobotState:
        """A step into an obstacle is not taken; the turn in it is, when the wheels can roll
        free (robot_sim.collision.turn_in_contact): at rest, else where it was."""
        r = self.config.robot
        free = None
        if after.theta != before.theta:
            free = turn_in_contact(self.world, before.x, before.y, after.theta, r.D, r.length, compiled=r.compiled)
        if free is None:
            return kinematics.RobotState(before.x, before.y, before.theta, 0.0, 0.0)
        self.distance_m += math.hypot(free[0] - before.x, free[1] - before.y)
        return kinematics.RobotState(*free, after.theta, 0.0, after.omega)

    def scan(self, t_ns: int, dt: float) -> None:
        lrf = self.config.lrf
        self.refresh_world(t_ns)
        s = cast(self.world, self.state_xy.pose, lrf, self.rng, self.beam_angles)
        self.seq["scan"] += 1
        self.scan_out.put(
            Scan(
                seq=self.seq["scan"],
                t=t_ns,
                angles=s.angles,
                ranges=s.ranges,
                mount_x=lrf.mount_x,
                mount_y=lrf.mount_y,
                mount_yaw=lrf.mount_yaw,
            ).to_bytes()
        )
        if self.world_spec.movers:
            self.publish_movers(t_ns)

    def publish_movers(self, t_ns: int) -> None:
        """The movers' ground truth at ``t_ns`` (simulation truth, for recordings and tests)."""
        wt = self.world_time(t_ns)
        x, y, vx, vy, yaw = self.world_spec.mover_states(wt).T
        self.seq["movers"] += 1
        msg = Movers(seq=self.seq["movers"], t=t_ns, world_t=max(wt, 0.0), x=x, y=y, vx=vx, vy=vy, yaw=yaw)
        self.movers_out.put(msg.to_bytes())

    def publish_odom(self, t_ns: int) -> None:
        s = self.state_xy
        self.seq["odom"] += 1
        self.odom_out.put(
            Odom(
                seq=self.seq["odom"],
                t=t_ns,
                x=s.x,
                y=s.y,
                theta=s.theta,
                v=s.v,
                omega=s.omega,
                collided=self.in_contact,
            ).to_bytes()
        )

    def event(self, t_ns: int, kind: str, x: float, y: float) -> None:
        self.seq["event"] += 1
        self.event_out.put(RobotEvent(seq=self.seq["event"], t=t_ns, kind=kind, x=x, y=y).to_bytes())

    # ---- the simulated world across a restart ---------------------------------------------------
    def sim_state(self) -> dict:
        s = self.state_xy
        return {
            "world": self.world.name,
            "x": s.x,
            "y": s.y,
            "theta": s.theta,
            "collisions": self.collisions,
            "mover_collisions": self.mover_collisions,
            "struck_by_mover": self.struck_by_mover,
            "distance_m": self.distance_m,
            "world_t": self.world_time(self.clock.now_ns()),
            **{f"crossed_{k}": n for k, n in self.crossed.items()},
        }

    def resume(self, doc: dict) -> None:
        """Continue where a predecessor was, at rest (``ValueError`` naming a bad field)."""
        if doc.get("world") != self.world.name:
            raise ValueError(f"world: {doc.get('world')!r} is not this robot's {self.world.name!r}")
        x, y = (finite(doc, k, -1e4, 1e4) for k in ("x", "y"))
        theta = finite(doc, "theta", -1e3, 1e3)
        collisions, distance = count(doc, "collisions"), finite(doc, "distance_m", 0.0, 1e9)
        crossed = {k: count(doc, f"crossed_{k}") for k in self.crossed}
        world_t = finite(doc, "world_t", 0.0, 1e9)
        by_movers = count(doc, "mover_collisions"), count(doc, "struck_by_mover")
        self.state_xy = kinematics.RobotState(x, y, theta, 0.0, 0.0)
        self.world_t0 = world_t - (self.clock.now_ns() - self.started_ns) * 1e-9  # the movers walk on
        self.refresh_world(self.clock.now_ns())
        self.collisions, self.distance_m, self.crossed = collisions, distance, crossed
        self.mover_collisions, self.struck_by_mover = by_movers

    # ---- status ------------------------------------------------------------------------------
    def node_status(self, now_ns: int) -> dict:
        s = self.state_xy
        r = self.config.robot
        return {
            "pose": [s.x, s.y, s.theta],
            "v": s.v,
            "omega": s.omega,
            "cmd": list(self.cmd),
            "cmd_fresh": self.cmd_in.age_s(now_ns) <= self.config.timeouts.cmd_vel,
            "cmd_timeouts": self.cmd_timeouts,
            "collisions": self.collisions,
            "mover_collisions": self.mover_collisions,
            "struck_by_mover": self.struck_by_mover,
            "in_contact": self.in_contact,
            "contact_s": self.contact_s,
            "clearance_m": clearance(self.world, s.pose, r.D, r.length),
            "distance_m": self.distance_m,
            "lines_crossed": dict(self.crossed),
            "world": self.world.name,
            "world_t": self.world_time(now_ns),
            "movers": self.world_spec.mover_states(self.world_time(now_ns))[:, :4].tolist(),
        }

    def summary(self) -> str:
        s = self.state_xy
        return f"{self.state} pose=({s.x:.2f},{s.y:.2f},{s.theta:+.2f}) v={s.v:+.2f} w={s.omega:+.2f} collisions={self.collisions}"
