"""Stage 2 report: noise of each sensor and what averaging the two buys."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from carewatch.signal.results import AxisValues, NoiseReport


class NoiseAccumulator:
    """Accumulates noise statistics over rest runs (possibly from many blocks).

    Within a rest run the true specific force is constant, so the deviation
    from the run mean is noise.
    """

    def __init__(self, n_sensors: int) -> None:
        self.n_sensors = n_sensors
        self.count = 0
        self.sum_sq = np.zeros((n_sensors, 3))
        self.cross = np.zeros(3)
        self.mean_sq = np.zeros(3)

    def add(self, acc_mps2: np.ndarray, rest_runs: np.ndarray) -> None:
        """Add the rest runs of ``acc_mps2`` (n, n_sensors, 3)."""
        for start, stop in rest_runs:
            if stop - start < 16:
                continue
            residual = acc_mps2[start:stop] - acc_mps2[start:stop].mean(axis=0)
            self.count += stop - start
            self.sum_sq += (residual**2).sum(axis=0)
            if self.n_sensors == 2:
                self.cross += (residual[:, 0] * residual[:, 1]).sum(axis=0)
                self.mean_sq += (residual.mean(axis=1) ** 2).sum(axis=0)

    def add_runs(self, rest_runs: np.ndarray, budget: int, samples: Callable[[int, int], np.ndarray]) -> None:
        """Add up to ``budget`` samples of the rest runs, read with ``samples(start, stop)`` (n, n_sensors, 3)."""
        for start, stop in rest_runs:
            if budget <= 0:
                break
            stop = min(stop, start + budget)
            budget -= stop - start
            self.add(samples(start, stop), np.array([[0, stop - start]]))

    def report(self) -> NoiseReport:
        """Per-sensor noise (m/s² rms) and, for two sensors, correlation and variance reduction per axis."""
        if self.count == 0:
            return NoiseReport(rest_samples=0)
        variance = self.sum_sq / self.count
        rms = tuple(_axes(np.sqrt(variance[i])) for i in range(self.n_sensors))
        if self.n_sensors != 2:
            return NoiseReport(rest_samples=int(self.count), noise_rms_mps2=rms)
        correlation = self.cross / self.count / np.sqrt(variance[0] * variance[1])
        reduction = (self.mean_sq / self.count) / variance.mean(axis=0)
        return NoiseReport(
            rest_samples=int(self.count),
            noise_rms_mps2=rms,
            cross_correlation=_axes(correlation),
            variance_ratio_average_vs_single=_axes(reduction),
        )


def _axes(values: np.ndarray) -> AxisValues:
    """The three values of ``values`` (x, y, z) as floats."""
    return AxisValues(x=float(values[0]), y=float(values[1]), z=float(values[2]))
