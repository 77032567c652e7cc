"""Recording runs as MCAP files that open in Foxglove.

* :class:`McapRecorder` -- an MCAP writer fed with bus payloads (or decoded messages) and their
  log time; the channels are :mod:`daemon.viz.convert`'s (the same as the live view).
* :func:`record_live` -- ``ttc-assist record FILE.mcap [--duration S]``: a Zenoh client that
  subscribes to every key under the namespace (``{ns}/**``) while the system runs in real time.
  Log time = arrival on this host (wall clock, ns since the epoch); publish time = the
  sender's stamp moved onto the wall clock (same host: a shared monotonic clock).
* :func:`record_virtual_run` -- the same for a :class:`daemon.virtual.VirtualSystem`: a probe
  bus on the system subscribes to ``{ns}/**`` and a virtual-time sampler writes what arrived;
  log time = virtual ns.  Usage (e.g. in ``daemon.experiment.simulate``)::

      system = VirtualSystem(cfg, seed=spec.seed)
      rec = record_virtual_run(system, out_dir / "runs" / f"{spec.subject}_{spec.method}.mcap",
                               metadata={"subject": spec.subject, "method": spec.method})
      ...  system.run(...); system.close()
      rec.close()                   # after system.close(): the safe-stop messages are recorded too

Every file carries an MCAP metadata record ``ttc-assist`` (namespace, world, method, T_th, source
real|virtual, the effective configuration as TOML, plus the caller's metadata), which
``ttc-assist plot`` reads back.  Log times are non-decreasing within the file.

A recorder killed mid-write (SIGKILL, power loss) leaves a file without its summary and index.
To bound what is lost, the open chunk is closed and handed to the OS whenever ``FLUSH_S`` (1 s)
of log time has passed since the last flush, or once it holds ``CHUNK_BYTES`` (256 kB): a kill
loses at most the last second of messages (less at high data rates).  :func:`read_messages`
reads such a file record by record and recovers every complete chunk.
"""

from __future__ import annotations

import datetime
import signal
import sys
import time
from pathlib import Path

from daemon.viz.convert import Converter, Out, channels, runtime_params_from_config

INBOX_SIZE = 8192
FLUSH_S = 1.0  # [s of log time] the open chunk is written out at least this often
CHUNK_BYTES = 256 * 1024  # [bytes, uncompressed] or when it holds this much
METADATA_NAME = "ttc-assist"
LIVE_POLL_S = 0.01
PROGRESS_PERIOD_S = 0.5


class RecordError(RuntimeError):
    """The recording could not be written (bad path, disk full...)."""


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("ttc-assist")
    except Exception:
        return "dev"


