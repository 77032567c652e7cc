"""One recorded run: :class:`RunTrace`, the data contract between the experiment code and the report.

A run is a set of equal-length, uniformly sampled (~100 Hz) time series plus a ``meta`` dict and a
list of ``events``.  Units: s, m, rad, m/s, rad/s, N.

``meta`` must hold at least ``subject`` (str, "A".."J"), ``method`` ("proposed" | "conventional"
| "none"), ``world`` (a world name or path for :func:`robot_sim.world.load_world`), ``T_th`` (s)
and ``seed`` (int); ``latency_ms`` is optional (absent = no added delay).

Arrays (see :data:`ARRAY_FIELDS`):

=================  ==========================================================================
``t``              s, from the run's start, non-decreasing
``x, y, theta``    robot pose in the world frame (m, m, rad)
``v, omega``       robot response velocities (m/s, rad/s)
``v_cmd``          device translational velocity command, eq. (7) (m/s)
``omega_cmd``      device angular velocity command, eq. (8) (rad/s)
``f_cmd_v/omega``  force commanded at the device (N, after saturation)
``f_op_v/omega``   RFOB estimate of the operator's force (N)
``f_hand_v/omega`` true hand force (N)
``case``           int: 0 no assist, 1 Case 1 (angular only), 2 Case 2 (both)
``ttc``            s, may be +inf
``collided``       bool, the robot footprint is in contact with an obstacle
``clearance``      m, footprint-to-nearest-obstacle distance; NaN where not sampled
=================  ==========================================================================

``events``: a list of dicts with ``t`` (s), ``kind`` (``"start_line"`` | ``"finish_line"`` |
``"collision"``; other kinds are kept but ignored by the metrics), ``x``, ``y`` (m).

``extra``: optional further per-sample arrays (same length), saved and loaded with the run.

Save/load: :meth:`RunTrace.to_npz` / :meth:`RunTrace.from_npz` (``np.savez_compressed``;
``meta`` and ``events`` stored as JSON strings, no pickling).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

ARRAY_FIELDS: tuple[str, ...] = (
    "t",
    "x",
    "y",
    "theta",
    "v",
    "omega",
    "v_cmd",
    "omega_cmd",
    "f_cmd_v",
    "f_cmd_omega",
    "f_op_v",
    "f_op_omega",
    "f_hand_v",
    "f_hand_omega",
    "case",
    "ttc",
    "collided",
    "clearance",
)
REQUIRED_META: tuple[str, ...] = ("subject", "method", "world", "T_th", "seed")
METHODS: tuple[str, ...] = ("proposed", "conventional", "none")
NPZ_FORMAT = 1


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _ro(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class RunTrace:
    """One run (see the module doc).  Arrays are copied, converted and made read-only.

    ``case`` becomes int64, ``collided`` bool, everything else float64.  Raises ``ValueError``
    on a missing meta key, unequal lengths, a non-1-D array, a decreasing ``t`` or an event
    without ``t``/``kind``.
    """

    meta: dict
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    v_cmd: np.ndarray
    omega_cmd: np.ndarray
    f_cmd_v: np.ndarray
    f_cmd_omega: np.ndarray
    f_op_v: np.ndarray
    f_op_omega: np.ndarray
    f_hand_v: np.ndarray
    f_hand_omega: np.ndarray
    case: np.ndarray
    ttc: np.ndarray
    collided: np.ndarray
    clearance: np.ndarray
    events: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        meta = dict(self.meta)
        missing = [k for k in REQUIRED_META if k not in meta]
        if missing:
            raise ValueError(f"RunTrace.meta: missing {', '.join(missing)}")
        meta["subject"] = str(meta["subject"])
        meta["method"] = str(meta["method"])
        object.__setattr__(self, "meta", meta)

        n = None
        for name in ARRAY_FIELDS:
            raw = getattr(self, name)
            if name == "case":
                a = np.array(raw, dtype=np.int64)
            elif name == "collided":
                a = np.array(raw, dtype=bool)
            else:
                a = np.array(raw, dtype=float)
            if a.ndim != 1:
                raise ValueError(f"RunTrace.{name}: expected a 1-D array, got shape {a.shape}")
            if n is None:
                n = a.size
            elif a.size != n:
                raise ValueError(f"RunTrace.{name}: length {a.size} != len(t) {n}")
            object.__setattr__(self, name, _ro(a))
        if n and np.any(np.diff(self.t) < 0):
            raise ValueError("RunTrace.t: must be non-decreasing")

        extra = {}
        for name, raw in dict(self.extra).items():
            a = np.array(raw)
            if a.ndim < 1 or a.shape[0] != n:
                raise ValueError(f"RunTrace.extra[{name!r}]: first dimension {a.shape} != len(t) {n}")
            extra[str(name)] = _ro(a)
        object.__setattr__(self, "extra", extra)

        events = []
        for i, ev in enumerate(self.events):
            ev = dict(ev)
            if "t" not in ev or "kind" not in ev:
                raise ValueError(f"RunTrace.events[{i}]: needs 't' and 'kind', got {sorted(ev)}")
            ev["t"] = float(ev["t"])
            ev["kind"] = str(ev["kind"])
            for k in ("x", "y"):
                ev[k] = math.nan if ev.get(k) is None else float(ev[k])
            events.append(ev)
        events.sort(key=lambda e: e["t"])
        object.__setattr__(self, "events", events)

    # -- convenience -------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def subject(self) -> str:
        return self.meta["subject"]

    @property
    def method(self) -> str:
        return self.meta["method"]

    @property
    def label(self) -> str:
        """``"subject B, proposed"`` (plus the latency when the meta has one)."""
        s = f"subject {self.subject}, {self.method}"
        if self.meta.get("latency_ms") is not None:
            s += f", {float(self.meta['latency_ms']):g} ms"
        return s

    def events_of(self, kind: str) -> list[dict]:
        """The events of one kind, in time order."""
        return [e for e in self.events if e["kind"] == kind]

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_columns(
        cls, meta: Mapping, columns: Mapping[str, Any], events: Iterable[Mapping] = (), extra: Mapping | None = None
    ) -> "RunTrace":
        """Build from a mapping holding every name in :data:`ARRAY_FIELDS` (extra keys ignored)."""
        missing = [k for k in ARRAY_FIELDS if k not in columns]
        if missing:
            raise ValueError(f"RunTrace.from_columns: missing columns {', '.join(missing)}")
        return cls(
            meta=dict(meta),
            **{k: columns[k] for k in ARRAY_FIELDS},
            events=[dict(e) for e in events],
            extra=dict(extra or {}),
        )

    @classmethod
    def from_records(cls, meta: Mapping, records: Iterable[Mapping], events: Iterable[Mapping] = ()) -> "RunTrace":
        """Build from per-sample dicts (one per tick), each holding every :data:`ARRAY_FIELDS` key."""
        records = list(records)
        cols = {k: [r[k] for r in records] for k in ARRAY_FIELDS}
        return cls.from_columns(meta, cols, events)

    # -- persistence ---------------------------------------------------------------------------
    def to_npz(self, path: str | Path) -> Path:
        """Write the run with ``np.savez_compressed``; returns the path written.

        ``np.savez_compressed`` appends ``.npz`` when the name lacks it; the returned path has it.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in ARRAY_FIELDS}
        arrays.update({f"extra__{k}": v for k, v in self.extra.items()})
        np.savez_compressed(
            path,
            **arrays,
            meta_json=np.array(json.dumps(self.meta, default=_json_default)),
            events_json=np.array(json.dumps(self.events, default=_json_default)),
            format_version=np.array(NPZ_FORMAT),
        )
        return path

    @classmethod
    def from_npz(cls, path: str | Path) -> "RunTrace":
        """Read a run written by :meth:`to_npz` (no pickle)."""
        with np.load(Path(path), allow_pickle=False) as z:
            missing = [k for k in (*ARRAY_FIELDS, "meta_json", "events_json") if k not in z.files]
            if missing:
                raise ValueError(f"{path}: not a RunTrace file (missing {', '.join(missing)})")
            meta = json.loads(str(z["meta_json"]))
            events = json.loads(str(z["events_json"]))
            cols = {k: z[k] for k in ARRAY_FIELDS}
            extra = {k[len("extra__") :]: z[k] for k in z.files if k.startswith("extra__")}
        return cls.from_columns(meta, cols, events, extra)
