"""Unwrapping 16-bit radio sequence numbers and time-stamping frames on the gateway clock.

The stored sequence number ``seq`` of a frame is a 64-bit integer congruent
to the radio's 16-bit ``seq16``.  The first frame a gateway hears from a
board gets the value nearest to ``arrival * fs`` (so independent gateways
agree without talking to each other); later frames add the signed 16-bit
difference to their predecessor, which handles wrap-around, repeats (0) and
stragglers (negative).  After a silence longer than :data:`RESYNC_SILENCE_S`
the value nearest to the time-predicted one is chosen; after a reboot (new
``boot`` byte) the value is moved past everything stored before.

Sample times follow ``t(seq) = offset + seq / fs``.  ``offset`` tracks the
lower envelope of ``arrival - seq / fs`` (a frame cannot arrive before it
was sampled): it drops at once when frames come early and rises at most
``slew`` seconds per second, so arrival jitter does not bend the timeline.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from carewatch.ingest.radio import SEQ_MODULUS

RESYNC_SILENCE_S = 120.0
DEFAULT_SLEW = 1e-3


@dataclass
class BoardClock:
    boot: int
    last16: int
    last_seq: int
    max_seq: int
    offset: float
    last_arrival: float


def _nearest_congruent(target: float, seq16: int) -> int:
    base = int(np.floor(target)) - (SEQ_MODULUS // 2)
    return base + ((seq16 - base) % SEQ_MODULUS)


class SequenceTracker:
    """Per-board sequence unwrapping and clock anchoring at sampling rate ``fs``."""

    def __init__(self, fs: float = 162.0, slew: float = DEFAULT_SLEW) -> None:
        self.fs = fs
        self.slew = slew
        self.clocks: dict[int, BoardClock] = {}

    def state(self) -> dict:
        """JSON-ready state: per board ``[boot, last16, last_seq, max_seq, offset, last_arrival]``."""
        return {
            str(k): [c.boot, c.last16, c.last_seq, c.max_seq, c.offset, c.last_arrival] for k, c in self.clocks.items()
        }

    def load_state(self, state: dict) -> None:
        self.clocks = {int(k): BoardClock(*v) for k, v in state.items()}

    def assign_many(self, radio_id: np.ndarray, boot: np.ndarray, seq16: np.ndarray, arrival: np.ndarray) -> np.ndarray:
        """64-bit sequence numbers for frames of many boards in link order (same result as per-board :meth:`assign`).

        Boards that simply continue (known clock, same boot, no long
        silence) are computed together with grouped cumulative sums; the
        others go through :meth:`assign` one by one.
        """
        order = np.argsort(radio_id, kind="stable")
        rid, b, s, t = radio_id[order], boot[order], seq16[order].astype(np.int64), arrival[order]
        starts = np.flatnonzero(np.concatenate([[True], rid[1:] != rid[:-1]]))
        ends = np.append(starts[1:], len(rid))
        ids = rid[starts].tolist()
        clocks = [self.clocks.get(int(r)) for r in ids]
        known = np.array([c is not None for c in clocks])
        state = np.array(
            [[c.boot, c.last16, c.last_seq, c.max_seq] if c else [0, 0, 0, 0] for c in clocks], dtype=np.int64
        ).reshape(-1, 4)
        times = np.array([[c.offset, c.last_arrival] if c else [0.0, 0.0] for c in clocks]).reshape(-1, 2)
        lengths = ends - starts
        same_boot = np.logical_and.reduceat(b.astype(np.int64) == np.repeat(state[:, 0], lengths), starts)
        fast = known & same_boot & (t[starts] - times[:, 1] <= RESYNC_SILENCE_S)
        out = np.empty(len(rid), dtype=np.int64)
        for g in np.flatnonzero(~fast):
            a, e = starts[g], ends[g]
            out[a:e] = self.assign(int(ids[g]), b[a:e], s[a:e], t[a:e])
        if fast.any():
            sel = np.repeat(fast, lengths)
            prev = np.concatenate([[0], s[:-1]])
            prev[starts] = state[:, 1]
            steps = _signed(s - prev)
            csum = np.cumsum(steps)
            base = np.repeat(state[:, 2] - (csum[starts] - steps[starts]), lengths)
            seq = base + csum
            out[sel] = seq[sel]
            low = np.minimum.reduceat(t - seq / self.fs, starts)
            first_t = t[starts]
            rise = np.minimum(low - times[:, 0], self.slew * np.maximum(first_t - times[:, 1], 0.0))
            offset = np.where(low < times[:, 0], low, times[:, 0] + rise)
            top = np.maximum(np.maximum.reduceat(seq, starts), state[:, 3])
            for k in np.flatnonzero(fast).tolist():
                last = ends[k] - 1
                self.clocks[int(ids[k])] = BoardClock(
                    int(state[k, 0]), int(s[last]), int(seq[last]), int(top[k]), float(offset[k]), float(t[last])
                )
        result = np.empty_like(out)
        result[order] = out
        return result

    def assign(self, radio_id: int, boot: np.ndarray, seq16: np.ndarray, arrival: np.ndarray) -> np.ndarray:
        """64-bit sequence numbers for one board's frames, in link order."""
        out = np.empty(len(seq16), dtype=np.int64)
        change = np.flatnonzero(np.diff(boot.astype(np.int64))) + 1
        bounds = [0, *change.tolist(), len(seq16)]
        for a, b in itertools.pairwise(bounds):
            out[a:b] = self._segment(radio_id, int(boot[a]), seq16[a:b], arrival[a:b])
        return out

    def _segment(self, radio_id: int, boot: int, seq16: np.ndarray, arrival: np.ndarray) -> np.ndarray:
        clock = self.clocks.get(radio_id)
        s = seq16.astype(np.int64)
        first_t = float(arrival[0])
        if clock is None:
            first = _nearest_congruent(first_t * self.fs, int(s[0]))
        elif clock.boot != boot:
            first = _nearest_congruent(first_t * self.fs, int(s[0]))
            if first <= clock.max_seq:
                first += SEQ_MODULUS * ((clock.max_seq - first) // SEQ_MODULUS + 1)
        elif first_t - clock.last_arrival > RESYNC_SILENCE_S:
            first = _nearest_congruent((first_t - clock.offset) * self.fs, int(s[0]))
        else:
            first = clock.last_seq + _signed(int(s[0]) - clock.last16)
        steps = _signed(np.diff(s))
        seq = first + np.concatenate([[0], np.cumsum(steps)])
        offsets = float(np.min(arrival - seq / self.fs))
        if clock is None or clock.boot != boot or offsets < clock.offset:
            offset = offsets
        else:
            offset = clock.offset + min(offsets - clock.offset, self.slew * max(first_t - clock.last_arrival, 0.0))
        self.clocks[radio_id] = BoardClock(
            boot=boot,
            last16=int(s[-1]),
            last_seq=int(seq[-1]),
            max_seq=max(int(seq.max()), clock.max_seq if clock else int(seq.max())),
            offset=offset,
            last_arrival=float(arrival[-1]),
        )
        return seq

    def time_of(self, radio_id: int, seq: int) -> float:
        """Gateway-clock time (epoch s) at which frame ``seq`` was sampled."""
        return self.clocks[radio_id].offset + seq / self.fs


def _signed(delta):
    """16-bit difference mapped to -32768..32767."""
    return (np.asarray(delta) + SEQ_MODULUS // 2) % SEQ_MODULUS - SEQ_MODULUS // 2