class McapRecorder:
    """Writes one run into ``path`` (zstd-compressed chunks, full index and statistics).

    ``record(suffix, payload, log_time_ns)`` converts one bus sample (``suffix`` = its key
    under the namespace); ``params`` logs ``/system/params``; ``close()`` finishes the file and returns a summary.  Channels and
    schemas are registered when their first message is written.  A log time earlier than the
    previous one is raised to it, so log times never decrease.
    """

    def __init__(
        self,
        path,
        config,
        *,
        source: str,
        stamp_offset_ns: int = 0,
        metadata: dict | None = None,
        world=None,
        compression: str = "zstd",
    ):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise RecordError(f"{self.path}: the file name must end in .mcap")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb")
        except OSError as e:
            raise RecordError(f"{self.path}: cannot write ({e.strerror or e})") from None
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._w = Writer(self._fh, compression=comp, chunk_size=CHUNK_BYTES)
        self._w.start(profile="", library=f"ttc-assist {_version()} (mcap-python)")
        self.config = config
        self.converter = Converter(config, stamp_offset_ns=stamp_offset_ns, world=world)
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.bytes_in = 0
        self._last_log = 0
        self._last_flush: int | None = None  # log time of the last flush
        self._closed = False
        meta = {
            "namespace": config.system.namespace,
            "world": str(config.robot.world),
            "method": config.assist.method,
            "T_th": repr(float(config.proposed.T_th)),
            "source": source,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "ttc_assist": _version(),
        }
        try:
            from daemon.config import to_toml

            meta["config"] = to_toml(config, with_doc=False)
        except Exception:
            pass
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self.metadata = meta
        self._w.add_metadata(METADATA_NAME, meta)

    # ---- writing --------------------------------------------------------------------------
    def _channel_id(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        spec = channels().get(topic) or next((s for s in self.converter.extra.values() if s.topic == topic), None)
        if spec is None:
            raise KeyError(f"no channel for {topic}")
        sid = 0
        if spec.schema_name:
            k = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            sid = self._schemas.get(k)
            if sid is None:
                sid = self._schemas[k] = self._w.register_schema(
                    spec.schema_name, spec.schema_encoding, spec.schema_data
                )
        cid = self._channels[topic] = self._w.register_channel(
            topic, spec.message_encoding, sid, {"source": spec.source}
        )
        return cid

    def write(self, outs: list[Out]) -> None:
        if self._closed:
            raise RecordError("recording already closed")
        for o in outs:
            cid = self._channel_id(o.topic)
            lt = o.log_time if o.log_time >= self._last_log else self._last_log
            self._last_log = lt
            n = self.counts.get(o.topic, 0)
            try:
                self._w.add_message(cid, log_time=lt, data=o.data, publish_time=max(0, o.publish_time), sequence=n)
            except OSError as e:
                raise RecordError(f"{self.path}: write failed ({e.strerror or e})") from None
            self.counts[o.topic] = n + 1
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        """Close the open chunk and write it to the file every FLUSH_S of log time (bounded
        loss if the process is killed)."""
        if self._last_flush is None:
            self._last_flush = self._last_log
        elif self._last_log - self._last_flush >= FLUSH_S * 1e9:
            self._last_flush = self._last_log
            try:
                self._w.flush()
            except OSError as e:
                raise RecordError(f"{self.path}: write failed ({e.strerror or e})") from None

    def start(self, log_time: int) -> None:
        """The static scene (world, footprint) at the start of the recording."""
        self.write(self.converter.initial(log_time))

    def record(self, suffix: str, payload: bytes, log_time: int) -> None:
        self.bytes_in += len(payload)
        self.write(self.converter.convert(suffix, payload, log_time))

    def params(self, nested: dict, log_time: int) -> None:
        self.write(self.converter.params(nested, log_time))

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def close(self) -> dict:
        """Finish the file (summary, index, statistics); returns a summary of what was written."""
        if not self._closed:
            self._closed = True
            try:
                self._w.finish()
            finally:
                self._fh.close()
        return {
            "path": str(self.path),
            "messages": self.messages,
            "counts": dict(sorted(self.counts.items())),
            "rejected": dict(self.converter.rejected),
            "bytes": self.path.stat().st_size if self.path.exists() else 0,
        }

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ================================================================== reading back
class RecordingReadError(ValueError):
    """The file is not a readable MCAP file."""


def read_messages(path, topics) -> tuple[dict, list[tuple[str, str, int, bytes]], bool]:
    """``(ttc-assist metadata, [(topic, encoding, log_time, data)], complete)`` of the messages
    on ``topics`` in a recording, in log-time order.

    A finished file is read through its index (``complete`` True).  A file without summary (its
    recorder was killed) is streamed record by record: every complete chunk is recovered, the
    cut one at the end is not (``complete`` False)."""
    from mcap.reader import make_reader

    path, want = Path(path), set(topics)
    if not path.is_file():
        raise RecordingReadError(f"{path}: no such file")
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            meta = next((dict(md.metadata) for md in reader.iter_metadata() if md.name == METADATA_NAME), {})
            rows = [
                (ch.topic, ch.message_encoding, m.log_time, m.data)
                for _s, ch, m in reader.iter_messages(topics=sorted(want), log_time_order=True)
            ]
        return meta, rows, True
    except Exception as e:  # McapError kinds; a cut file gives struct/zstd/EOF errors
        if type(e).__name__ == "InvalidMagic":
            raise RecordingReadError(f"{path}: not a readable MCAP file (no MCAP magic: not an MCAP file)") from None
        error = e
    meta, rows = _stream_messages(path, want)
    if not rows:
        raise RecordingReadError(f"{path}: not a readable MCAP file ({type(error).__name__}: {error})")
    rows.sort(key=lambda r: r[2])
    return meta, rows, False


def _stream_messages(path: Path, want: set) -> tuple[dict, list]:
    """Stream the records of a file without a summary, up to where they end."""
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    chans, meta, rows = {}, {}, []
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Channel):
                    chans[rec.id] = rec
                elif isinstance(rec, Message) and rec.channel_id in chans:
                    ch = chans[rec.channel_id]
                    if ch.topic in want:
                        rows.append((ch.topic, ch.message_encoding, rec.log_time, rec.data))
                elif isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                    meta = dict(rec.metadata)
        except Exception:  # the end of what was written: a cut chunk or record
            pass
    return meta, rows


