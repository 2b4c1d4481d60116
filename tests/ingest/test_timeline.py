"""The stored timeline of :class:`SequenceTracker`: strictly increasing in ``seq`` per board, within
its bound of the true sample time, at each board's own rate (docs/protocol.md section 2)."""

from __future__ import annotations

import itertools
import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from carewatch.ingest.timeline import DEFAULT_MAX_LAG_S, DEFAULT_SPREAD, SequenceTracker

T0 = 1_800_000_000.0
SEQ16 = 65536
EPS = 1e-4  # of a sample interval: epoch seconds in float64 resolve 0.24 µs


def stamp_batch(tracker, stored, rid, boot, seq16, arrival, fs_hz=None):
    """Number one read batch and stamp its blocks as the gateway does; ``stored`` keeps, per board,
    the first stored time of each sequence number (the store drops repeats)."""
    seq = tracker.assign_many(rid, boot, seq16, arrival, fs_hz)
    order = np.lexsort((seq, rid))
    r, s = rid[order], seq[order]
    keep = np.concatenate([[True], (r[1:] != r[:-1]) | (s[1:] != s[:-1])])
    r, s = r[keep], s[keep]
    cuts = np.flatnonzero(np.concatenate([[True], (r[1:] != r[:-1]) | (s[1:] != s[:-1] + 1), [True]]))
    for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
        board = int(r[a])
        t0 = tracker.stamp(board, int(s[a]), b - a)
        fs = tracker.clocks[board].fs
        times = stored.setdefault(board, {})
        for i, q in enumerate(s[a:b].tolist()):
            times.setdefault(q, t0 + i / fs)
    return seq


def stored_arrays(stored, board):
    seq = np.array(sorted(stored[board]))
    return seq, np.array([stored[board][q] for q in seq.tolist()])


def one_board(seq16, arrival, radio_id=7):
    n = len(seq16)
    return np.full(n, radio_id, np.uint32), np.zeros(n, np.uint8), np.asarray(seq16) % SEQ16, np.asarray(arrival)


def test_offset_drop_is_spread_not_a_step_back():
    """The first second of frames comes 300 ms late, the rest 2 ms: the tracked offset drops by
    almost 300 ms at once.  The stored frames after it must not step back (they did: the gateway
    stamped the next block with the new offset, the previous one had used the old)."""
    fs = 162.0
    tracker, stored = SequenceTracker(fs), {}
    n = int(60 * fs)
    sampled = T0 + np.arange(n) / fs
    arrival = sampled + np.where(np.arange(n) < fs, 0.3, 0.002)
    for a in range(0, n, int(fs)):  # one batch per second, one block each
        stamp_batch(tracker, stored, *one_board(np.arange(a, a + int(fs)), arrival[a : a + int(fs)]))
    _, t = stored_arrays(stored, 7)
    step = np.diff(t) * fs
    assert step.min() >= 1 - DEFAULT_SPREAD - EPS and step.max() <= 1 + EPS
    # the drop is followed at spread / fs per block: 1 s of stamps moves 0.31 ms towards it
    err = t - sampled
    assert err.max() <= 0.3 + 1e-9 and err[-1] == err.min() > 0.3 - 60 * DEFAULT_SPREAD / fs - 1e-6
    assert np.all(np.diff(err[:: int(fs)]) <= 0)


def test_lost_frames_absorb_a_drop_and_a_clock_step_jumps():
    fs = 162.0
    tracker, stored = SequenceTracker(fs), {}
    stamp_batch(tracker, stored, *one_board(np.arange(100), T0 + np.arange(100) / fs + 0.2))
    # 50 frames lost, the next come 100 ms earlier than predicted: the gap gives up its 50 / fs
    stamp_batch(tracker, stored, *one_board(np.arange(150, 250), T0 + np.arange(150, 250) / fs + 0.1))
    _, t = stored_arrays(stored, 7)
    assert np.all(np.diff(t) > 0)
    gap = t[100] - t[99]
    assert abs(gap - (51 / fs - 0.1)) < 1e-6 and tracker.clocks[7].stamp_offset == tracker.clocks[7].offset
    # the gateway's clock is set back by an hour: beyond max_lag_s the stored timeline follows at once
    stamp_batch(tracker, stored, *one_board(np.arange(250, 300), T0 + np.arange(250, 300) / fs - 3600))
    _, t = stored_arrays(stored, 7)
    assert t[-1] - (T0 + 299 / fs - 3600) < DEFAULT_MAX_LAG_S


