"""Smooth motion primitives with analytic first and second derivatives.

A :class:`Channel` is one scalar motion quantity (speed, yaw, height, tilt)
written as a sum of primitives placed in time.  Every primitive is zero
before its start, moves smoothly over its support and holds its final change
``delta`` afterwards, so a channel is its accumulated level plus the active
primitives.  Two shapes exist:

* ``"step"``: rest-to-rest change ``delta * P(tau)`` with
  ``P(tau) = tau - sin(2 pi tau) / (2 pi)``; the rate is a raised cosine and
  the second derivative is continuous (C2).
* ``"impact"``: a raised-cosine acceleration bump of duration ``t1_s``
  followed by an opposite bump of duration ``t2_s`` with equal impulse, so the
  rate returns to zero; a short, strong second bump is an impact (falls) or a
  landing on a chair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def _step(u_s: np.ndarray, duration_s: float, delta: float) -> tuple[np.ndarray, ...]:
    tau = u_s / duration_s
    arg = TWO_PI * tau
    value = delta * (tau - np.sin(arg) / TWO_PI)
    rate = delta / duration_s * (1.0 - np.cos(arg))
    accel = delta / duration_s**2 * TWO_PI * np.sin(arg)
    return value, rate, accel


def _bump_half(u_s: np.ndarray, duration_s: float, peak: float) -> tuple[np.ndarray, ...]:
    """Rest start, acceleration ``peak * (1 - cos(2 pi tau)) / 2``."""
    tau = u_s / duration_s
    arg = TWO_PI * tau
    accel = peak * 0.5 * (1.0 - np.cos(arg))
    rate = peak * duration_s * (tau / 2.0 - np.sin(arg) / (4.0 * np.pi))
    value = peak * duration_s**2 * (tau**2 / 4.0 + (np.cos(arg) - 1.0) / (8.0 * np.pi**2))
    return value, rate, accel


def impact_peaks(t1_s: float, t2_s: float, delta: float) -> tuple[float, float]:
    """Peak accelerations (first bump, second bump) of an impact primitive.

    Parameters
    ----------
    t1_s, t2_s : float
        Durations of the two bumps in s.
    delta : float
        Total change of the value (e.g. a height change in m).

    Returns
    -------
    tuple of float
        Signed peaks in value units per s²; the second has the opposite sign.
    """
    first = 4.0 * delta / (t1_s * (t1_s + t2_s))
    return first, -first * t1_s / t2_s


def _impact(u_s: np.ndarray, t1_s: float, t2_s: float, delta: float) -> tuple[np.ndarray, ...]:
    first, second = impact_peaks(t1_s, t2_s, delta)
    value, rate, accel = _bump_half(np.minimum(u_s, t1_s), t1_s, first)
    late = u_s > t1_s
    v0, r0 = first * t1_s**2 / 4.0, first * t1_s / 2.0
    lv, lr, la = _bump_half(u_s[late] - t1_s, t2_s, second)
    value[late] = v0 + r0 * (u_s[late] - t1_s) + lv
    rate[late] = r0 + lr
    accel[late] = la
    return value, rate, accel


@dataclass(frozen=True)
class Primitive:
    """One smooth change of a channel: starts at ``start_s``, total ``delta``."""

    start_s: float
    t1_s: float
    delta: float
    t2_s: float = 0.0
    kind: str = "step"

    @property
    def end_s(self) -> float:
        return self.start_s + self.t1_s + self.t2_s

    def evaluate(self, u_s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Value, rate and acceleration at local times ``u_s`` in the support."""
        if self.kind == "step":
            return _step(u_s, self.t1_s, self.delta)
        return _impact(u_s, self.t1_s, self.t2_s, self.delta)


class Channel:
    """A scalar motion quantity as a sum of :class:`Primitive` changes."""

    def __init__(self) -> None:
        self.primitives: list[Primitive] = []
        self._cache: tuple[np.ndarray, ...] | None = None

    def add(self, primitive: Primitive) -> None:
        self.primitives.append(primitive)
        self._cache = None

    def truncate(self, count: int) -> None:
        """Drop all primitives added after the first ``count``."""
        del self.primitives[count:]
        self._cache = None

    def _arrays(self) -> tuple[np.ndarray, ...]:
        if self._cache is None:
            starts = np.array([p.start_s for p in self.primitives], dtype=float)
            ends = np.array([p.end_s for p in self.primitives], dtype=float)
            deltas = np.array([p.delta for p in self.primitives], dtype=float)
            order = np.argsort(ends, kind="stable")
            levels = np.concatenate([[0.0], np.cumsum(deltas[order])])
            self._cache = (starts, ends, ends[order], levels)
        return self._cache

    def evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second time derivative at sorted times ``t_s``.

        Parameters
        ----------
        t_s : numpy.ndarray
            Ascending times in s.

        Returns
        -------
        tuple of numpy.ndarray
            Value (channel units), rate (units/s) and acceleration (units/s²).
        """
        value = np.zeros(len(t_s))
        rate = np.zeros(len(t_s))
        accel = np.zeros(len(t_s))
        if not self.primitives or len(t_s) == 0:
            return value, rate, accel
        starts, ends, sorted_ends, levels = self._arrays()
        value += levels[np.searchsorted(sorted_ends, t_s, side="right")]
        active = np.flatnonzero((starts <= t_s[-1]) & (ends > t_s[0]))
        for k in active:
            primitive = self.primitives[k]
            lo = np.searchsorted(t_s, primitive.start_s, side="left")
            hi = np.searchsorted(t_s, primitive.end_s, side="left")
            if hi <= lo:
                continue
            v, r, a = primitive.evaluate(t_s[lo:hi] - primitive.start_s)
            value[lo:hi] += v
            rate[lo:hi] += r
            accel[lo:hi] += a
        return value, rate, accel
