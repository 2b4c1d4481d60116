"""Figures of docs/pipeline.md: the baseline methods on simulated recordings.

Run: ``.venv/bin/pip install '.[docs]' && .venv/bin/python benchmarks/plot_methods.py``
(writes PNG files to docs/img/).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from carewatch.bench.metrics import procrustes_disparity
from carewatch.signal.pipeline import Pipeline
from carewatch.sim import simulate

OUT = Path(__file__).resolve().parents[1] / "docs" / "img"
ROWS = [
    ("heuristic", None, "paper: heuristic + beta"),
    ("median", None, "paper: median"),
    ("lowpass", None, "paper: low-pass"),
    ("anchored", "beta", "anchored + beta"),
    ("anchored", None, "CareWatch: anchored + fused"),
]


def speed_figure() -> None:
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=False)
    for ax, gait in zip(axes, ("steps", "smooth")):
        sim = simulate("direct", seed=11, gait=gait)
        t = sim.truth.t
        ax.plot(t, sim.truth.speed, color="black", lw=2.5, label="truth")
        for method, heading, label in ROWS:
            result = Pipeline(method=method, heading=heading).run(sim.recording, sim.calibration)
            ax.plot(t, result.speed, lw=1, label=label)
        ax.set_title(f"direct trips, {gait} gait")
        ax.set_ylabel("speed (m/s)")
        ax.set_ylim(-0.05, 2.0)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "speed_methods.png", dpi=110)


def shape_figure() -> None:
    scenarios = ("pacing", "lapping", "random")
    fig, axes = plt.subplots(len(scenarios), len(ROWS) + 1, figsize=(15, 8))
    for r, scenario in enumerate(scenarios):
        sim = simulate(scenario, seed=11)
        bout = sim.truth.bouts[0]
        inside = (sim.truth.t >= bout["start"]) & (sim.truth.t < bout["end"])
        truth = np.column_stack([sim.truth.x[inside], sim.truth.y[inside]])
        panels = [("truth", truth)]
        for method, heading, label in ROWS:
            result = Pipeline(method=method, heading=heading).run(sim.recording, sim.calibration)
            panels.append((label, np.column_stack([result.x[inside], result.y[inside]])))
        for c, (label, path) in enumerate(panels):
            ax = axes[r, c]
            ax.plot(path[:, 0], path[:, 1], lw=1)
            ax.set_aspect("equal", "datalim")
            ax.set_xticks([])
            ax.set_yticks([])
            title = label if c == 0 else f"{label}\ndisparity {procrustes_disparity(truth, path):.3f}"
            ax.set_title(title if r == 0 or c else f"{scenario}: truth", fontsize=8)
            if c == 0:
                ax.set_ylabel(scenario)
    fig.tight_layout()
    fig.savefig(OUT / "shape_methods.png", dpi=110)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    speed_figure()
    shape_figure()
    print(f"wrote {OUT / 'speed_methods.png'} and {OUT / 'shape_methods.png'}")


if __name__ == "__main__":
    main()
