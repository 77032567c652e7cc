"""What a parameter set scores on a population of simulated subjects (pure Python/numpy).

A trial drives the course once per subject with the proposed assist and one parameter set
(the same subjects and seeds for every trial, so trials differ by their parameters only).  Its
objectives, all minimised and averaged over the subjects (per run):

1. ``collisions``: contact onsets (daemon/report/metrics.py ``collisions``) — first in
   priority: the recommended set is the front's member with the fewest;
2. ``time_s``: time start→finish, **censored**: an unfinished run counts as its run length
   after the start line (``time_censored_s``: the limit minus the start-line time, or the whole
   limit) **plus** ``penalty_s`` (default 30 s), so that not finishing is always worse than
   finishing at the limit;
3. ``effort_Ns``: hand effort ∫(|f_hand_v| + |f_hand_omega|) dt, N·s;
4. ``against_Ns``: force spent against the operator's intent, measured as the hand force
   opposing the assist force, ∫ Σ max(0, −f_hand·sign(f_cmd)) dt (``against_assist_Ns``), N·s.

Constraint (feasible when <= 0): mean collisions − mean collisions of the same subjects and
seeds with no assist: a set may not collide more than no assist does.
"""

from __future__ import annotations

import math

import numpy as np

OBJECTIVES: tuple[str, ...] = ("collisions", "time_s", "effort_Ns", "against_Ns")
LABELS = {
    "collisions": "collisions per run",
    "time_s": "time start→finish, censored [s]",
    "effort_Ns": "hand effort [N·s]",
    "against_Ns": "force against the operator [N·s]",
}
DEFAULT_PENALTY_S = 30.0


def censored_time(row: dict, penalty_s: float) -> float:
    """``time_s`` of a completed run; else its censored time plus ``penalty_s``."""
    if row["completed"]:
        return float(row["time_s"])
    return float(row["time_censored_s"]) + penalty_s


def score(rows: list[dict], penalty_s: float = DEFAULT_PENALTY_S) -> dict[str, float]:
    """The objectives of one population of runs (means per run), plus ``completed`` (share)."""
    if not rows:
        raise ValueError("score: no runs")
    out = {
        "collisions": float(np.mean([r["collisions"] for r in rows])),
        "time_s": float(np.mean([censored_time(r, penalty_s) for r in rows])),
        "effort_Ns": float(np.mean([r["effort_Ns"] for r in rows])),
        "against_Ns": float(np.mean([r["against_assist_Ns"] for r in rows])),
        "completed": float(np.mean([bool(r["completed"]) for r in rows])),
    }
    bad = [k for k, v in out.items() if not math.isfinite(v)]
    if bad:
        raise ValueError(f"score: not finite: {', '.join(bad)}")
    return out


def constraint(scores: dict, none_scores: dict) -> float:
    """<= 0 when the set collides no more than no assist (per run, on the same subjects)."""
    return scores["collisions"] - none_scores["collisions"]


def recommend(front: list[dict], reference: dict) -> dict | None:
    """From feasible Pareto members (dicts with the objectives): the fewest collisions; ties
    broken by the smallest sum of the other objectives, each relative to ``reference`` (the
    defaults' scores) — so a member is chosen for being better than the defaults overall."""
    if not front:
        return None
    fewest = min(m["collisions"] for m in front)
    tied = [m for m in front if m["collisions"] == fewest]

    def relative(m: dict) -> float:
        return sum(m[k] / reference[k] if reference[k] > 0 else m[k] for k in OBJECTIVES[1:])

    return min(tied, key=relative)
