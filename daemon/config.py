"""Configuration: one schema assembled from the parameter dataclasses, loaded from TOML.

Each section of ``config.toml`` is one frozen dataclass whose fields are declared once with
:func:`daemon.params.param` (type, default, unit, bounds).  Loading validates types, ranges
and unknown keys; every error names the key and the file.  ``--set section.key=value``
overrides any key.  ``config.toml`` at the top of the repository is generated from this
schema (``ttc-assist config --defaults``) and a test keeps the two equal.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from daemon.assist import ConventionalParams, ProposedParams
from daemon.assist.tracking import TrackerParams
from daemon.params import ParamError, build, describe, param
from daemon.config_zenoh import ZenohSettings as ZenohParams
from daemon.runtime.shaping import LinkLatency
from daemon.ros2.params import Ros2Params
from device_sim.params import DeviceParams, OperatorParams
from robot_sim.params import LrfParams, RobotParams


class ConfigError(Exception):
    """A configuration problem: one line naming the file and the key."""

    def __init__(self, source: str, key: str, message: str):
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")
        self.source, self.key, self.message = source, key, message


@dataclass(frozen=True)
class SystemParams:
    namespace: str = param("ttc/robot0", doc="prefix of every Zenoh key of this system")
    log_level: str = param("info", choices=("debug", "info", "warning", "error"), doc="log verbosity")
    loop_spin_us: int = param(
        0,
        unit="us",
        lo=0,
        hi=900,
        doc="busy-wait this long before each loop deadline instead of sleeping (0: sleep only; 200 gives ~1 us wake-up jitter for ~20 % of a core at 1 kHz, see README benchmarks)",
    )
    device_rt_priority: int = param(
        0,
        unit="",
        lo=0,
        hi=99,
        doc="SCHED_FIFO priority of the device's 1 kHz loop thread (0: normal scheduling); needs CAP_SYS_NICE or RLIMIT_RTPRIO, else the loop runs normally and status says sched=other",
    )
    loop_window_s: float = param(
        2.0,
        unit="s",
        lo=0.5,
        hi=600.0,
        doc="sliding window of the loop statistics in status (rate, wake-up latency, missed ticks)",
    )
    start_timeout_s: float = param(
        90.0,
        unit="s",
        lo=5.0,
        hi=900.0,
        doc="`up`: a node must say READY=1 within this after its start or it is killed and restarted (as TimeoutStartSec=); its watchdog runs only from READY=1 on",
    )


@dataclass(frozen=True)
class AssistParams:
    method: str = param("proposed", choices=("proposed", "conventional", "none"), doc="force assist law")
    poll_hz: float = param(
        200.0,
        unit="Hz",
        lo=10.0,
        hi=2000.0,
        doc="how often the assist checks its inputs for staleness (a scan is handled on arrival in real time; in virtual time at this rate)",
        startup_only="the assist loop's period is fixed when the node starts",
    )
    latency_compensation: bool = param(
        False,
        doc="evaluate the arcs from the pose the robot will have when the force acts (scan age + force_delay_ms); beyond the paper",
    )
    force_delay_ms: float = param(
        0.0,
        unit="ms",
        lo=0.0,
        hi=10000.0,
        doc="expected one-way delay of the force link, added to the measured scan age when compensating",
    )


# The timeouts are the safety of every link: without them a cut link leaves the robot driving on
# its last command, the device applying its last force, the assist acting on an old scan.  They
# are runtime parameters (a slow network may need a longer one) but bounded above by
# SAFE_TIMEOUT_S in the file, on --set and at run time alike, so no setting switches them off:
# at V_max = 0.45 m/s a robot that lost its commands drives at most 0.45 * 0.5 = 0.23 m before it
# brakes (0.10 m more at dV_max = 1 m/s^2), a third of the 0.7 m operating range R_th.
SAFE_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class TimeoutParams:
    cmd_vel: float = param(
        0.2,
        unit="s",
        lo=0.0,
        lo_open=True,
        hi=SAFE_TIMEOUT_S,
        doc="robot stops when no cmd_vel arrived for this long (at most 0.5 s: safety, see README)",
    )
    force: float = param(
        0.25,
        unit="s",
        lo=0.0,
        lo_open=True,
        hi=SAFE_TIMEOUT_S,
        doc="device ramps the assist force to zero after this (at most 0.5 s: safety)",
    )
    scan: float = param(
        0.25,
        unit="s",
        lo=0.0,
        lo_open=True,
        hi=SAFE_TIMEOUT_S,
        doc="assist goes stale and commands zero force after this (at most 0.5 s: safety)",
    )
    force_ramp: float = param(
        0.1,
        unit="s",
        lo=0.001,
        doc="the assist force is ramped linearly to zero over the last force_ramp seconds of the force timeout",
    )

    def validate(self) -> None:
        if self.force_ramp > self.force:
            raise ParamError(
                "timeouts.force_ramp", f"must be <= timeouts.force ({self.force} s); got {self.force_ramp}"
            )


LINKS = ("device/cmd_vel", "device/state", "robot/odom", "robot/scan", "assist/force")


@dataclass(frozen=True)
class LatencyParams:
    """Per-link injection; TOML tables ``[latency."robot/scan"]`` and so on."""

    links: dict = param({}, doc="link name -> LinkLatency")

    def of(self, link: str) -> LinkLatency:
        return self.links.get(link, LinkLatency())


SECTIONS: dict[str, type] = {
    "system": SystemParams,
    "robot": RobotParams,
    "lrf": LrfParams,
    "device": DeviceParams,
    "operator": OperatorParams,
    "assist": AssistParams,
    "proposed": ProposedParams,
    "tracking": TrackerParams,
    "conventional": ConventionalParams,
    "zenoh": ZenohParams,
    "timeouts": TimeoutParams,
    "ros2": Ros2Params,
}


@dataclass(frozen=True)
class Config:
    system: SystemParams
    robot: RobotParams
    lrf: LrfParams
    device: DeviceParams
    operator: OperatorParams
    assist: AssistParams
    proposed: ProposedParams
    tracking: TrackerParams
    conventional: ConventionalParams
    zenoh: ZenohParams
    timeouts: TimeoutParams
    ros2: Ros2Params
    latency: LatencyParams
    source: str = "defaults"

    def to_dict(self) -> dict[str, dict[str, Any]]:
        out = {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}
        out["latency"] = {link: dataclasses.asdict(v) for link, v in self.latency.links.items()}
        return out

    def replace(self, section: str, **changes) -> "Config":
        """A new Config with ``section``'s fields changed (validated)."""
        values = {**dataclasses.asdict(getattr(self, section)), **changes}
        return dataclasses.replace(self, **{section: build(SECTIONS[section], values, section)})


