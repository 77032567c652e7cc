"""Ten simulated subject presets, A-J (models standing in for the paper's ten people).

Each preset is a set of ``[operator]`` overrides: grip stiffness K_h (N/m), visual reaction
delay (s), preferred speed (m/s), route sloppiness (m of lateral wander), the gap ahead at which
the subject gets scared and backs away (m), and the seed of the wander.  The values span what
the literature reports for relaxed grips (a few hundred N/m) and visual reaction times
(0.15-0.4 s); they were chosen once, before any experiment was run, and are not tuned to
reproduce the paper's result.
"""

from __future__ import annotations

SUBJECTS: dict[str, dict] = {
    "A": {"K_h": 250.0, "reaction_delay": 0.20, "speed": 0.30, "sloppiness": 0.15, "panic_gap": 0.25, "seed": 11},
    "B": {"K_h": 300.0, "reaction_delay": 0.25, "speed": 0.35, "sloppiness": 0.20, "panic_gap": 0.30, "seed": 12},
    "C": {"K_h": 400.0, "reaction_delay": 0.15, "speed": 0.25, "sloppiness": 0.10, "panic_gap": 0.20, "seed": 13},
    "D": {"K_h": 200.0, "reaction_delay": 0.30, "speed": 0.40, "sloppiness": 0.25, "panic_gap": 0.35, "seed": 14},
    "E": {"K_h": 350.0, "reaction_delay": 0.20, "speed": 0.30, "sloppiness": 0.30, "panic_gap": 0.25, "seed": 15},
    "F": {"K_h": 500.0, "reaction_delay": 0.35, "speed": 0.35, "sloppiness": 0.15, "panic_gap": 0.30, "seed": 16},
    "G": {"K_h": 300.0, "reaction_delay": 0.15, "speed": 0.20, "sloppiness": 0.05, "panic_gap": 0.15, "seed": 17},
    "H": {"K_h": 250.0, "reaction_delay": 0.40, "speed": 0.40, "sloppiness": 0.20, "panic_gap": 0.40, "seed": 18},
    "I": {"K_h": 450.0, "reaction_delay": 0.25, "speed": 0.30, "sloppiness": 0.35, "panic_gap": 0.30, "seed": 19},
    "J": {"K_h": 350.0, "reaction_delay": 0.30, "speed": 0.35, "sloppiness": 0.25, "panic_gap": 0.35, "seed": 20},
}


def subject_overrides(name: str) -> list[str]:
    """``--set`` style overrides for subject ``name`` (route-following, one lap)."""
    if name not in SUBJECTS:
        raise ValueError(f"subject {name!r}: known subjects are {', '.join(SUBJECTS)}")
    return ["operator.intent=route", "operator.loop=false",
            *(f"operator.{k}={v}" for k, v in SUBJECTS[name].items())]


def parse_subjects(spec: str) -> list[str]:
    """``A-J``, ``A,C,E`` or ``B`` -> list of subject names."""
    names: list[str] = []
    for part in spec.replace(" ", "").split(","):
        if not part:
            continue
        if "-" in part:
            lo, hi = part.split("-", 1)
            keys = list(SUBJECTS)
            if lo not in SUBJECTS or hi not in SUBJECTS or keys.index(lo) > keys.index(hi):
                raise ValueError(f"subjects {part!r}: expected a range like A-J")
            names += keys[keys.index(lo): keys.index(hi) + 1]
        elif part in SUBJECTS:
            names.append(part)
        else:
            raise ValueError(f"subject {part!r}: known subjects are {', '.join(SUBJECTS)}")
    return list(dict.fromkeys(names))
