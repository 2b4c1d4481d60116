"""Does the signal look like the mount the board is said to be worn at?

Two physical signatures of a walking foot, measured over *active* time (1 s
windows whose force spreads by more than ``activity_threshold_mps2``):

* its force swings hard: heel strike, push-off and swing give a 1 s rms
  spread of 5–17 m/s² in ordinary walking, where a trunk moves by 2–4 m/s²;
* it rests on the floor for 0.1–0.4 s of every stride: 0.1 s windows steady
  within ``stance_spread_mps2`` and near 1 g.  Slow shuffling feet swing
  gently (spread under 2 m/s²) but rest in 14–35 % of their active time.

Measured on real recordings (``docs/pipeline.md``, "Mount plausibility"):
lower backs (46 walks) spread 1.9–3.7 m/s² and are stance-like under 4 % of
their active time; walking feet spread 4.0–16 m/s²; slow, shuffling foot
trials spread only 1.7–3.6 m/s² but rest 10–21 % of it.  The project's
simulated trunk (smooth step oscillations) reaches 7.5 %.
The rules below only flag what no real board of the stated
mount did: a "body" board spreading over ``body_max_spread_mps2``, a "foot"
board spreading under ``foot_max_spread_mps2`` *and* resting less than
``foot_min_stance_fraction``.  A contradiction is reported, never acted on
(the admin decides which mount is right).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from carewatch.signal.algorithm import Algorithm
from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.signal.windows import moving_mean


@dataclass(frozen=True)
class MountEvidence:
    """Active time and its stance-like part, s; sums over blocks with :meth:`plus`."""

    active_s: float = 0.0
    stance_like_s: float = 0.0
    spread_s: float = 0.0
    """Integral of the 1 s force spread over the active time, (m/s²)·s."""

    @property
    def stance_like_fraction(self) -> float:
        """Share of the active time that is stance-like, 0..1 (0 without activity)."""
        return self.stance_like_s / self.active_s if self.active_s > 0 else 0.0

    @property
    def mean_spread_mps2(self) -> float:
        """Mean 1 s force spread while active, m/s² (0 without activity)."""
        return self.spread_s / self.active_s if self.active_s > 0 else 0.0

    def plus(self, other: MountEvidence) -> MountEvidence:
        return MountEvidence(
            self.active_s + other.active_s, self.stance_like_s + other.stance_like_s, self.spread_s + other.spread_s
        )


class MountCheck(Algorithm):
    """Measure stance-like stillness during activity, and judge it against the stated mount.

    Parameters
    ----------
    activity_window_s : float
        Window of the activity test, s (one or two strides).
    activity_threshold_mps2 : float
        A window is active when the rms deviation of its force from the window mean exceeds this, m/s².
    stance_window_s : float
        Window of the stance test, s (shorter than a foot's stance).
    stance_spread_mps2 : float
        A stance-like window's rms deviation is below this, m/s² (a few times a MEMS part's noise).
    gravity_tolerance_mps2 : float
        ... and its mean force is this close to 1 g, m/s².
    min_active_s : float
        Less active time than this gives no verdict, s.
    foot_max_spread_mps2, foot_min_stance_fraction : float
        A foot board whose mean active spread is below the first *and* whose stance-like share of activity
        is below the second does not look like a foot.
    body_max_spread_mps2 : float
        A body board whose mean active spread is above this looks like a foot, m/s².
    """

    def __init__(
        self,
        *,
        activity_window_s: float = 1.0,
        activity_threshold_mps2: float = 1.0,
        stance_window_s: float = 0.15,
        stance_spread_mps2: float = 0.2,
        gravity_tolerance_mps2: float = 1.0,
        min_active_s: float = 15.0,
        foot_max_spread_mps2: float = 3.9,
        foot_min_stance_fraction: float = 0.09,
        body_max_spread_mps2: float = 5.0,
    ) -> None:
        self.activity_window_s = activity_window_s
        self.activity_threshold_mps2 = activity_threshold_mps2
        self.stance_window_s = stance_window_s
        self.stance_spread_mps2 = stance_spread_mps2
        self.gravity_tolerance_mps2 = gravity_tolerance_mps2
        self.min_active_s = min_active_s
        self.foot_max_spread_mps2 = foot_max_spread_mps2
        self.foot_min_stance_fraction = foot_min_stance_fraction
        self.body_max_spread_mps2 = body_max_spread_mps2

    def measure(self, acc_mps2: np.ndarray, fs: float, stance: np.ndarray | None = None) -> MountEvidence:
        """The evidence of one stretch of specific force ``(n, 3)`` in m/s², sampled at ``fs`` Hz.

        ``stance`` (n,), where given, is a stance detector's verdict and replaces the stance-like test.
        """
        acc = np.asarray(acc_mps2, dtype=np.float64)
        n = len(acc)
        long_n = max(3, int(round(self.activity_window_s * fs)))
        short_n = max(3, int(round(self.stance_window_s * fs)))
        if n < long_n:
            return MountEvidence()
        spread = _spread(acc, long_n)
        active = spread > self.activity_threshold_mps2
        steady = _spread(acc, short_n) < self.stance_spread_mps2
        near_g = np.abs(np.linalg.norm(moving_mean(acc, short_n), axis=1) - STANDARD_GRAVITY_MPS2)
        # A stance inside a stride lies in an active window (the swings on either side), and is steady itself.
        stance_like = (steady & (near_g < self.gravity_tolerance_mps2) if stance is None else stance) & active
        return MountEvidence(float(active.sum()) / fs, float(stance_like.sum()) / fs, float(spread[active].sum()) / fs)

    def warning(self, evidence: MountEvidence, mount: str) -> str | None:
        """Why ``evidence`` contradicts ``mount`` (``foot`` or ``body``), in plain words; None when it does not."""
        if evidence.active_s < self.min_active_s:
            return None
        share, spread = evidence.stance_like_fraction, evidence.mean_spread_mps2
        if mount == "foot" and spread < self.foot_max_spread_mps2 and share < self.foot_min_stance_fraction:
            return (
                f"mount looks wrong: the board is calibrated as worn in a slipper, but in {evidence.active_s:.0f} s of "
                f"activity its force swung by {spread:.1f} m/s² (a walking foot: over {self.foot_max_spread_mps2:g}) "
                f"and it rested on the floor {100 * share:.0f} % of the time (a foot: over "
                f"{100 * self.foot_min_stance_fraction:.0f} %); it looks like a board worn in clothing — check the "
                "calibration's mount"
            )
        if mount == "body" and spread > self.body_max_spread_mps2:
            return (
                f"mount looks wrong: the board is calibrated as worn in clothing, but in {evidence.active_s:.0f} s of "
                f"activity its force swung by {spread:.1f} m/s², as a foot's does (a trunk: under "
                f"{self.body_max_spread_mps2:g}); it looks like a slipper board — check the calibration's mount"
            )
        return None


def _spread(acc: np.ndarray, window: int) -> np.ndarray:
    """Centred rms deviation of the force vector from its window mean, m/s²."""
    mean = moving_mean(acc, window)
    square = moving_mean(acc * acc, window)
    return np.sqrt(np.maximum(square - mean * mean, 0.0).sum(axis=1))
