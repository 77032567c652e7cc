"""The assist's tracks on the wire (daemon.messages.AssistDebug.tracks) and in Foxglove
(/assist/tracks in the recording and the live view, daemon/viz/convert.py)."""

from __future__ import annotations

import struct

import msgpack
import numpy as np
import pytest

from daemon import config as config_mod
from daemon.assist.ttc_moving import MovingObstacles
from daemon.messages import AssistDebug, DecodeError
from daemon.viz import convert


def test_tracks_travel_in_assist_debug_and_are_drawn():
    rows = np.array([[2.0, 0.5, -0.5, 0.0, 0.15, 1.0], [3.25, -1.0, 0.0, 0.0, 0.2, 0.0]])
    msg = AssistDebug(seq=1, t=5, arc_omega=[0.0, 0.1, 0.2], arc_ttc=[1.0, 2.0, 3.0], chosen=0, tracks=rows)
    assert np.allclose(AssistDebug.from_bytes(msg.to_bytes()).tracks.reshape(-1, 6), rows)
    bad = msgpack.unpackb(msg.to_bytes())
    bad["tk"] = bad["tk"][:-4]
    with pytest.raises(DecodeError) as err:
        AssistDebug.from_bytes(msgpack.packb(bad))
    assert err.value.field == "tracks"
    conv = convert.Converter(config_mod.load())
    (scene,) = [o for o in conv.convert("assist/debug", msg.to_bytes(), 9) if o.topic == "/assist/tracks"]
    assert b"tracks" in scene.data and b"base_link" in scene.data
    for x in (2.0, 3.25, 2.0 - 0.5 * 3.0):  # both discs and the mover's path end after the 3 s horizon
        assert struct.pack("<d", x) in scene.data
    quiet = AssistDebug(seq=2, t=6, arc_omega=[0.0, 0.1, 0.2], arc_ttc=[1.0, 2.0, 3.0], chosen=0)
    topics = [[o.topic for o in conv.convert("assist/debug", quiet.to_bytes(), 10 + k)] for k in range(2)]
    assert topics[0].count("/assist/tracks") == 1 and "/assist/tracks" not in topics[1]  # cleared once
    assert "/assist/tracks" in convert.channels()


def test_rows_are_what_the_tracker_holds():
    obs = MovingObstacles()
    assert obs.rows().shape == (0, 6)
    pts = np.array([[2.0, -0.1], [1.96, 0.0], [2.0, 0.1]])
    for _ in range(4):
        obs.scene(pts, 0.0, 0.0, 0.025, None)
    rows = obs.rows()
    assert rows.shape == (1, 6) and rows[0, 5] == 0.0  # standing: tracked, not a mover
    assert np.allclose(rows[0, :2], obs.tracks.state[0, :2]) and rows[0, 4] == obs.tracks.radius[0]