def _build_latency(raw: Any) -> LatencyParams:
    if not isinstance(raw, dict):
        raise ParamError("latency", "must be a table of links")
    links = {link: LinkLatency() for link in LINKS}
    for link, values in raw.items():
        if link not in LINKS:
            raise ParamError(f"latency.{link}", f"unknown link (known: {', '.join(LINKS)})")
        if not isinstance(values, dict):
            raise ParamError(f"latency.{link}", "must be a table with delay_ms, jitter_ms, loss")
        links[link] = build(LinkLatency, values, f'latency."{link}"')
    return LatencyParams(links=links)


def from_dict(raw: dict[str, Any], source: str = "<dict>") -> Config:
    """Validate a parsed TOML document into a Config; raise ConfigError naming the key."""
    try:
        for name in raw:
            if name not in SECTIONS and name != "latency":
                raise ParamError(name, f"unknown section (known: {', '.join([*SECTIONS, 'latency'])})")
        sections = {}
        for name, cls in SECTIONS.items():
            values = raw.get(name, {})
            if not isinstance(values, dict):
                raise ParamError(name, "must be a table")
            sections[name] = build(cls, values, name)
        latency = _build_latency(raw.get("latency", {}))
    except ParamError as err:
        raise ConfigError(source, err.key, err.message) from None
    return Config(**sections, latency=latency, source=source)


