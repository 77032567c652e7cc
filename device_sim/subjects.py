"""Simulated subjects drawn from seeded distributions (models standing in for people).

Subject ``i`` of a population is drawn from its own random stream ``(POPULATION_SEED, i)``, so
a larger population contains the smaller ones: "A-J" (the paper's table) are subjects 0-9, and
``--population 100`` is subjects 0-99 (named A-Z, then S027 ... S100).  The ranges and the source
of each are in docs/subjects.md; they were written before the first run of the experiment and
are not tuned to its results (changes, if any, are listed there with their reason).
"""

from __future__ import annotations

import math
import string

import numpy as np

POPULATION_SEED = 2020
LETTERS = string.ascii_uppercase

# parameter -> (distribution, low, high); "u": uniform, "log": log-uniform, "signed": a
# magnitude uniform in [low, high] with a random sign.  docs/subjects.md cites each range.
RANGES: dict[str, tuple[str, float, float]] = {
    "M_h": ("u", 0.45, 0.65),
    "K_h": ("log", 100.0, 400.0),
    "B_h": ("u", 5.0, 15.0),
    "speed": ("u", 0.25, 0.40),
    "fov_deg": ("u", 60.0, 90.0),
    "view_range": ("u", 3.0, 5.0),
    "video_latency": ("u", 0.10, 0.20),
    "dist_bias": ("signed", 0.10, 0.20),
    "dist_noise": ("u", 0.10, 0.20),
    "reaction_delay": ("u", 0.20, 0.50),
    "surprise_delay": ("u", 0.80, 1.50),
    "correction_period": ("u", 0.25, 0.60),
    "preview": ("u", 1.0, 2.0),
    "margin": ("u", 0.05, 0.20),
    "narrow_width": ("u", 0.9, 1.5),
    "steer_gain": ("u", 1.0, 2.5),
    "panic_dist": ("u", 0.15, 0.40),
    "back_time": ("u", 0.5, 1.2),
    "force_threshold": ("u", 0.2, 1.0),
    "yield_gain": ("u", -0.5, 1.0),
}


def name_of(i: int) -> str:
    """Subject ``i``'s name: A-Z for 0-25, then S027, S028, ...

    Parameters
    ----------
    i : int
        Index in the population (>= 0).

    Returns
    -------
    str
        The name.
    """
    return LETTERS[i] if i < len(LETTERS) else f"S{i + 1:03d}"


def index_of(name: str) -> int:
    """The index of subject ``name`` (the inverse of :func:`name_of`).

    Parameters
    ----------
    name : str
        A letter A-Z or S027, S028, ...

    Returns
    -------
    int
        Index in the population; ValueError for any other name.
    """
    if len(name) == 1 and name in LETTERS:
        return LETTERS.index(name)
    if len(name) == 4 and name[0] == "S" and name[1:].isdigit() and int(name[1:]) > len(LETTERS):
        return int(name[1:]) - 1
    raise ValueError(f"subject {name!r}: expected a letter A-Z or S027, S028, ...")


def draw(i: int, population_seed: int = POPULATION_SEED) -> dict:
    """Subject ``i``'s ``[operator]`` parameters (and its seed).

    Parameters
    ----------
    i : int
        Index in the population (its own random stream ``(population_seed, i)``).
    population_seed : int, optional
        Seed of the population.

    Returns
    -------
    dict
        ``[operator]`` key -> value drawn from RANGES (in that key's unit), and ``seed``.
    """
    rng = np.random.default_rng([population_seed, i])
    out: dict = {}
    for key, (kind, lo, hi) in RANGES.items():
        u = float(rng.uniform())
        if kind == "log":
            value = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        elif kind == "signed":
            value = (lo + u * (hi - lo)) * (1.0 if rng.uniform() < 0.5 else -1.0)
        else:
            value = lo + u * (hi - lo)
        out[key] = round(value, 4)
    out["seed"] = int(rng.integers(1, 2**31 - 1))
    return out


def subject(name: str) -> dict:
    """Subject ``name``'s ``[operator]`` parameters: :func:`draw` of its index.

    Parameters
    ----------
    name : str
        A subject name (A-Z, S027, ...).

    Returns
    -------
    dict
        As :func:`draw`.
    """
    return draw(index_of(name))


def subject_overrides(name: str) -> list[str]:
    """``--set`` style overrides for subject ``name`` (drive the course once).

    Parameters
    ----------
    name : str
        A subject name (A-Z, S027, ...).

    Returns
    -------
    list of str
        ``operator.KEY=VALUE`` settings.
    """
    return ["operator.intent=course", "operator.loop=false", *(f"operator.{k}={v}" for k, v in subject(name).items())]


def population(n: int) -> list[str]:
    """The names of the first ``n`` subjects.

    Parameters
    ----------
    n : int
        Population size, 1 to 999.

    Returns
    -------
    list of str
        Names of subjects 0 to n - 1.
    """
    if not 1 <= n <= 999:
        raise ValueError(f"--population: expected 1 to 999 subjects, got {n}")
    return [name_of(i) for i in range(n)]


def parse_subjects(spec: str) -> list[str]:
    """``A-J``, ``A,C,E``, ``B`` or ``S027-S040`` -> list of subject names.

    Parameters
    ----------
    spec : str
        Comma-separated names and ranges.

    Returns
    -------
    list of str
        The names in the order given, each once.
    """
    names: list[str] = []
    for part in spec.replace(" ", "").split(","):
        if not part:
            continue
        if "-" in part:
            lo, hi = part.split("-", 1)
            a, b = index_of(lo), index_of(hi)
            if a > b:
                raise ValueError(f"subjects {part!r}: expected a range like A-J")
            names += [name_of(i) for i in range(a, b + 1)]
        else:
            names.append(name_of(index_of(part)))
    return list(dict.fromkeys(names))
