"""The clothing pipeline on simulated recordings of a real trunk (``simulate(..., trunk=True)``).

The trunk sways relative to its path as the real lower backs of ``../shared/data/uturn`` do
(yaw 1-5° and 1-3 cm sideways once per stride, a surge and a bounce at every step, gait
pitch and roll; ``carewatch.sim.motion``): the physics that bouts right and whole walks
wrong came from.  Targets as for the classic gait (``test_pipeline.py``).
"""

import numpy as np
import pytest

from carewatch.bench.metrics import recording_metrics
from carewatch.signal.pipeline import Pipeline
from carewatch.sim import simulate

SCENARIOS = ["direct", "pacing", "lapping", "random", "sit", "lie", "fall", "mixed"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_a_swaying_trunk_meets_the_accuracy_targets(scenario):
    metrics = []
    for seed in (2, 3, 4):
        sim = simulate(scenario, seed=seed, gait="steps", trunk=True)
        metrics.append(recording_metrics(sim.truth, Pipeline().run(sim.recording, sim.calibration)))
    assert max(m["speed_rmse_mps"] for m in metrics) <= 0.06
    bout_errors = [e for m in metrics for e in m["bout_speed_rel_errors"]]
    if bout_errors:
        assert np.median(bout_errors) <= 0.08
    wholes = [m["whole_disparity"] for m in metrics if m["whole_disparity"] is not None]
    if wholes:
        assert np.median(wholes) <= 0.10 and max(wholes) <= 0.2, wholes
    assert all(m["pattern_hit"] for m in metrics)
    assert all(m["falls_found"] == m["falls_total"] and m["false_falls"] == 0 for m in metrics)