# A parameter value is a number, a word or a short flat list: longer or deeper text is refused
# before the TOML parser sees it (tomllib recurses once per nesting level).
MAX_VALUE_CHARS = 4096
MAX_VALUE_DEPTH = 8


def nesting_depth(text: str) -> int:
    """Deepest nesting of ``[]``/``{}`` in ``text`` (brackets inside strings count too)."""
    depth = deepest = 0
    for ch in text:
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
    return deepest


def value_depth(value: Any) -> int:
    """Deepest nesting of lists and tables in a parsed value (iterative: any depth is safe)."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (list, dict)):
            deepest = max(deepest, d + 1)
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return deepest


def parse_override(text: str) -> tuple[list[str], Any]:
    """``section.key=value`` (value in TOML syntax; bare words are strings), the value at most
    MAX_VALUE_CHARS long and MAX_VALUE_DEPTH deep."""
    if "=" not in text:
        raise ConfigError("--set", text[:80], "expected section.key=value")
    dotted, value_text = (s.strip() for s in text.split("=", 1))
    path = _split_key(dotted)
    if len(path) < 2:
        raise ConfigError("--set", dotted[:80], "expected section.key=value")
    if len(value_text) > MAX_VALUE_CHARS:
        raise ConfigError("--set", dotted, f"value too long ({len(value_text)} characters, at most {MAX_VALUE_CHARS})")
    if nesting_depth(value_text) > MAX_VALUE_DEPTH:
        raise ConfigError("--set", dotted, f"value nested deeper than {MAX_VALUE_DEPTH} levels")
    try:
        value = tomllib.loads(f"v = {value_text}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text
    if value_depth(value) > MAX_VALUE_DEPTH:  # dotted keys ({a.b.c = 1}) nest without brackets
        raise ConfigError("--set", dotted, f"value nested deeper than {MAX_VALUE_DEPTH} levels")
    return path, value


def _split_key(dotted: str) -> list[str]:
    """Split ``latency.robot/scan.delay_ms`` or ``latency."robot/scan".delay_ms``."""
    if dotted.startswith("latency."):
        rest = dotted[len("latency.") :]
        link, _, key = rest.rpartition(".")
        return ["latency", link.strip('"'), key] if link else ["latency", rest]
    return dotted.split(".")


def apply_override(raw: dict[str, Any], path: list[str], value: Any) -> None:
    node = raw
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError("--set", ".".join(path), f"{part} is not a table")
    node[path[-1]] = value


def load(path: str | Path | None = None, overrides: list[str] = ()) -> Config:
    """Load ``path`` (None: defaults only), apply ``--set`` overrides, validate."""
    raw: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        source = str(path)
        try:
            raw = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(source, "", "file not found") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(source, "", f"not valid TOML: {err}") from None
        except RecursionError:
            raise ConfigError(source, "", "nested too deeply to be a configuration") from None
        except OSError as err:
            raise ConfigError(source, "", f"cannot read: {err.strerror}") from None
    for text in overrides:
        apply_override(raw, *parse_override(text))
    if overrides:
        source += " + --set"
    return from_dict(raw, source)


# --- TOML output (tomllib only reads) -------------------------------------------------------


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int,)):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def _table(lines: list[str], header: str, cls: type, values: dict[str, Any], with_doc: bool) -> None:
    lines.append(f"[{header}]")
    for row in describe(cls):
        line = f"{row['name']} = {_toml_value(values[row['name']])}"
        if with_doc:
            unit = f"[{row['unit']}] " if row.get("unit") else ""
            line = f"{line:<40} # {unit}{row.get('doc', '')}".rstrip()
        lines.append(line)
    lines.append("")


def to_toml(config: Config, with_doc: bool = True) -> str:
    lines: list[str] = []
    data = config.to_dict()
    for name, cls in SECTIONS.items():
        _table(lines, name, cls, data[name], with_doc)
    for link in LINKS:
        _table(
            lines,
            f'latency."{link}"',
            LinkLatency,
            data["latency"].get(link, dataclasses.asdict(LinkLatency())),
            with_doc,
        )
    return "\n".join(lines)