def test_two_boards_at_their_own_rates():
    """A 104 Hz IMU board and a 162 Hz pair interleaved on one link: each is numbered and timed at its own rate."""
    tracker, stored = SequenceTracker(162.0), {}
    rng = np.random.default_rng(3)
    frames = []
    for board, fs in ((1, 162.0), (2, 104.0)):
        n = int(30 * fs)
        k = np.flatnonzero(rng.random(n) > 0.02)  # 2 % lost
        frames += [(T0 + i / fs, board, i, fs) for i in k.tolist()]
    frames.sort()
    t_s, board, idx, rate = (np.array(v) for v in zip(*frames))
    arrival = np.ceil(t_s / 0.02) * 0.02 + rng.uniform(0.001, 0.03, len(t_s))  # 20 ms reads
    arrival = np.maximum.accumulate(arrival)
    for a in range(0, len(t_s), 300):
        sl = slice(a, a + 300)
        stamp_batch(
            tracker, stored, board[sl].astype(np.uint32), np.zeros(len(t_s[sl]), np.uint8), idx[sl] % SEQ16,
            arrival[sl], rate[sl],
        )  # fmt: skip
    for b, fs in ((1, 162.0), (2, 104.0)):
        assert tracker.clocks[b].fs == fs
        seq, t = stored_arrays(stored, b)
        mine = board == b
        assert np.array_equal(seq - seq[0], idx[mine] - idx[mine][0])
        assert abs(seq[0] / fs - arrival[mine][0]) < SEQ16 / fs / 2  # first number ~ arrival * own rate
        sampled = T0 + (seq - seq[0] + idx[mine][0]) / fs
        assert np.all(np.diff(t) > 0) and np.all((t - sampled >= 0) & (t - sampled < 0.05))
        assert np.allclose(np.diff(t)[np.diff(seq) == 1] * fs, 1, atol=DEFAULT_SPREAD + EPS)
        assert tracker.time_of(b, int(seq[-1])) - sampled[-1] < 0.05  # the tracked timeline at its rate
    # without fs_hz a board keeps its rate
    more = tracker.assign_many(np.array([2], np.uint32), np.zeros(1, np.uint8), np.array([(idx[-1] + 5) % SEQ16]),
                               arrival[-1:] + 0.1)  # fmt: skip
    assert tracker.clocks[2].fs == 104.0 and more[0] > 0


def test_old_checkpoint_state_loads_and_continues_its_timeline():
    """A checkpoint written before per-board rates: six fields per board, stamped at ``offset + seq / fs``."""
    old = {"7": [0, 99, 291_600_000_099, 291_600_000_099, T0 - 1_800_000_000.0 + 0.01, T0 + 0.62]}
    tracker = SequenceTracker(162.0)
    tracker.load_state(json.loads(json.dumps(old)))
    c = tracker.clocks[7]
    assert (c.fs, c.stamp_seq, c.stamp_offset) == (162.0, 291_600_000_099, c.offset)
    before = c.stamp_offset + 291_600_000_099 / 162.0
    stored = {}
    stamp_batch(tracker, stored, *one_board(np.arange(100, 200), T0 + 0.62 + np.arange(1, 101) / 162.0 - 0.2))
    seq, t = stored_arrays(stored, 7)
    assert seq[0] == 291_600_000_100 and t[0] - before >= (1 - DEFAULT_SPREAD) / 162.0
    again = SequenceTracker()
    again.load_state(json.loads(json.dumps(tracker.state())))
    assert again.state() == tracker.state()


