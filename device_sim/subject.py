"""A simulated subject: what stands in for a person at the haptic device.

Hand: ``f_h = K_h (x_des - x) - B_h x'`` (device_sim.hand).  Intent (this module): the operator
looks at the robot on the display with a visual reaction delay, follows the course route with a
smooth, seeded lateral wander (route sloppiness) at a preferred speed (pure pursuit), and pulls
the handle back for a moment when the gap ahead of the robot looks too small.  Optionally
(``trust`` > 0) the operator also yields to the assist: a fraction of the handle displacement
the force produces is adopted into the hand's target over the reaction delay.  These are models
standing in for people, not people: they are as consistent as their parameters, they do not
learn, tire or adapt to the assist.  Pure math; time is an argument.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from .operator import RouteFollower
from .params import OperatorParams

WANDER_WAVELENGTHS_M = (3.1, 7.3)  # two incommensurate wavelengths: a smooth, non-repeating wander
WANDER_WEIGHTS = (0.6, 0.4)
SIDE_LOOK_RAD = math.pi / 4  # a scared operator glances 45 degrees to each side ...
TURN_AWAY_RAD_S = 0.5  # ... and turns toward the side with more room while pulling back


class DelayedView:
    """What the operator sees: the robot pose as it was ``delay_s`` ago."""

    def __init__(self, delay_s: float):
        self.delay_ns = int(delay_s * 1e9)
        self._buf: collections.deque = collections.deque()

    def push(self, t_ns: int, pose: tuple[float, float, float]) -> None:
        self._buf.append((t_ns, pose))

    def seen(self, t_ns: int):
        """The newest pose stamped at or before t - delay (None before anything is visible)."""
        cutoff = t_ns - self.delay_ns
        buf = self._buf
        while len(buf) > 1 and buf[1][0] <= cutoff:
            buf.popleft()
        return buf[0][1] if buf and buf[0][0] <= cutoff else None


class Wander:
    """Lateral offset (m) as a smooth function of route progress s, seeded."""

    def __init__(self, amplitude: float, seed: int):
        rng = np.random.default_rng(seed)
        self.amplitude = float(amplitude)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, len(WANDER_WAVELENGTHS_M)).tolist()

    def offset(self, s: float) -> float:
        if self.amplitude == 0.0:
            return 0.0
        return self.amplitude * sum(w * math.sin(2.0 * math.pi * s / lam + ph)
                                    for w, lam, ph in zip(WANDER_WEIGHTS, WANDER_WAVELENGTHS_M, self.phases))


def gap_ahead(world, pose, half_width: float, front: float, reach: float = 3.0) -> float:
    """Distance from the bumper to the nearest obstacle straight ahead (3 rays across the width)."""
    from robot_sim.lrf import ray_ranges

    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    best = math.inf
    for lateral in (-half_width, 0.0, half_width):
        ox, oy = x + c * front - s * lateral, y + s * front + c * lateral
        best = min(best, float(ray_ranges((ox, oy), np.array([th]), world.segments, world.circles)[0]))
    return min(best, reach) if math.isfinite(best) else reach


class SimulatedOperator:
    """``intend(t_ns, pose)`` -> (v_des, omega_des), from the delayed view of the robot."""

    def __init__(self, world, params: OperatorParams, *, omega_max: float, half_width: float, length: float):
        self.world = world
        self.params = params
        self.half_width, self.front = half_width, 0.5 * length
        self.follower = RouteFollower(world.route, params, omega_max)
        self.view = DelayedView(params.reaction_delay)
        self.wander = Wander(params.sloppiness, params.seed)
        self.backing_until_ns: int | None = None
        self.calm_until_ns: int | None = None
        self.turn_away = 0.0
        self.backoffs = 0
        self.yielded = [0.0, 0.0]  # handle offset the operator has accepted from the assist (m)

    def see(self, t_ns: int, pose) -> None:
        self.view.push(t_ns, pose)

    def intend(self, t_ns: int) -> tuple[float, float]:
        p = self.params
        pose = self.view.seen(t_ns)
        if pose is None:
            return 0.0, 0.0  # nothing on the display yet: hands at rest
        x, y, th = pose
        # aim at the route shifted sideways by the wander (perpendicular to the heading)
        off = self.wander.offset(self.follower.progress)
        v, omega = self.follower.intent(x + off * math.sin(th), y - off * math.cos(th), th)
        if self.backing_until_ns is not None and t_ns < self.backing_until_ns:
            return -p.back_speed, self.turn_away
        if self.backing_until_ns is not None:
            # scared once: not again before a second back_time has passed (no endless backing
            # when the robot cannot reverse, V_min = 0), pushing on with the route's steering
            self.calm_until_ns, self.backing_until_ns = t_ns + int(p.back_time * 1e9), None
        calm = self.calm_until_ns is not None and t_ns < self.calm_until_ns
        if (p.panic_gap > 0.0 and v > 0.0 and not calm
                and gap_ahead(self.world, pose, self.half_width, self.front) < p.panic_gap):
            self.backing_until_ns = t_ns + int(p.back_time * 1e9)
            self.backoffs += 1
            # pull back and turn toward the side with more room
            left = gap_ahead(self.world, (x, y, th + SIDE_LOOK_RAD), self.half_width, self.front)
            right = gap_ahead(self.world, (x, y, th - SIDE_LOOK_RAD), self.half_width, self.front)
            self.turn_away = TURN_AWAY_RAD_S if left >= right else -TURN_AWAY_RAD_S
            return -p.back_speed, self.turn_away
        return v, omega

    def hand_targets(self, dt: float, intended: tuple[float, float], handle: tuple[float, float]) -> tuple[float, float]:
        """Where the hand holds the handles: the intended positions, shifted by the part of the
        assist's displacement the operator accepts (``trust``), adopted with a first-order lag
        of time constant ``reaction_delay`` (haptic guidance followed, not just resisted)."""
        p = self.params
        if p.trust == 0.0:
            return intended
        a = 1.0 - math.exp(-dt / max(p.reaction_delay, 0.05))
        out = []
        for i in range(2):
            target = p.trust * (handle[i] - intended[i])
            self.yielded[i] += a * (target - self.yielded[i])
            out.append(intended[i] + self.yielded[i])
        return out[0], out[1]
