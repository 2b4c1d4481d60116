"""Seeded scenarios: sequences of episodes written into a :class:`Plan`.

Pattern labels follow Martino-Saltzman: ``direct`` (one place to another
without diversion), ``pacing`` (back and forth within a limited area, ≥ 3
legs), ``lapping`` (circling: ≥ 2 laps in the classic variant, 1–3 in the
hard one), ``random`` (haphazard travel to many places) and ``none``.  An
episode starts and ends at rest; travel within an episode is one
uninterrupted bout (turns on the spot overlap the walks).

Two variants (:data:`VARIANTS`) of every scenario exist.  ``classic`` is the
original corpus.  ``hard`` adds what an independent simulator showed the
pipeline had never seen: a turn on the spot before every leg, slower turns
(180° in 1.5–3 s, peak 2–4 rad/s, as older adults turn), elliptic laps (axis
ratio up to 1.3) of 1–3 laps including single circles, sitting or lying down
straight after the walk with no rest in between (transitions of 1–3 s), and
a board worn at any yaw and tilted up to 20°.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.sim.plan import Plan
from carewatch.sim.profiles import impact_peaks

OVERLAP_S = 0.15
HOME_HALF_M = (5.0, 4.0)
G = STANDARD_GRAVITY_MPS2


@dataclass(frozen=True)
class Variant:
    """How demanding the scenarios are (see module docstring).

    Attributes
    ----------
    turn_before_legs : bool
        Every leg starts with a turn on the spot (direct trips turn 30–180°,
        pacing and lapping always turn first).
    turn_s_per_pi : tuple of float
        Duration range of a 180° turn on the spot, s.
    laps : tuple of float
        Range of the number of laps.
    max_axis_ratio : float
        Largest major/minor axis ratio of a lap (1: circles).
    posture_pause_s : tuple of float or None
        Rest between the last walk and sitting or lying down; None: none.
    sit_descent_s, sit_landing_s : tuple of float
        Ranges of the two phases of sitting down (descent, landing), s.
    lie_down_s : tuple of float
        Duration range of lying down, s.
    mount_tilt_max_rad : float
        Largest roll and pitch of the board on the body, rad.
    random_mount_yaw : bool
        The board's x axis points anywhere in the horizontal plane.
    """

    turn_before_legs: bool
    turn_s_per_pi: tuple[float, float]
    laps: tuple[float, float]
    max_axis_ratio: float
    posture_pause_s: tuple[float, float] | None
    sit_descent_s: tuple[float, float]
    sit_landing_s: tuple[float, float]
    lie_down_s: tuple[float, float]
    mount_tilt_max_rad: float
    random_mount_yaw: bool


VARIANTS = {
    "classic": Variant(
        turn_before_legs=False,
        turn_s_per_pi=(1.0, 2.0),
        laps=(2.3, 4.0),
        max_axis_ratio=1.0,
        posture_pause_s=(0.5, 1.5),
        sit_descent_s=(0.5, 0.9),
        sit_landing_s=(0.25, 0.45),
        lie_down_s=(2.0, 4.0),
        mount_tilt_max_rad=float(np.deg2rad(10.0)),
        random_mount_yaw=False,
    ),
    # Older adults: 180° turns in 1.5-3 s, sit-to-stand and stand-to-sit in 1-3 s.
    "hard": Variant(
        turn_before_legs=True,
        turn_s_per_pi=(1.5, 3.0),
        laps=(1.0, 3.0),
        max_axis_ratio=1.3,
        posture_pause_s=None,
        sit_descent_s=(0.7, 2.0),
        sit_landing_s=(0.3, 0.6),
        lie_down_s=(1.0, 3.0),
        mount_tilt_max_rad=float(np.deg2rad(20.0)),
        random_mount_yaw=True,
    ),
}
CLASSIC = VARIANTS["classic"]
Episode = Callable[[Plan, float, np.random.Generator, Variant], None]
"""An episode appends to a plan, given the person's typical speed (m/s), a generator and the variant."""


def _speed(typical_mps: float, rng: np.random.Generator) -> float:
    return float(np.clip(typical_mps * rng.uniform(0.85, 1.15), 0.4, 1.2))


def _ramp_s(rng: np.random.Generator) -> float:
    return float(rng.uniform(0.5, 1.5))