def board_stream(rng, *, fs, drift, n, loss, dup, start16, boots, stall):
    """Link-order frames of one board: seq16, boot, arrival and true sample time (all from ``rng``)."""
    i = np.arange(n)
    is_boot = np.zeros(n, bool)
    is_boot[rng.integers(1, n, boots)] = True  # power-up: the counter starts again after a pause
    boot = np.cumsum(is_boot)
    first = np.maximum.accumulate(np.where(is_boot, i, 0))
    seq16 = np.where(boot == 0, i + start16, i - first) % SEQ16
    tau = T0 + i / (fs * (1 + drift)) + np.cumsum(is_boot * rng.uniform(0.5, 5.0, n))
    sent = rng.random(n) >= loss
    seq16, boot, tau = seq16[sent], boot[sent], tau[sent]
    read = np.ceil((tau - T0) / 0.02) * 0.02 + T0 + 1e-4  # 20 ms reads of what has been sampled
    latency = rng.uniform(0.001, 0.03, len(read)) + (rng.random(len(read)) < stall) * rng.uniform(0, 0.9, len(read))
    arrival = np.maximum.accumulate(read + latency)  # a stalled read holds back the ones after it (a burst)
    idx = np.arange(len(tau))
    if dup:  # some frames repeated a little later
        again = np.flatnonzero(rng.random(len(tau)) < dup)
        at = np.minimum(again + rng.integers(1, 30, len(again)), len(tau) - 1)
        # a repeat is a retry within one power-up: a board that rebooted has no earlier frames left to send
        same_boot = boot[again] == boot[at]
        again, at = again[same_boot], at[same_boot]
        order = np.argsort(np.concatenate([idx, at]), kind="stable")
        idx = np.concatenate([idx, again])[order]
        arrival = np.maximum.accumulate(np.concatenate([arrival, arrival[at]])[order])
    return seq16[idx], boot[idx].astype(np.uint8), arrival if dup else arrival[idx], tau[idx]


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    drift_ppm=st.floats(-100, 100),
    loss=st.sampled_from([0.0, 0.02, 0.2]),
    dup=st.sampled_from([0.0, 0.01]),
    start16=st.integers(0, SEQ16 - 1),
    boots=st.integers(0, 2),
    stall=st.sampled_from([0.0, 0.01, 0.05]),
    restarts=st.integers(0, 3),
    fs=st.sampled_from([162.0, 104.0]),
)
def test_stored_time_strictly_increases_and_stays_within_bound(
    seed, drift_ppm, loss, dup, start16, boots, stall, restarts, fs
):
    """Jitter, stalls with the burst after them, loss, repeats, wrap-around, boots and gateway restarts
    from the checkpoint state: per board the stored time rises strictly with ``seq``, consecutive frames
    are within ``spread`` of ``1 / fs`` apart, and every stored time lies between the true sample
    instant and its arrival plus ``max_lag_s``."""
    rng = np.random.default_rng(seed)
    s16, boot, arrival, tau = board_stream(
        rng, fs=fs, drift=drift_ppm * 1e-6, n=int(60 * fs), loss=loss, dup=dup, start16=start16, boots=boots,
        stall=stall,
    )  # fmt: skip
    tracker, stored = SequenceTracker(fs), {}
    truth, first_arrival = {}, {}
    cuts = np.searchsorted(arrival, np.cumsum(rng.uniform(0.1, 2.0, 200)) + arrival[0])
    restart_at = set(rng.choice(len(cuts), restarts).tolist())
    for k, (a, b) in enumerate(itertools.pairwise([0, *np.unique(cuts).tolist(), len(s16)])):
        if a == b:
            continue
        if k in restart_at:  # the gateway restarts from its checkpoint
            state = json.loads(json.dumps(tracker.state()))
            tracker = SequenceTracker(fs)
            tracker.load_state(state)
        rid = np.full(b - a, 9, np.uint32)
        seq = stamp_batch(tracker, stored, rid, boot[a:b], s16[a:b], arrival[a:b])
        for q, t, arr in zip(seq.tolist(), tau[a:b].tolist(), arrival[a:b].tolist()):
            truth.setdefault(q, t)
            first_arrival.setdefault(q, arr)
    seq, t = stored_arrays(stored, 9)
    true_t = np.array([truth[q] for q in seq.tolist()])
    arr = np.array([first_arrival[q] for q in seq.tolist()])
    step = np.diff(t)
    assert np.all(step > 0), f"stored time steps back {int((step <= 0).sum())} times, by {-step.min():.4f} s"
    contiguous = np.diff(seq) == 1
    assert np.all(np.abs(step[contiguous] * fs - 1) <= DEFAULT_SPREAD + EPS)
    assert np.all(t <= arr + DEFAULT_MAX_LAG_S)
    assert np.all(t >= true_t - 1e-3), f"stored {np.min(t - true_t):.4f} s before sampling"
