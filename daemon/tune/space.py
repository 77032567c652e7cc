"""The tuner's search space: which declared parameters it varies, and within which ranges.

Every dimension names a parameter declared once in its section's dataclass (daemon/params.py
``param``: type, unit, bounds).  The search range is this module's choice (most declared bounds
are open above: a gain has no natural maximum); :func:`dimensions` refuses a range that leaves
the declared bounds, and every sampled set is validated by the configuration loader before a
run starts, so the tuner never evaluates a value the configuration would refuse.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from daemon.params import coerce_value


@dataclass(frozen=True)
class Dim:
    key: str  # section.name
    lo: float
    hi: float
    log: bool = False
    step: int | None = None  # integers: the grid lo, lo + step, ...

    @property
    def section(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]


# Table 2 of the paper (our defaults) lies inside every range; see docs/tuning.md for the reasons.
SEARCH: tuple[Dim, ...] = (
    Dim("proposed.T_th", 2.0, 20.0, log=True),  # s; paper 10 s "set to a large value"
    Dim("proposed.R_th", 0.4, 1.5),  # m; paper 0.7 m "calculation cost and safety"
    Dim("proposed.N", 5, 41, step=2),  # odd: the straight line stays a candidate; paper 21
    Dim("proposed.K_v", 1.0, 20.0, log=True),  # N/(m/s); default 7.5 (paper 3.0e6 device units)
    Dim("proposed.K_omega", 0.5, 6.0, log=True),  # N/(rad/s); default 2.25 (paper 1.7)
    Dim("proposed.G_LPF", 0.25, 4.0, log=True),  # rad/s; paper 1.0
)


def declared_field(key: str) -> dataclasses.Field:
    from daemon.config import SECTIONS

    section, name = key.split(".", 1)
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    return fields[name]


def dimensions(search: tuple[Dim, ...] = SEARCH) -> tuple[Dim, ...]:
    """``search``, each range checked against the declared type and bounds (ValueError if not)."""
    for d in search:
        f = declared_field(d.key)
        for end in (d.lo, d.hi):
            coerce_value(f, int(end) if d.step else float(end), d.key)  # raises ParamError, naming the key
        if not d.lo < d.hi:
            raise ValueError(f"{d.key}: search range [{d.lo}, {d.hi}] is empty")
    return search


def suggest(trial, search: tuple[Dim, ...] = SEARCH) -> dict[str, float | int]:
    """One parameter set from an Optuna trial: ``{section.name: value}``."""
    out: dict[str, float | int] = {}
    for d in dimensions(search):
        if d.step:
            out[d.key] = trial.suggest_int(d.key, int(d.lo), int(d.hi), step=d.step)
        else:
            out[d.key] = trial.suggest_float(d.key, d.lo, d.hi, log=d.log)
    return out


def defaults(search: tuple[Dim, ...] = SEARCH) -> dict[str, float | int]:
    """The declared defaults of the searched parameters."""
    return {d.key: declared_field(d.key).default for d in search}


def overrides(params: dict) -> list[str]:
    """``--set`` strings of a parameter set."""
    return [f"{k}={v!r}" for k, v in params.items()]


def toml_fragment(params: dict, header: str = "") -> str:
    """A TOML fragment ``--config`` accepts: one table per section."""
    lines = [f"# {line}" for line in header.splitlines()]
    for section in dict.fromkeys(k.split(".", 1)[0] for k in params):
        lines += ["", f"[{section}]"]
        lines += [f"{k.split('.', 1)[1]} = {v!r}" for k, v in params.items() if k.startswith(section + ".")]
    return "\n".join(lines).lstrip("\n") + "\n"