def _turn_s(angle_rad: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> float:
    """180° in ``variant.turn_s_per_pi``, smaller turns proportionally faster (≥ 0.4 of that)."""
    return float(rng.uniform(*variant.turn_s_per_pi) * max(abs(angle_rad) / np.pi, 0.4))


def _wrap(angle_rad: float) -> float:
    return float((angle_rad + np.pi) % (2.0 * np.pi) - np.pi)


def _target(
    plan: Plan,
    rng: np.random.Generator,
    centre: tuple[float, float],
    half_m: tuple[float, float],
    dist_m: tuple[float, float],
    turn_rad: tuple[float, float],
    sign: float = 0.0,
) -> tuple[float, float]:
    """Turn angle (rad) and distance (m) to a random place in a box.

    ``turn_rad`` bounds the absolute turn; ``sign`` (±1) forces its direction.
    """
    for _ in range(200):
        x = centre[0] + rng.uniform(-half_m[0], half_m[0])
        y = centre[1] + rng.uniform(-half_m[1], half_m[1])
        dx, dy = x - plan.x_m, y - plan.y_m
        dist = float(np.hypot(dx, dy))
        angle = _wrap(np.arctan2(dy, dx) - plan.heading_rad)
        if dist_m[0] <= dist <= dist_m[1] and turn_rad[0] <= abs(angle) <= turn_rad[1] and sign * angle >= 0:
            return angle, dist
    sign = sign or (1.0 if rng.random() < 0.5 else -1.0)
    return sign * float(np.mean(turn_rad)), float(dist_m[0])


def _trip(
    plan: Plan,
    typical_mps: float,
    rng: np.random.Generator,
    dist_m: tuple[float, float],
    variant: Variant,
    stop: bool = True,
) -> None:
    """Direct trip: turn on the spot towards a place at home, walk there."""
    turn = (np.deg2rad(30.0), np.pi) if variant.turn_before_legs else (0.0, np.pi)
    angle, dist = _target(plan, rng, (0.0, 0.0), HOME_HALF_M, dist_m, turn)
    lead = 0.0
    if abs(angle) > np.deg2rad(15.0):
        plan.turn(angle, _turn_s(angle, rng, variant), "direct")
        lead = OVERLAP_S
    n_bends = int(rng.integers(0, 3))
    bends = tuple(
        (
            (k + 0.5) / n_bends,
            float(rng.choice([-1, 1]) * np.deg2rad(rng.uniform(10, 30))),
            float(rng.uniform(1.5, 3.0)),
        )
        for k in range(n_bends)
    )
    plan.walk(dist, _speed(typical_mps, rng), _ramp_s(rng), "direct", lead_s=lead, bends=bends, stop=stop)


def _upright(plan: Plan, rng: np.random.Generator) -> None:
    if plan.tilt_rad or plan.height_m:
        plan.stand_up(float(rng.uniform(2.5, 4.0)))
        plan.rest(float(rng.uniform(1.0, 3.0)))


def _impact_params(
    rng: np.random.Generator,
    drop_m: tuple[float, float],
    t1_s: tuple[float, float],
    t2_s: tuple[float, float],
    peak_g: tuple[float, float],
    max_first_g: float,
) -> tuple[float, float, float]:
    """Drop (m) and bump durations (s) whose landing peak lies in ``peak_g``."""
    for _ in range(1000):
        h, t1, t2 = rng.uniform(*drop_m), rng.uniform(*t1_s), rng.uniform(*t2_s)
        first, second = impact_peaks(t1, t2, -h)
        peak = (second + G) / G
        if peak_g[0] <= peak <= peak_g[1] and -first <= max_first_g * G:
            return float(h), float(t1), float(t2)
    raise RuntimeError("no impact parameters in range")


def direct(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Turn towards a place 4–12 m away at home and walk there (≤ 2 gentle bends)."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 5.0)))
    _trip(plan, typical_mps, rng, (4.0, 12.0), variant)
    plan.rest(float(rng.uniform(2.0, 5.0)))


def _first_turn(plan: Plan, rng: np.random.Generator, variant: Variant, label: str) -> float:
    """Optional (always, in the hard variant) turn on the spot before the first leg; the lead for it."""
    if variant.turn_before_legs or rng.random() < 0.5:
        angle = float(rng.choice([-1, 1]) * rng.uniform(np.pi / 6, np.pi))
        plan.turn(angle, _turn_s(angle, rng, variant), label)
        return OVERLAP_S
    return 0.0


def pacing(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """4–8 legs of 1.5–4 m, turning 165–195° on the spot between them."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    legs, leg_m, speed = int(rng.integers(4, 9)), rng.uniform(1.5, 4.0), _speed(typical_mps, rng)
    lead = _first_turn(plan, rng, variant, "pacing")
    for k in range(legs):
        plan.walk(
            float(leg_m * rng.uniform(0.9, 1.1)),
            float(speed * rng.uniform(0.95, 1.05)),
            _ramp_s(rng),
            "pacing",
            lead_s=lead,
        )
        if k < legs - 1:
            angle = float(rng.choice([-1, 1]) * np.deg2rad(rng.uniform(165.0, 195.0)))
            plan.turn(angle, float(rng.uniform(*variant.turn_s_per_pi)), "pacing", lead_s=OVERLAP_S)
            lead = OVERLAP_S
    plan.rest(float(rng.uniform(2.0, 5.0)))


def lapping(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Laps (2.3–4 classic, 1–3 hard) of a circle or ellipse of mean radius 1–2 m (e.g. around a table)."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    lead = _first_turn(plan, rng, variant, "lapping")
    laps = float(rng.choice([-1, 1]) * rng.uniform(*variant.laps))
    radius, speed, ramp = float(rng.uniform(1.0, 2.0)), _speed(typical_mps, rng), _ramp_s(rng)
    if variant.max_axis_ratio > 1.0:
        # Steps of 1 s follow the curvature, which changes twice per lap.
        plan.lap(
            radius,
            laps,
            speed,
            ramp,
            "lapping",
            lead_s=lead,
            step_s=1.0,
            axis_ratio=float(rng.uniform(1.0, variant.max_axis_ratio)),
            phase_rad=float(rng.uniform(0.0, np.pi)),
        )
    else:
        plan.lap(radius, laps, speed, ramp, "lapping", lead_s=lead)
    plan.rest(float(rng.uniform(2.0, 5.0)))


def random_travel(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """6–10 places 1.2–4 m apart, 40–140° turns whose net sum stays small."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    centre = (plan.x_m, plan.y_m)
    lead, turned = 0.0, 0.0
    for _ in range(int(rng.integers(6, 11))):
        sign = -np.sign(turned) if abs(turned) > np.pi / 2 else 0.0  # haphazard, not circling
        angle, dist = _target(plan, rng, centre, (3.0, 2.5), (1.2, 4.0), (np.deg2rad(40.0), np.deg2rad(140.0)), sign)
        turned += angle
        plan.turn(angle, _turn_s(angle, rng, variant), "random", lead_s=lead)
        plan.walk(dist, _speed(typical_mps, rng), _ramp_s(rng), "random", lead_s=OVERLAP_S)
        lead = OVERLAP_S
    plan.rest(float(rng.uniform(2.0, 5.0)))


def resting(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Rest 20–40 s."""
    plan.rest(float(rng.uniform(20.0, 40.0)))


def fall(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Walk, fall (3–8 g impact, 60–100° rotation), lie still ≥ 15 s."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    _trip(plan, typical_mps, rng, (3.0, 8.0), variant, stop=False)
    drop, t1, t2 = _impact_params(rng, (0.3, 0.8), (0.45, 0.85), (0.05, 0.15), (4.5, 7.5), 0.8)
    axis = float(rng.integers(0, 4) * np.pi / 2 + np.deg2rad(rng.uniform(-10.0, 10.0)))
    plan.fall(float(np.deg2rad(rng.uniform(60.0, 100.0))), axis, drop, t1, t2)
    plan.rest(float(rng.uniform(15.0, 40.0)))


def _turn_to_sit(plan: Plan, rng: np.random.Generator, variant: Variant) -> None:
    """Turn round (160–200°) at the chair or bed and pause.

    Without a pause (the hard variant) half the walks end facing the seat
    or the bed's side, so the posture change follows the walk's last step.
    """
    if variant.posture_pause_s is None and rng.random() < 0.5:
        return
    angle = float(rng.choice([-1, 1]) * np.deg2rad(rng.uniform(160.0, 200.0)))
    plan.turn(angle, float(rng.uniform(*variant.turn_s_per_pi)), "direct", lead_s=OVERLAP_S)
    if variant.posture_pause_s is not None:
        plan.rest(float(rng.uniform(*variant.posture_pause_s)))


def sit(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Walk to a chair, turn (see :func:`_turn_to_sit`), sit down (≤ 2 g), sit, stand up, walk."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    _trip(plan, typical_mps, rng, (2.0, 6.0), variant)
    _turn_to_sit(plan, rng, variant)
    drop, t1, t2 = _impact_params(rng, (0.3, 0.45), variant.sit_descent_s, variant.sit_landing_s, (1.2, 1.8), 0.6)
    plan.sit_down(float(np.deg2rad(rng.uniform(10.0, 30.0))), drop, t1, t2)
    plan.rest(float(rng.uniform(15.0, 40.0)))
    plan.stand_up(float(rng.uniform(1.5, 2.5)))
    plan.rest(float(rng.uniform(0.5, 1.5)))
    _trip(plan, typical_mps, rng, (2.0, 6.0), variant)
    plan.rest(float(rng.uniform(2.0, 4.0)))


def lie(plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> None:
    """Walk to the bed, turn (see :func:`_turn_to_sit`), lie down slowly (90°), stay."""
    _upright(plan, rng)
    plan.rest(float(rng.uniform(2.0, 4.0)))
    _trip(plan, typical_mps, rng, (2.0, 5.0), variant)
    _turn_to_sit(plan, rng, variant)
    tilt = float(rng.choice([-1, 1]) * np.deg2rad(rng.uniform(85.0, 95.0)))
    plan.lie_down(
        tilt,
        float(np.deg2rad(rng.uniform(-10.0, 10.0))),
        float(rng.uniform(0.3, 0.5)),
        float(rng.uniform(*variant.lie_down_s)),
    )
    plan.rest(float(rng.uniform(20.0, 60.0)))


MIXED_WEIGHTS = {
    "direct": 0.32,
    "sit": 0.15,
    "pacing": 0.1,
    "lapping": 0.1,
    "random": 0.1,
    "lie": 0.06,
    "none": 0.15,
    "fall": 0.02,
}


def mixed(
    plan: Plan, typical_mps: float, rng: np.random.Generator, variant: Variant = CLASSIC, *, mean_rest_s: float
) -> None:
    """A day-like sequence: a random episode after an exponential rest."""
    names = list(MIXED_WEIGHTS)
    name = names[int(rng.choice(len(names), p=list(MIXED_WEIGHTS.values())))]
    plan.rest(float(rng.exponential(mean_rest_s)))
    EPISODES[name](plan, typical_mps, rng, variant)


EPISODES: dict[str, Episode] = {
    "direct": direct,
    "pacing": pacing,
    "lapping": lapping,
    "random": random_travel,
    "none": resting,
    "fall": fall,
    "sit": sit,
    "lie": lie,
}
DEFAULT_DURATION_S = {
    "direct": 60.0,
    "pacing": 120.0,
    "lapping": 150.0,
    "random": 150.0,
    "none": 60.0,
    "fall": 60.0,
    "sit": 120.0,
    "lie": 90.0,
    "mixed": 300.0,
}
SCENARIOS = tuple(DEFAULT_DURATION_S)


def build_plan(scenario: str, duration_s: float, rng: np.random.Generator, variant: Variant = CLASSIC) -> Plan:
    """Repeat the scenario's episode while it fits into ``duration_s``.

    The first episode is always kept (and later cut at ``duration_s``); an
    episode that would run past the end is dropped, leaving a final rest.
    """
    episode = EPISODES.get(scenario)
    if scenario == "mixed":
        episode = partial(mixed, mean_rest_s=5.0 if duration_s <= 600.0 else 240.0)
    if episode is None:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {', '.join(SCENARIOS)}")
    typical_mps = float(rng.uniform(0.55, 1.0))
    plan = Plan()
    first = True
    while plan.cursor_s < duration_s:
        checkpoint = plan.checkpoint()
        episode(plan, typical_mps, rng, variant)
        if plan.cursor_s > duration_s and not first:
            plan.restore(checkpoint)
            break
        first = False
    return plan
