"""The simulated world's state, kept across a node restart (as a real robot would).

A real robot that loses its controller process is still where it was, and a real operator does
not start the route again because the haptic station rebooted.  The simulated robot and device
therefore keep the little state that makes them "where they were" (robot: pose, collisions,
distance, lines crossed; device: the operator's route progress and laps) in a state file, and a
restarted process resumes from it.

* The file: ``{runtime dir}/{namespace, '/' as '%'}/{node}.json``.  The runtime dir is
  ``$RUNTIME_DIRECTORY`` (systemd's ``RuntimeDirectory=``), else ``$XDG_RUNTIME_DIR/ttc-assist``,
  else ``/tmp/ttc-assist-<uid>``; it is created mode 0700 and refused when it belongs to another
  user or others may write it (nothing else on the host may plant a state).
* Written at a bounded rate (``WRITE_PERIOD_S``, 5 Hz) by a background thread: the node's loop
  only hands over a small dict (``offer``); the write is atomic (temporary file + rename), so a
  kill at any moment leaves the previous or the new state, never half of one.  A restarted node
  resumes at most ``WRITE_PERIOD_S`` plus one service period behind.
* A clean stop (SIGTERM, ``up`` stopping, ``systemctl stop``) ends the simulated run and deletes
  the file: the next start is a fresh run at the start pose.  A crash, a SIGKILL or a watchdog
  kill leaves it, and the node started next resumes.
* Only the real-time node processes use it (``daemon.runtime.host``); virtual-time runs never
  read or write a state file.  A file that does not parse, has the wrong shape or values out of
  bounds is ignored with one log line (a fresh start), never an exception.
"""

from __future__ import annotations

import json
import logging
import math
import os
import stat
import tempfile
import threading
from pathlib import Path

__all__ = ["runtime_dir", "StateKeeper", "MAX_STATE_BYTES"]

WRITE_PERIOD_S = 0.2
MAX_STATE_BYTES = 4096

log = logging.getLogger("ttc_assist")


def runtime_dir(env=None) -> Path:
    """This user's private runtime directory (created 0700; ``OSError`` if it is not private)."""
    env = os.environ if env is None else env
    if env.get("RUNTIME_DIRECTORY"):
        # systemd's: with DynamicUser= a symlink into /run/private, so the real directory is checked
        d = Path(env["RUNTIME_DIRECTORY"].split(":")[0]).resolve()
    elif env.get("XDG_RUNTIME_DIR"):
        d = Path(env["XDG_RUNTIME_DIR"]) / "ttc-assist"
    else:
        d = Path(tempfile.gettempdir()) / f"ttc-assist-{os.getuid()}"
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = d.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise OSError(
            f"{d} is not a private directory of this user (owner uid {st.st_uid}, mode "
            f"{stat.S_IMODE(st.st_mode):o}): refusing to keep state there"
        )
    return d


def state_path(namespace: str, node: str, env=None) -> Path:
    return runtime_dir(env) / namespace.replace("%", "%25").replace("/", "%") / f"{node}.json"


class StateKeeper:
    """``load()`` the state a predecessor left, ``offer(state)`` from the loop (store only), a
    thread writes the newest offer every ``period_s``; ``clear()`` on a clean stop."""

    def __init__(self, path: Path, period_s: float = WRITE_PERIOD_S):
        self.path = Path(path)
        self.period_s = period_s
        self._offer: dict | None = None
        self._written: dict | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.writes = self.errors = 0

    @classmethod
    def for_node(cls, namespace: str, node: str) -> "StateKeeper | None":
        try:
            return cls(state_path(namespace, node))
        except OSError as e:
            log.warning("%s: simulator state is not kept across restarts: %s", node, e)
            return None

    def load(self) -> dict | None:
        """The predecessor's state, or None (none, or unreadable: logged)."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as e:
            log.warning("state file %s not read (%s): a fresh start", self.path, e)
            return None
        try:
            if len(raw) > MAX_STATE_BYTES:
                raise ValueError(f"{len(raw)} bytes, at most {MAX_STATE_BYTES}")
            doc = json.loads(raw)
            if not isinstance(doc, dict):
                raise ValueError("not a JSON object")
            return doc
        except ValueError as e:
            log.warning("state file %s ignored (%s): a fresh start", self.path, e)
            return None

    def start(self) -> "StateKeeper":
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._thread = threading.Thread(target=self._run, name="state-writer", daemon=True)
        self._thread.start()
        return self

    def offer(self, state: dict) -> None:
        """From the node's loop: hand over the current state (no I/O here)."""
        self._offer = state

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.write_now()

    def write_now(self) -> None:
        state = self._offer
        if state is None or state == self._written:
            return
        try:
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(state), encoding="utf-8")
            os.replace(tmp, self.path)
            self._written = state
            self.writes += 1
        except (OSError, TypeError, ValueError) as e:
            self.errors += 1
            if self.errors == 1:
                log.warning("state file %s not written: %s", self.path, e)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2 * self.period_s + 1.0)

    def clear(self) -> None:
        """A clean stop: the simulated run is over; the next start is a fresh one."""
        self.stop()
        for p in (self.path, self.path.with_suffix(".tmp")):
            try:
                p.unlink()
            except OSError:
                pass


def finite(doc: dict, key: str, lo: float, hi: float) -> float:
    """``doc[key]`` as a float in [lo, hi]; ``ValueError`` naming the key otherwise."""
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise ValueError(f"{key}: expected a number in [{lo}, {hi}], got {v!r}")
    return float(v)


def count(doc: dict, key: str, hi: int = 10**9) -> int:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
        raise ValueError(f"{key}: expected a count in [0, {hi}], got {v!r}")
    return v


def attach(node, namespace: str) -> StateKeeper | None:
    """For a node process: resume ``node`` (``node.resume(doc)``) from the state its predecessor
    left, then keep its state (``node.sim_state()``, offered from its service task).  None when
    the node keeps no simulator state or the runtime dir is not private."""
    if not hasattr(node, "sim_state"):
        return None
    keeper = StateKeeper.for_node(namespace, node.name)
    if keeper is None:
        return None
    doc = keeper.load()
    if doc is not None:
        try:
            node.resume(doc)
            log.info("%s resumed the simulated state of its predecessor (%s)", node.name, keeper.path)
        except ValueError as e:
            log.warning("state file %s ignored (%s): a fresh start", keeper.path, e)
    node.service_hooks.append(lambda t_ns: keeper.offer(node.sim_state()))
    return keeper.start()


def detach(keeper: StateKeeper | None, clean: bool) -> None:
    """At the end of a node process: a clean stop deletes the state, a failure keeps it."""
    if keeper is not None:
        keeper.clear() if clean else keeper.stop()
