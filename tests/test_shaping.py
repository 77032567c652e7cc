"""Latency injection rule (daemon.runtime.shaping) and the real-time delay line."""

import time

import numpy as np
import pytest

from daemon.runtime.delayline import DelayLine, ShapedPublisher
from daemon.runtime.shaping import LinkLatency, LinkShaper
from system import wait_for

MS = 1_000_000


def shaper(**kw):
    return LinkShaper(LinkLatency(**kw), np.random.default_rng(0))


def test_no_injection_delivers_at_send_time():
    s = shaper()
    assert [s.schedule(t) for t in (0, 5, 10)] == [0, 5, 10]
    assert not LinkLatency().active


@pytest.mark.parametrize("delay_ms", [1.0, 25.0, 80.0])
def test_fixed_delay(delay_ms):
    s = shaper(delay_ms=delay_ms)
    assert s.schedule(10 * MS) == 10 * MS + int(delay_ms * MS)


def test_jitter_is_uniform_within_bounds_and_keeps_order():
    s = shaper(delay_ms=10.0, jitter_ms=20.0)
    sends = np.arange(2000) * MS  # 1 kHz: jitter larger than the period
    got = np.array([s.schedule(int(t)) for t in sends])
    extra = (got - sends) / MS - 10.0
    assert extra.min() >= 0.0 and extra.max() <= 20.0 + 1e-6
    assert np.all(np.diff(got) >= 0)  # order preserved
    raw = shaper(delay_ms=10.0, jitter_ms=20.0, reorder=True)
    got_raw = np.array([raw.schedule(int(t)) for t in sends])
    delay = (got_raw - sends) / MS - 10.0
    assert abs(delay.mean() - 10.0) < 1.0 and abs(delay.std() - 20.0 / np.sqrt(12)) < 0.5  # uniform [0, 20]
    assert np.any(np.diff(got_raw) < 0)  # reordering happens when asked for


def test_loss_probability():
    s = shaper(loss=0.3)
    got = [s.schedule(t * MS) for t in range(10000)]
    frac = sum(g is None for g in got) / len(got)
    assert 0.27 < frac < 0.33 and s.dropped == sum(g is None for g in got)
    assert all(g is None for g in (shaper(loss=1.0).schedule(t) for t in range(100)))


def test_burst_outages_drop_everything_inside_the_window():
    s = shaper(outage_every_s=1.0, outage_s=0.2)
    t = np.arange(3000) * MS  # 3 s at 1 kHz
    got = [s.schedule(int(x)) for x in t]
    lost = np.array([g is None for g in got])
    assert np.array_equal(lost, (t % 1_000_000_000) < 200 * MS)


def test_same_seed_same_schedule():
    a = [shaper(jitter_ms=5.0, loss=0.2).schedule(t * MS) for t in range(200)]
    b = [shaper(jitter_ms=5.0, loss=0.2).schedule(t * MS) for t in range(200)]
    assert a == b


class Sink:
    def __init__(self):
        self.got = []

    def put(self, payload):
        self.got.append((time.monotonic_ns(), payload))


def test_delay_line_puts_at_the_delivery_time_in_order():
    line = DelayLine()
    sink = Sink()
    pub = ShapedPublisher(sink, shaper(delay_ms=30.0), line)
    sent = []
    for k in range(5):
        sent.append(time.monotonic_ns())
        pub.put(bytes([k]))
    wait_for(lambda: len(sink.got) == 5, timeout_s=5.0, interval_s=0.005, what="five delayed puts")
    line.close()
    assert [p for _, p in sink.got] == [bytes([k]) for k in range(5)]
    assert all(t_got - t_sent >= 30 * MS for (t_got, _), t_sent in zip(sink.got, sent))


def test_inactive_shaper_puts_synchronously():
    line = DelayLine()
    sink = Sink()
    ShapedPublisher(sink, shaper(), line).put(b"x")
    assert [p for _, p in sink.got] == [b"x"]
    line.close()