# ================================================================== real time
def _fmt_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} GB"


def format_summary(summary: dict, duration_s: float) -> str:
    lines = [
        f"ttc-assist record: wrote {summary['path']}: {summary['messages']} messages in {duration_s:.1f} s, "
        f"{_fmt_bytes(summary['bytes'])}"
    ]
    for topic, n in summary["counts"].items():
        lines.append(f"  {topic:<18} {n:>7}")
    if summary.get("rejected"):
        lines.append("  rejected payloads: " + ", ".join(f"{k} {v}" for k, v in summary["rejected"].items()))
    if summary.get("dropped"):
        lines.append(f"  dropped (recorder too slow): {summary['dropped']}")
    return "\n".join(lines)


class _Progress:
    """One refreshed line on a terminal; a plain line every few seconds otherwise."""

    def __init__(self, out, duration_s: float | None):
        self.out, self.duration = out, duration_s
        self.tty = bool(getattr(out, "isatty", lambda: False)())
        self._last = -1e9

    def show(self, elapsed: float, rec: McapRecorder, force: bool = False) -> None:
        period = PROGRESS_PERIOD_S if self.tty else 5.0
        if not force and elapsed - self._last < period:
            return
        self._last = elapsed
        c = rec.counts
        what = (
            f"{rec.messages} msgs (scan {c.get('/scan', 0)}, odom {c.get('/robot/odom', 0)}, "
            f"force {c.get('/assist/force', 0)}, device {c.get('/device/state', 0)})"
        )
        if self.duration:
            frac = min(1.0, elapsed / self.duration)
            bar = "#" * int(24 * frac)
            line = f"[{bar:<24}] {elapsed:5.1f}/{self.duration:.1f} s  {what}"
        else:
            line = f"{elapsed:6.1f} s  {what}  (Ctrl-C stops)"
        if self.tty:
            self.out.write("\r\x1b[K" + line)
        else:
            self.out.write(line + "\n")
        self.out.flush()

    def done(self) -> None:
        if self.tty:
            self.out.write("\n")
            self.out.flush()


