"""Simulator API, scenarios, truth and reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from carewatch.errors import InputError
from carewatch.signal.patterns import PATTERNS
from carewatch.signal.types import Calibration, Recording
from carewatch.sim import SCENARIOS, Simulation, simulate
from carewatch.sim.motion import Gait


def test_api_shapes_and_types():
    sim = simulate("pacing", seed=1)
    assert isinstance(sim, Simulation)
    rec, cal, truth = sim.recording, sim.calibration, sim.truth
    assert isinstance(rec, Recording) and isinstance(cal, Calibration)
    assert rec.units == "counts" and rec.sampling_hz == 162.0 and rec.separation_m == 0.10
    n = len(rec.t)
    assert rec.samples.shape == (n, 2, 3)
    assert rec.samples.min() >= 0 and rec.samples.max() <= 1023
    np.testing.assert_array_equal(rec.t, np.arange(n) / 162.0)
    for name in ("t", "speed", "x", "y", "heading_rad", "still"):
        assert len(getattr(truth, name)) == n
    assert truth.x[0] == 0.0 and truth.y[0] == 0.0
    assert cal.source == "file" and cal.separation_m == 0.10 and cal.n_sensors == 2
    assert truth.pattern == "pacing"


def test_scenarios_listed():
    assert {"direct", "pacing", "lapping", "random", "none", "fall", "sit", "lie", "mixed"} <= set(SCENARIOS)


def test_unknown_scenario_and_bad_arguments():
    with pytest.raises(InputError):
        simulate("marathon", seed=0)
    with pytest.raises(InputError):
        simulate("direct", seed=0, gait="hop")
    with pytest.raises(InputError):
        simulate("direct", seed=0, n_sensors=3)
    with pytest.raises(InputError):
        simulate("direct", seed=0, duration_s=-1.0)
    with pytest.raises(InputError):
        simulate("direct", seed=0, duration_s=0.001)
    with pytest.raises(InputError):
        simulate("direct", seed=-1)


def test_same_seed_reproduces_and_other_seed_differs():
    a, b, c = (simulate("mixed", seed=s, duration_s=120.0) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.recording.samples, b.recording.samples)
    np.testing.assert_array_equal(a.truth.x, b.truth.x)
    assert a.truth.to_json() == b.truth.to_json()
    np.testing.assert_array_equal(a.calibration.zero_counts, b.calibration.zero_counts)
    assert not np.array_equal(a.recording.samples, c.recording.samples)
    assert not np.array_equal(a.calibration.zero_counts, c.calibration.zero_counts)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_runs_with_consistent_truth(scenario):
    sim = simulate(scenario, seed=2)
    truth = sim.truth
    assert 60.0 <= len(truth.t) / 162.0 <= 300.0
    moving = ~truth.still
    assert (truth.speed[truth.still] == 0).all()
    for bout in truth.bouts:
        assert bout["end"] > bout["start"]
        assert bout["pattern"] in PATTERNS
        assert bout["distance_m"] >= 0
    assert sum(b["end"] - b["start"] for b in truth.bouts) == pytest.approx(moving.sum() / 162.0)
    if scenario == "none":
        assert truth.bouts == [] and truth.pattern == "none" and truth.still.all()
    else:
        assert truth.bouts


def test_bout_speeds_and_distances():
    truth = simulate("direct", seed=3, gait="smooth").truth
    travel = [b for b in truth.bouts if b["pattern"] == "direct"]
    assert travel
    for bout in travel:
        assert 0.2 < bout["mean_speed"] < 1.2
        m = (truth.t >= bout["start"]) & (truth.t < bout["end"])
        net = np.hypot(truth.x[m][-1] - truth.x[m][0], truth.y[m][-1] - truth.y[m][0])
        assert net <= bout["distance_m"] + 1e-6
        assert net > 0.8 * bout["distance_m"]
    assert truth.speed.max() <= 1.2 + 1e-9


def test_pacing_turns_on_the_spot_within_one_bout():
    truth = simulate("pacing", seed=4).truth
    turns = [a for a in truth.activities if a["type"] == "turn"]
    pacing = [b for b in truth.bouts if b["pattern"] == "pacing"]
    assert len(pacing) >= 1 and len(turns) >= 3
    bout = pacing[0]
    inside = [a for a in turns if bout["start"] <= a["start"] and a["end"] <= bout["end"]]
    assert len(inside) >= 2  # ≥ 3 legs in one bout
    a = inside[0]
    mid = np.argmin(np.abs(truth.t - (a["start"] + a["end"]) / 2))
    assert truth.speed[mid] == 0.0 and not truth.still[mid]
    heading = np.unwrap(truth.heading_rad)
    i0, i1 = np.searchsorted(truth.t, [a["start"], a["end"]])
    assert abs(abs(heading[i1] - heading[i0]) - np.pi) < np.deg2rad(20)


def test_heading_follows_path_tangent_while_walking():
    truth = simulate("lapping", seed=5, gait="smooth").truth
    fast = truth.speed > 0.3
    tangent = np.arctan2(np.gradient(truth.y), np.gradient(truth.x))
    error = np.angle(np.exp(1j * (tangent - truth.heading_rad)))
    assert np.abs(error[fast][5:-5]).max() < 1e-3


def test_steps_gait_modulates_speed():
    truth = simulate("direct", seed=6, gait="steps", trunk=False).truth
    bout = max(truth.bouts, key=lambda b: b["end"] - b["start"])
    inside = (truth.t > bout["start"]) & (truth.t < bout["end"])
    m = inside & (truth.speed > 0.0)
    m[np.flatnonzero(m)[: m.sum() // 4]] = False  # middle half: cruise
    m[np.flatnonzero(m)[-(m.sum() // 3) :]] = False
    spectrum = np.abs(np.fft.rfft(truth.speed[m] - truth.speed[m].mean()))
    freqs = np.fft.rfftfreq(m.sum(), 1 / 162.0)
    assert 1.5 <= freqs[np.argmax(spectrum)] <= 2.1
    rel = (truth.speed[m].max() - truth.speed[m].min()) / (2 * truth.speed[m].mean())
    assert 0.15 < rel < 0.35


def test_one_sensor_and_duration():
    sim = simulate("sit", seed=7, n_sensors=1, duration_s=400.0)
    assert sim.recording.samples.shape == (int(400 * 162), 1, 3)
    assert sim.calibration.n_sensors == 1
    assert sum(a["type"] == "sit" for a in sim.truth.activities) >= 3  # repeated episodes
    short = simulate("sit", seed=7, duration_s=10.0)
    assert len(short.recording.t) == 1620


def test_calibration_error_is_small():
    sim = simulate("none", seed=8, ideal=False)
    still = sim.recording.samples.reshape(-1, 6).astype(float)
    cal = sim.calibration
    nominal = Calibration.nominal()
    assert np.abs(cal.zero_counts - nominal.zero_counts).max() < 40
    assert np.abs(cal.counts_per_mps2 / nominal.counts_per_mps2 - 1).max() < 0.1
    a = (still - cal.zero_counts) / cal.counts_per_mps2
    g1, g2 = np.linalg.norm(a[:, :3].mean(0)), np.linalg.norm(a[:, 3:].mean(0))
    assert g1 == pytest.approx(9.81, rel=0.03) and g2 == pytest.approx(9.81, rel=0.03)
    assert a.std(axis=0).max() < 0.06


def test_mixed_hour_is_fast_and_varied():
    sim = simulate("mixed", seed=9, duration_s=3600.0)
    patterns = {b["pattern"] for b in sim.truth.bouts}
    assert {"direct", "pacing", "lapping", "random"} & patterns
    assert len(patterns) >= 3
    sim.truth.to_json()


def test_mixed_walks_only_upright():
    from carewatch.sim.motion import evaluate
    from carewatch.sim.simulation import prepare

    setup = prepare("mixed", 11, 7200.0, "smooth")
    t = np.arange(0.0, 7200.0, 0.05)
    kin = evaluate(setup.plan, setup.gait, t)
    falling = np.zeros(len(t), dtype=bool)
    for a in setup.plan.activities:
        if a["type"] == "fall":
            falling |= (t >= a["start"]) & (t <= a["end"])
    walking = (kin.speed > 0) & ~falling
    assert walking.any() and {a["type"] for a in setup.plan.activities} >= {"sit", "stand_up", "turn"}
    assert np.abs(kin.tilt[walking]).max() < 1e-9


def test_unknown_variant_is_refused():
    with pytest.raises(InputError, match="variant"):
        simulate("direct", seed=0, variant="extreme")


def _turns_and_legs(truth):
    turns = [a for a in truth.activities if a["type"] == "turn"]
    moving = truth.speed > 0
    starts = np.flatnonzero(np.diff(moving.astype(np.int8)) == 1) + 1
    return turns, truth.t[starts]


@pytest.mark.parametrize("scenario", ["direct", "pacing", "lapping", "random"])
def test_hard_variant_turns_on_the_spot_before_every_leg(scenario):
    for seed in range(3):
        truth = simulate(scenario, seed=seed, variant="hard").truth
        turns, leg_starts = _turns_and_legs(truth)
        assert len(leg_starts) >= 1
        for start in leg_starts:  # a turn ends within the overlap after the leg starts
            assert any(a["start"] < start <= a["end"] + 1e-6 for a in turns), (seed, start)


def test_classic_variant_keeps_legs_without_a_first_turn():
    starts_without_turn = 0
    for seed in range(6):
        turns, leg_starts = _turns_and_legs(simulate("lapping", seed=seed).truth)
        starts_without_turn += sum(not any(a["start"] < s <= a["end"] + 1e-6 for a in turns) for s in leg_starts)
    assert starts_without_turn > 0


def test_hard_variant_laps_are_elliptic_and_include_single_circles(monkeypatch):
    from carewatch.sim.motion import evaluate
    from carewatch.sim.plan import Plan
    from carewatch.sim.simulation import prepare

    calls = []
    original = Plan.lap
    monkeypatch.setattr(Plan, "lap", lambda self, *a, **k: (calls.append((a, k)), original(self, *a, **k))[1])
    for seed in range(12):
        prepare("lapping", seed, 150.0, "smooth", variant="hard")
    laps = [abs(a[1]) for a, _ in calls]
    ratios = [k["axis_ratio"] for _, k in calls]
    assert 1.0 <= min(laps) < 1.5 and max(laps) <= 3.0  # single circles occur
    assert min(ratios) >= 1.0 and 1.2 < max(ratios) <= 1.3

    plan = Plan()  # an ellipse of axis ratio 1.3: the curvature varies by 1.3**3
    plan.lap(1.5, 2.0, 0.8, 1.0, "lapping", step_s=1.0, axis_ratio=1.3)
    t = np.arange(0.0, plan.cursor_s, 0.05)
    kin = evaluate(plan, Gait(), t)
    cruise = (np.abs(kin.yaw_rate) > 0.05) & (kin.speed > 0.799)
    inner = np.flatnonzero(cruise)[40:-40]  # without the 2 s ramps of the turn rate
    curvature = kin.yaw_rate[inner] / kin.speed[inner]
    assert 1.6 < curvature.max() / curvature.min() < 2.4
    assert np.sum(kin.yaw_rate) * 0.05 == pytest.approx(4 * np.pi, rel=1e-3)
    assert prepare("lapping", 0, 150.0, "smooth").plan.yaw.primitives[-1].delta == pytest.approx(
        prepare("lapping", 0, 150.0, "smooth").plan.yaw.primitives[-2].delta
    )  # classic: circles


@pytest.mark.parametrize("scenario", ["sit", "lie"])
def test_hard_variant_posture_changes_follow_the_walk_without_rest(scenario):
    straight_on = 0
    for seed in range(6):
        truth = simulate(scenario, seed=seed, variant="hard").truth
        change = next(a for a in truth.activities if a["type"] == scenario)
        before = truth.t < change["start"]
        last_move = truth.t[before & ~truth.still][-1]
        assert change["start"] - last_move < 0.05  # no rest between walking (or turning) and the posture change
        turn_end = max(
            (a["end"] for a in truth.activities if a["type"] == "turn" and a["end"] <= change["start"] + 1e-6),
            default=-1.0,
        )
        straight_on += change["start"] - turn_end > 0.5
    assert straight_on > 0  # some walks end facing the seat: the posture change follows the last step


def test_hard_variant_wears_the_board_at_any_yaw_and_tilt():
    from carewatch.sim.simulation import prepare

    yaws, tilts = [], []
    for seed in range(20):
        mount = prepare("direct", seed, 60.0, "steps", variant="hard").mount
        yaws.append(np.degrees(np.arctan2(mount[1, 0], mount[0, 0])))  # body-frame azimuth of the board's x
        tilts.append(np.degrees(np.arccos(mount[2, 2])))
    assert max(np.abs(yaws)) > 90.0 and np.ptp(yaws) > 180.0
    assert 10.0 < max(tilts) <= 20.0 * np.sqrt(2) + 1e-9
    assert prepare("direct", 0, 60.0, "steps", variant="hard", mount_yaw_rad=0.0).mount[1, 0] == pytest.approx(
        0.0, abs=np.sin(np.deg2rad(20.0))
    )
    classic = prepare("direct", 0, 60.0, "steps").mount
    assert np.degrees(np.arccos(classic[2, 2])) <= 10.0 * np.sqrt(2)
