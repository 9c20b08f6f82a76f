"""Lockstep pairing, sample-rate decisions and the time series built from stamped signals."""

import numpy as np
import pytest

from wmr_control.analysis.series import COLUMNS, PARTS, SeriesBuilder
from wmr_control.graph.sync import LockstepGate, due, due_realtime


def test_gate_pairs_equal_stamps_once_and_replays_repeats():
    gate = LockstepGate()
    assert gate.offer(0, 5, "odom5")[0] == "wait"
    assert gate.offer(1, 0, "carrot0")[0] == "wait"  # an old carrot does not pair
    verdict, a, b = gate.offer(1, 5, "carrot5")
    assert (verdict, a, b) == ("compute", "odom5", "carrot5")
    gate.answered(5, "answer5")
    assert gate.offer(0, 5, "odom5")[0] == "repeat"  # the plant re-sent step 5
    assert gate.answer == "answer5"
    assert gate.offer(0, 10, "odom10")[0] == "wait"
    assert gate.offer(1, 10, "carrot10") == ("compute", "odom10", "carrot10")


def test_due_matches_the_batch_decimation():
    period, step = 20, 5  # outer loop every fourth inner step
    stamps = range(0, 100, step)
    computed, last = [], None
    for s in stamps:
        if due(s, last, period):
            computed.append(s)
            last = s
    assert computed == [0, 20, 40, 60, 80]


def test_due_realtime_tolerates_jitter():
    rng = np.random.default_rng(0)
    stamps = np.arange(0, 1000) * 5_000_000 + rng.integers(-300_000, 300_000, 1000)
    last, count = None, 0
    for s in stamps:
        if due_realtime(int(s), last, 5_000_000):
            last, count = int(s), count + 1
    assert count == 1000  # none doubled or skipped at the input rate
    last, count = None, 0
    for s in stamps:
        if due_realtime(int(s), last, 10_000_000):
            last, count = int(s), count + 1
    assert count == 500  # every other one at half the rate


def test_series_holds_the_latest_sample_at_each_pose_stamp():
    b = SeriesBuilder()
    for k in range(5):
        t = 0.1 * k
        b.add("pose", t, (k, 0.0, 0.0))
        b.add("wheels", t, (k, k, 0.0, 0.0))
        b.add("voltage", t, (10.0 * k, 0.0))  # answers carry their feedback's stamp
        if k % 2 == 0:  # a slower signal
            b.add("carrot", t, (k, 0.0, 0.0, 0.0))
    b.add("errors", 0.0, (0.0, 0.0, 0.0, 0.0))
    b.add("refs", 0.0, (1.0, 2.0))
    b.add("pose", 0.2, (2, 0.0, 0.0))  # a repeated sample
    s = b.series()
    assert list(s) == list(COLUMNS)
    assert s["t"].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert s["x_ref"].tolist() == [0, 0, 2, 2, 4]
    assert s["u_r"].tolist() == [0.0, 10.0, 20.0, 30.0, 40.0]
    assert s["omega_r_ref"].tolist() == [1.0] * 5


def test_series_starts_where_every_signal_has_begun():
    b = SeriesBuilder()
    for part, cols in PARTS.items():
        start = 0.3 if part == "voltage" else 0.0
        for k in range(10):
            if 0.1 * k >= start - 1e-12:
                b.add(part, 0.1 * k, tuple(float(k) for _ in cols))
    assert b.series()["t"][0] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="expected 2 values"):
        b.add("refs", 0.0, (1.0,))