def record_live(config, path, *, duration_s: float | None = None, out=sys.stderr, stop=None) -> dict:
    """Record every key under the namespace until ``duration_s`` (None: until SIGINT/SIGTERM or
    ``stop()`` returns True).  Returns the summary (see :meth:`McapRecorder.close`)."""
    from daemon.remote import open_client
    from daemon.viz.params import ParamWatcher

    ns = config.system.namespace
    flag = {"stop": False}
    old = {}
    if stop is None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                old[sig] = signal.signal(sig, lambda *_: flag.update(stop=True))
            except ValueError:  # not the main thread
                pass
    offset = time.time_ns() - time.monotonic_ns()
    rec = McapRecorder(path, config, source="real", stamp_offset_ns=offset)
    bus = watcher = None
    progress = _Progress(out, duration_s)
    t0 = time.monotonic()
    try:
        bus = open_client(config)
        inbox = bus.inbox(f"{ns}/**", size=INBOX_SIZE)
        rec.start(time.time_ns())
        alive = sorted(k.rsplit("/", 1)[-1] for k in bus.liveliness_get(f"{ns}/alive/*", timeout_s=1.0))
        print(
            f"ttc-assist record: recording {ns} into {rec.path}"
            + (f" for {duration_s:g} s" if duration_s else " (Ctrl-C stops)")
            + (f"; nodes up: {', '.join(alive)}" if alive else "; no node is up yet (recording anyway)"),
            file=out,
            flush=True,
        )
        watcher = ParamWatcher(bus, config).start()
        seen_version = 0
        t0 = time.monotonic()
        while True:
            elapsed = time.monotonic() - t0
            if flag["stop"] or (stop is not None and stop()) or (duration_s is not None and elapsed >= duration_s):
                break
            _drain(inbox, ns, rec, offset)
            if watcher.version != seen_version and watcher.latest:
                seen_version = watcher.version
                rec.params(watcher.latest, time.time_ns())
            progress.show(elapsed, rec)
            time.sleep(LIVE_POLL_S)
        _drain(inbox, ns, rec, offset)
        progress.show(time.monotonic() - t0, rec, force=True)
        progress.done()
        dropped = inbox.dropped
    finally:
        if watcher is not None:
            watcher.stop()
        summary = rec.close()
        if bus is not None:
            bus.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    summary["dropped"] = dropped
    summary["duration_s"] = time.monotonic() - t0
    return summary


def _drain(inbox, ns: str, rec: McapRecorder, offset_ns: int) -> None:
    cut = len(ns) + 1
    while (item := inbox.try_recv()) is not None:
        key, payload, arrival = item
        rec.record(key[cut:], payload, arrival + offset_ns)


# ================================================================== virtual time
class VirtualRecording:
    """A :class:`McapRecorder` attached to a :class:`~daemon.virtual.VirtualSystem` (see
    :func:`record_virtual_run`).  ``close()`` after ``system.close()``."""

    def __init__(self, system, path, *, period_s: float = 0.01, metadata: dict | None = None, world=None):
        cfg = system.config
        self.system = system
        self.ns = cfg.system.namespace
        meta = {"seed": system.seed, **(metadata or {})}
        self.recorder = McapRecorder(
            path,
            cfg,
            source="virtual",
            stamp_offset_ns=0,
            metadata=meta,
            world=world if world is not None else _system_world(system),
        )
        self._bus = system.bus()
        self._inbox = self._bus.inbox(f"{self.ns}/**", size=INBOX_SIZE)
        now = system.now_ns
        self.recorder.start(now)
        self.recorder.params(runtime_params_from_config(cfg), now)
        self._handle = system.on_sample(period_s, self._sample)
        self._closed = False
        self.summary: dict | None = None

    def _sample(self, _system) -> None:
        _drain(self._inbox, self.ns, self.recorder, 0)

    def close(self) -> dict:
        if self._closed:
            return self.summary
        self._closed = True
        self._handle.cancel()
        _drain(self._inbox, self.ns, self.recorder, 0)
        self.summary = self.recorder.close()
        self.summary["dropped"] = self._inbox.dropped
        try:
            self._bus.close()
        except Exception:
            pass
        return self.summary

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _system_world(system):
    """The robot's world as loaded (walls and movers; ``robot.world`` is the world now)."""
    robot = getattr(system, "nodes", {}).get("robot")
    return getattr(robot, "world_spec", None)


def record_virtual_run(system, path, *, period_s: float = 0.01, metadata: dict | None = None) -> VirtualRecording:
    """Record a virtual-time run into ``path`` (an ``.mcap``), from now until ``close()``.

    Attach before ``system.run(...)``; call ``close()`` after ``system.close()``.  Writes
    every ``period_s`` of virtual time what arrived on ``{ns}/**``, with virtual log times.
    ``metadata`` (e.g. subject, method) is stored in the file's ``ttc-assist`` metadata."""
    return VirtualRecording(system, path, period_s=period_s, metadata=metadata)
