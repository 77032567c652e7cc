"""The shape every benchmark section returns: figures with their reference, ratio and goal."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

__all__ = ["Figure", "Section", "format_sections"]


@dataclass
class Figure:
    """One measured number, next to the reference it is compared with.

    ``ratio`` = value / ref_value.  ``goal`` is a human-readable goal ("<= 1.5x reference"),
    ``met`` whether this run met it (None: no goal for this figure, or not measurable here).
    """

    name: str
    value: float
    unit: str
    ref_name: str | None = None
    ref_value: float | None = None
    goal: str | None = None
    met: bool | None = None

    @property
    def ratio(self) -> float | None:
        if self.ref_value is None or not math.isfinite(self.value):
            return None
        if self.ref_value == 0:
            return math.inf if self.value > 0 else 1.0
        return self.value / self.ref_value

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["ratio"] = self.ratio
        return d


@dataclass
class Section:
    """A group of figures (one benchmark), with free-text notes (what ran, what was skipped and why)."""

    name: str
    figures: list[Figure] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    details: dict = field(default_factory=dict)  # raw numbers for --json (per-run values, curves)

    def add(self, *args, **kwargs) -> Figure:
        f = Figure(*args, **kwargs)
        self.figures.append(f)
        return f

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "figures": [f.to_dict() for f in self.figures],
            "notes": list(self.notes),
            "details": self.details,
        }


def _num(x: float | None) -> str:
    if x is None:
        return "-"
    if not math.isfinite(x):
        return str(x)
    a = abs(x)
    if a == 0:
        return "0"
    if a >= 1000:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 0.1:
        return f"{x:.2f}"
    return f"{x:.3g}"


def format_sections(sections: list[Section]) -> str:
    """A plain-text table per section: figure | value | reference | ratio | goal."""
    lines: list[str] = []
    for s in sections:
        lines.append(f"== {s.name}")
        rows = [("figure", "value", "reference", "ratio", "goal")]
        for f in s.figures:
            ref = "-" if f.ref_name is None else f"{_num(f.ref_value)} {f.unit} ({f.ref_name})"
            r = f.ratio
            goal = "" if f.goal is None else f"{f.goal} " + {True: "[met]", False: "[MISSED]", None: "[n/a]"}[f.met]
            rows.append((f.name, f"{_num(f.value)} {f.unit}", ref, "-" if r is None else f"{_num(r)}x", goal))
        widths = [max(len(row[i]) for row in rows) for i in range(5)]
        for row in rows:
            lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        for n in s.notes:
            lines.append(f"  note: {n}")
        lines.append("")
    return "\n".join(lines)
