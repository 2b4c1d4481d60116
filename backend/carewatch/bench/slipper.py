"""A resident wearing the IMU slipper board, walking a set fraction of every 10-minute window.

:func:`slipper_resident` builds the board's frames for ``windows`` windows:
a simulated rest (``none``) for the whole time, into which each window gets
stretches of simulated walking (``pacing`` and ``random``, topped up with the
short walks of ``direct``) until the walking the simulation's truth counts
(samples that are not still) is within :data:`TOLERANCE_S` of the target.

Every stretch is cut out of a walking simulation in the middle of a rest
between two bouts, where the foot is on the floor: scenario episodes start
and end at rest, so the stretches tile without a jump in the foot's motion.
Each simulation is a different part with its own offsets; a stretch's
accelerometer counts are therefore mapped through its own calibration to SI
and back through the resident's board calibration, so one registered
calibration fits the whole recording as well as the wizard's fits a real
board.  The gyroscope's offset is left as each piece drew it: the pipelines
measure it at the rests that open every stretch.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from carewatch.signal.boards import IMU, BoardKind
from carewatch.signal.types import Calibration
from carewatch.sim import simulate
from carewatch.sim.simulation import Simulation

WINDOW_S = 600.0
TOLERANCE_S = 3.0
"""A window's walking is its target ± this (0.5 % of 10 minutes)."""
LEAD_S = 45.0
"""Rest before the first stretch of a window and at least as much after the last: beyond the worker's 30 s
context, so each window's walking is its own."""
PIECE_S = 600.0
"""Length of each walking simulation the stretches are cut from."""
MIN_GAP_S = 2.0
"""A rest shorter than this between two bouts is no place to cut."""
LONG_WALKS = ("pacing", "random")
SHORT_WALKS = "direct"
MAX_TAKES = 200


@dataclass(frozen=True)
class SlipperResident:
    """The frames of one resident's slipper board and what the truth says they walked.

    Attributes
    ----------
    counts : numpy.ndarray
        ``(n, 6)`` int16 counts as the board's radio frames carry them.
    calibration : Calibration
        The board's calibration (as the admin's wizard measured it).
    board : BoardKind
    sampling_hz : float
    still : numpy.ndarray
        The truth per sample: neither walking nor turning.
    walking : tuple of float
        Fraction of each window the truth counts as walking (not still).
    """

    counts: np.ndarray
    calibration: Calibration
    board: BoardKind
    sampling_hz: float
    still: np.ndarray
    walking: tuple[float, ...]


@dataclass
class _Stream:
    """Walking simulations of one scenario, consumed stretch by stretch from rest to rest."""

    scenario: str
    seeds: itertools.count
    sim: Simulation | None = None
    cursor: int = 0
    cuts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """Sample indices in the middle of each rest after a bout."""
    moving: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=int))
    """Walking samples before each index (the truth's not-still samples, cumulated)."""

    def _renew(self) -> None:
        self.sim = simulate(self.scenario, seed=next(self.seeds), duration_s=PIECE_S, mount="foot", board="imu")
        truth, fs = self.sim.truth, self.sim.recording.sampling_hz
        ends = [b["end"] for b in truth.bouts]
        starts = [b["start"] for b in truth.bouts[1:]] + [len(truth.still) / fs]
        cuts = [int(round((e + s) / 2 * fs)) for e, s in zip(ends, starts, strict=True) if s - e >= MIN_GAP_S]
        self.cuts = np.array(cuts, dtype=int)
        self.moving = np.concatenate([[0], np.cumsum(~truth.still)])
        self.cursor = 0

    def take(self, limit_s: float) -> tuple[Simulation, int, int, float] | None:
        """The longest stretch from the cursor to a rest with at most ``limit_s`` of walking, or None."""
        if self.sim is None or not (self.cuts > self.cursor).any():
            self._renew()
        assert self.sim is not None
        ahead = self.cuts[self.cuts > self.cursor]
        walked = (self.moving[ahead] - self.moving[self.cursor]) / self.sim.recording.sampling_hz
        fits = np.flatnonzero(walked <= limit_s)
        if not len(fits):
            return None
        lo, hi = self.cursor, int(ahead[fits[-1]])
        self.cursor = hi
        return self.sim, lo, hi, float(walked[fits[-1]])

    def skip(self) -> None:
        """Pass the next bout (too long for what is left of a window)."""
        ahead = self.cuts[self.cuts > self.cursor]
        if len(ahead):
            self.cursor = int(ahead[0])
        else:
            self.sim = None


def _requantise(counts: np.ndarray, source: Calibration, target: Calibration) -> np.ndarray:
    """Accelerometer counts of one part as the ``target`` part would give them for the same specific force."""
    out = counts.astype(np.float64)
    acc = (out[:, :3] - source.zero_counts) / source.counts_per_mps2
    out[:, :3] = np.rint(target.zero_counts + target.counts_per_mps2 * acc)
    np.clip(out, IMU.counts_min, IMU.counts_max, out=out)
    return out.astype(np.int16)


def slipper_resident(*, walking: float, windows: int, seed: int, window_s: float = WINDOW_S) -> SlipperResident:
    """``windows`` × ``window_s`` of an IMU slipper board walking ``walking`` (a fraction) of every window.

    Raises
    ------
    ValueError
        A target that does not fit between a window's rests.
    """
    target_s = walking * window_s
    if not 0.0 <= target_s <= 0.5 * (window_s - 2 * LEAD_S):
        raise ValueError(f"walking {walking:.0%} of a {window_s:g} s window does not fit between its rests")
    base = simulate("none", seed=seed, duration_s=windows * window_s, mount="foot", board="imu")
    fs = base.recording.sampling_hz
    counts = base.board_counts().copy()
    still = base.truth.still.copy()
    per = int(round(window_s * fs))
    seeds = itertools.count(1_000_000 + 10_000 * seed)
    long_walks = [_Stream(s, seeds) for s in LONG_WALKS]
    short = _Stream(SHORT_WALKS, seeds)
    for w in range(windows):
        pos, end = w * per + int(LEAD_S * fs), (w + 1) * per - int(LEAD_S * fs)
        remaining = target_s
        for _ in range(MAX_TAKES):
            if remaining <= TOLERANCE_S:
                break
            streams = [*long_walks[w % 2 :], *long_walks[: w % 2], short]
            got = next((g for s in streams if (g := s.take(remaining + TOLERANCE_S)) is not None), None)
            if got is None:
                short.skip()
                continue
            sim, lo, hi, walked_s = got
            if pos + hi - lo > end:
                raise ValueError(f"window {w}: the walking does not fit between the window's rests")
            counts[pos : pos + hi - lo] = _requantise(sim.board_counts()[lo:hi], sim.calibration, base.calibration)
            still[pos : pos + hi - lo] = sim.truth.still[lo:hi]
            pos += hi - lo
            remaining -= walked_s
        else:
            raise RuntimeError(f"window {w}: no walk fits the {remaining:.1f} s left")
    fractions = tuple(float((~still[w * per : (w + 1) * per]).mean()) for w in range(windows))
    return SlipperResident(counts, base.calibration, base.board, fs, still, fractions)
