"""``simulate()``: a seeded scenario turned into ADC counts and ground truth."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from carewatch.errors import InputError
from carewatch.signal.boards import IMU, BoardKind, board_spec
from carewatch.signal.patterns import classify_recording
from carewatch.signal.types import MOUNTS, NOMINAL_SAMPLING_HZ, Calibration, Recording
from carewatch.sim.board import CAL_GAIN_ERROR, BoardErrors
from carewatch.sim.foot import FootGait, foot_motion_in_chunks
from carewatch.sim.motion import Gait, angular_rate, evaluate, integrate_path, mount_matrix, specific_force
from carewatch.sim.plan import Plan
from carewatch.sim.scenarios import DEFAULT_DURATION_S, SCENARIOS, VARIANTS, build_plan
from carewatch.sim.truth import Truth, find_bouts

CHUNK_SAMPLES = 1 << 18
GAITS = ("smooth", "steps")
WEARS = ("flat", "belt")
"""How a body-mount board is worn: ``flat`` (its normal vertical, as in a breast pocket lying flat: the
project's classic mount) or ``belt`` (upright on a belt, its normal horizontal, sensors across the back)."""
BELT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Board -> body rotation of a board upright on the back: x to the right, y up, the normal backwards."""
BELT_LEAN_MAX_RAD = float(np.deg2rad(30.0))
"""Largest lean of a belt board (real lower-back IMUs: 2.5-30° from vertical, p10-p90, median 15°)."""
BELT_SIDE_MAX_RAD = float(np.deg2rad(5.0))


@dataclass
class Simulation:
    """A simulated recording, the calibration an admin would measure, the truth."""

    recording: Recording
    calibration: Calibration
    truth: Truth
    board: BoardKind = BoardKind.PAIR
    counts: np.ndarray | None = None
    """IMU board: the ``(n, 6)`` int16 counts its radio sends (accelerometer, then gyroscope)."""

    def board_counts(self) -> np.ndarray:
        """``(n, channels)`` counts as the board's radio frames carry them."""
        if self.counts is not None:
            return self.counts
        samples = self.recording.samples
        return samples.reshape(len(samples), -1)


def _check(
    scenario: str,
    seed: int,
    duration_s: float,
    gait: str,
    n_sensors: int,
    sampling_hz: float,
    separation_m: float,
    mount: str = "body",
    gyro: bool = False,
    variant: str = "classic",
    wear: str = "flat",
) -> None:
    if wear not in WEARS:
        raise InputError(f"unknown wear {wear!r}; choose one of {', '.join(WEARS)}", field="wear")
    if wear != "flat" and mount != "body":
        raise InputError("a belt is a body mount (clothing)", field="wear")
    if mount not in MOUNTS:
        raise InputError(f"unknown mount {mount!r}; choose one of {', '.join(MOUNTS)}", field="mount")
    if variant not in VARIANTS:
        raise InputError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}", field="variant")
    if scenario not in SCENARIOS:
        raise InputError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}", field="scenario")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("seed must be a non-negative integer", field="seed")
    if gait not in GAITS:
        raise InputError(f"unknown gait {gait!r}; choose smooth or steps", field="gait")
    if n_sensors not in (1, 2):
        raise InputError("n_sensors must be 1 or 2", field="n_sensors")
    for name, value in (("duration_s", duration_s), ("sampling_hz", sampling_hz), ("separation_m", separation_m)):
        if not np.isfinite(value) or value <= 0:
            raise InputError(f"{name} must be a positive number", field=name)
    if round(duration_s * sampling_hz) < 2:
        raise InputError("duration_s must cover at least two samples", field="duration_s")


FOOT_TURN_RADPS = 0.3
"""A walker turning faster than this on the spot steps (pivots) too."""
FOOT_GYRO_NOISE_RADPS = 0.01
FOOT_GYRO_BIAS_RADPS = 0.03
"""Largest offset of each gyroscope axis (an uncalibrated MEMS part: up to ~2 °/s)."""


@dataclass
class Setup:
    """The seeded person and board of a simulation (before any sampling)."""

    plan: Plan
    gait: Gait
    mount: np.ndarray
    rngs: tuple[np.random.Generator, ...]
    foot_rng: np.random.Generator


def prepare(
    scenario: str,
    seed: int,
    duration_s: float,
    gait: str,
    mount_yaw_rad: float | None = None,
    variant: str = "classic",
    *,
    trunk: bool | None = None,
    wear: str = "flat",
) -> Setup:
    """Movement plan, gait and mounting rotation for a seed.

    ``rngs`` are the independent streams for the board errors, the sensor
    noise and the calibration error, in that order; ``foot_rng`` draws the
    foot model (a seventh stream, so body-mount simulations stay as they were).
    ``mount_yaw_rad`` None: drawn uniformly when the variant wears the board
    at any yaw, else 0.  ``trunk``: the gait of a real trunk
    (:meth:`carewatch.sim.motion.Gait.draw`; None: its default).  ``wear``
    ``belt``: the board upright on the back (:data:`BELT`), leaning by up to
    30° and tilted sideways by up to 5°, at ``mount_yaw_rad`` around the waist.
    """
    plan_rng, gait_rng, mount_rng, *rngs, foot_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(7)
    )
    style = VARIANTS[variant]
    plan = build_plan(scenario, duration_s, plan_rng, style)
    roll, pitch = mount_rng.uniform(-style.mount_tilt_max_rad, style.mount_tilt_max_rad, 2)
    if mount_yaw_rad is None:
        mount_yaw_rad = float(mount_rng.uniform(-np.pi, np.pi)) if style.random_mount_yaw else 0.0
    board_mount = mount_matrix(roll, pitch, mount_yaw_rad)
    if wear == "belt":
        side = mount_rng.uniform(-BELT_SIDE_MAX_RAD, BELT_SIDE_MAX_RAD)
        lean = mount_rng.uniform(-BELT_LEAN_MAX_RAD, BELT_LEAN_MAX_RAD)
        board_mount = mount_matrix(side, lean, mount_yaw_rad) @ BELT
    return Setup(plan, Gait.draw(gait, gait_rng, trunk=trunk), board_mount, tuple(rngs), foot_rng)


def simulate(
    scenario: str,
    *,
    seed: int,
    duration_s: float | None = None,
    gait: str = "steps",
    n_sensors: int = 2,
    sampling_hz: float | None = None,
    separation_m: float = 0.10,
    mount_yaw_rad: float | None = None,
    ideal: bool = False,
    mount: str = "body",
    gyro: bool = False,
    variant: str = "classic",
    board: str | None = None,
    trunk: bool | None = None,
    wear: str = "flat",
) -> Simulation:
    """Simulate one board worn by a person following ``scenario``.

    Parameters
    ----------
    scenario : str
        One of :data:`SCENARIOS`.
    seed : int
        Seed; the same arguments give identical output.
    duration_s : float, optional
        Length in s (default per scenario, 60–300 s); episodes are repeated
        to fill it and the last one is cut or dropped.
    gait : {"steps", "smooth"}
        ``smooth`` walks at constant cruise speed; ``steps`` adds ±20–30 %
        speed modulation at 1.6–2 Hz, ~2 cm vertical bounce and yaw sway.
    trunk : bool, optional
        ``steps`` as a real trunk walks (default
        :data:`carewatch.sim.motion.TRUNK_GAIT`): the trunk's yaw sways
        2–5° once per stride relative to a path that does not sway with it,
        the position sways 1–2.8 cm sideways once per stride, the trunk
        pitches 0.3–1.7° per step and rolls 1–3.3° per stride, the bounce is
        1–2.3 cm (amplitudes measured on real lower backs,
        :mod:`carewatch.sim.motion`).  The truth's speed is then the board
        centre's ``|p'|``, its heading the trunk's yaw.
    wear : {"flat", "belt"}
        Body mount: ``flat`` lies with its normal vertical; ``belt`` stands
        upright on a belt (normal horizontal, sensors across the back), leaning
        up to 30° (:func:`prepare`).
    n_sensors : {1, 2}
        Number of 3-axis accelerometers (sensor 1 at ``+d/2``); with one
        sensor the recording and calibration carry ``separation_m=None``.
    sampling_hz : float, optional
        Sampling rate in Hz (default: the board kind's, 162 Hz for the paper's boards).
    separation_m : float
        Distance ``d`` between the sensors in m.
    mount_yaw_rad : float, optional
        Yaw of the board x axis relative to the walking direction in rad;
        default 0, or drawn uniformly in the ``hard`` variant.
    ideal : bool
        Datasheet ADC without offset/gain errors, misalignment or noise, and
        an exact calibration (counts are still rounded and clipped).
    mount : {"body", "foot"}
        ``body``: the board rides rigidly on the walker's centre (clothing);
        ``foot``: on a foot in a slipper (:mod:`carewatch.sim.foot`: stance,
        heel strike, pitch and roll of the swing, toe-out), and the truth is
        the foot's path and speed.
    gyro : bool
        Also record the board's gyroscope (an IMU board), with 0.01 rad/s of
        noise and an offset of up to 0.03 rad/s per axis; on the body it reads
        ``W = R^T w`` of the trunk (:func:`carewatch.sim.motion.angular_rate`).
    variant : {"classic", "hard"}
        Scenario variant (:data:`carewatch.sim.scenarios.VARIANTS`):
        ``hard`` turns on the spot before every leg, laps ellipses 1–3
        times, sits or lies down straight after walking and wears the board
        at any yaw, tilted up to 20°.
    board : {"pair", "single", "imu"}, optional
        The board kind (default: the pair, or the single board when
        ``n_sensors`` is 1).  ``imu`` is the IMU slipper board
        (:data:`carewatch.signal.boards.IMU`): on the foot (or in clothing with
        ``mount="body"``, its accelerometer at the board centre), with the
        gyroscope, at the part's own rate (unless ``sampling_hz`` says
        otherwise), ±16 g and ±2000 °/s quantised to 16 bits, with offsets of
        up to 40 mg and 0.03 rad/s and ±1 % sensitivity errors;
        ``recording.samples`` are its accelerometer counts and
        ``counts`` all six channels.

    Returns
    -------
    Simulation
        ``recording`` (counts, int16), ``calibration`` and ``truth``.

    Raises
    ------
    carewatch.errors.InputError
        Unknown scenario, gait or variant, or invalid numbers.
    """
    duration_s = DEFAULT_DURATION_S.get(scenario, 60.0) if duration_s is None else float(duration_s)
    if board is not None and board not in BoardKind.__members__.values():
        raise InputError(f"unknown board {board!r}; choose one of {', '.join(BoardKind)}", field="board")
    if board == BoardKind.IMU:
        n_sensors, gyro = 1, True
        sampling_hz = IMU.sampling_hz if sampling_hz is None else sampling_hz
    elif board is not None:
        n_sensors = board_spec(board).accelerometers
    sampling_hz = NOMINAL_SAMPLING_HZ if sampling_hz is None else sampling_hz
    _check(scenario, seed, duration_s, gait, n_sensors, sampling_hz, separation_m, mount, gyro, variant, wear)
    if mount == "foot":
        trunk = False  # the foot model walks its own steps along the body's path (sim.foot)
    setup = prepare(scenario, seed, duration_s, gait, mount_yaw_rad, variant, trunk=trunk, wear=wear)
    board_rng, noise_rng, cal_rng = setup.rngs
    errors = BoardErrors.ideal(n_sensors) if ideal else BoardErrors.draw(n_sensors, board_rng)
    plan, walk, board_mount = setup.plan, setup.gait, setup.mount

    n = int(round(duration_s * sampling_hz))
    t = np.arange(n) / sampling_hz
    samples = np.empty((n, n_sensors, 3), dtype=np.int16)
    speed, x, y, heading = (np.empty(n) for _ in range(4))
    still = np.empty(n, dtype=bool)
    imu = board == BoardKind.IMU
    body_gyro = np.empty((n, 3)) if gyro and mount == "body" else None
    imu_force = np.empty((n, 1, 3)) if imu and mount == "body" else None
    carry = None
    for lo in range(0, n, CHUNK_SAMPLES):
        hi = min(n, lo + CHUNK_SAMPLES)
        kin = evaluate(plan, walk, t[lo:hi])
        if imu_force is not None:  # the IMU's accelerometer sits at the board centre
            imu_force[lo:hi] = specific_force(kin, board_mount, 0.0, 1)
        elif mount == "body":
            force = specific_force(kin, board_mount, separation_m, n_sensors)
            samples[lo:hi] = errors.to_counts(force, noise_rng)
        if body_gyro is not None:
            body_gyro[lo:hi] = angular_rate(kin, board_mount)
        x[lo:hi], y[lo:hi], carry = integrate_path(kin, 1.0 / sampling_hz, carry)
        speed[lo:hi] = kin.ground_speed()
        heading[lo:hi] = (kin.yaw + np.pi) % (2.0 * np.pi) - np.pi
        still[lo:hi] = ~kin.moving

    rate = None
    imu_counts = imu_part = None
    if body_gyro is not None:
        bias = setup.foot_rng.uniform(-FOOT_GYRO_BIAS_RADPS, FOOT_GYRO_BIAS_RADPS, 3)
        rate = body_gyro + bias + noise_rng.normal(0.0, FOOT_GYRO_NOISE_RADPS, body_gyro.shape)
        if imu_force is not None:
            acc = imu_force + noise_rng.normal(0.0, IMU_NOISE_MPS2, (n, 1, 3))
            imu_part = _imu_errors(board_rng)
            imu_counts = IMU.counts_from_si(acc, rate, imu_part)
            samples = imu_counts[:, :3].reshape(n, 1, 3)
            rate = IMU.recording(t, imu_counts, IMU.nominal_calibration(mount="body")).gyro_radps
    if mount == "foot":
        turning = np.abs(np.gradient(np.unwrap(heading), 1.0 / sampling_hz)) > FOOT_TURN_RADPS
        foot = foot_motion_in_chunks(
            t,
            x,
            y,
            heading,
            ~still | turning,
            FootGait.draw(setup.foot_rng),
            separation_m=separation_m,
            sampling_hz=sampling_hz,
            rng=setup.foot_rng,
        )
        samples[:] = errors.to_counts(foot.specific_force_mps2[:, :n_sensors], noise_rng)
        x, y, speed = foot.x, foot.y, foot.speed_mps
        if gyro:
            bias = setup.foot_rng.uniform(-FOOT_GYRO_BIAS_RADPS, FOOT_GYRO_BIAS_RADPS, 3)
            rate = foot.rate_radps + bias + noise_rng.normal(0.0, FOOT_GYRO_NOISE_RADPS, foot.rate_radps.shape)
        if board == BoardKind.IMU:
            assert rate is not None  # the IMU board has its gyroscope
            acc = foot.specific_force_mps2[:, :1] + noise_rng.normal(0.0, IMU_NOISE_MPS2, (n, 1, 3))
            imu_part = _imu_errors(board_rng)
            imu_counts = IMU.counts_from_si(acc, rate, imu_part)
            samples = imu_counts[:, :3].reshape(n, 1, 3)
            rate = IMU.recording(t, imu_counts, IMU.nominal_calibration(mount="foot")).gyro_radps
    pair_m = separation_m if n_sensors == 2 else None
    bouts = find_bouts(speed, still, sampling_hz, plan.labels)
    truth = Truth(
        t=t,
        speed=speed,
        x=x,
        y=y,
        heading_rad=heading,
        still=still,
        bouts=bouts,
        pattern=classify_recording(bouts)[0],
        falls=[float(f) for f in plan.falls if f < duration_s],
        activities=[
            {"type": a["type"], "start": float(a["start"]), "end": float(min(a["end"], duration_s))}
            for a in plan.activities
            if a["start"] < duration_s
        ],
    )
    recording = Recording(
        t=t,
        samples=samples,
        units="counts",
        sampling_hz=sampling_hz,
        source="sim",
        separation_m=pair_m,
        meta={"scenario": scenario, "seed": seed, "gait": gait, "ideal": ideal, "mount": mount, "variant": variant},
        gyro_radps=rate,
    )
    if walk.trunk:
        recording.meta["trunk"] = True
    if wear != "flat":
        recording.meta["wear"] = wear
    if imu_counts is not None and imu_part is not None:
        recording.meta["board"] = BoardKind.IMU.value
        # The admin's accelerometer calibration is as good as the pair's (the wizard's six poses); the
        # gyroscope's offset is left to the rests (the pipelines measure it there), its sensitivity is nominal.
        calibration = replace(
            IMU.nominal_calibration(mount=mount, sampling_hz=sampling_hz),
            zero_counts=imu_part.zero_counts + cal_rng.normal(0.0, CAL_ZERO_ERROR_G * IMU.accel_counts_per_g, 3),
            counts_per_mps2=imu_part.counts_per_mps2 * (1.0 + cal_rng.normal(0.0, CAL_GAIN_ERROR, 3)),
            source="file",
        )
        return Simulation(recording, calibration, truth, BoardKind.IMU, imu_counts)
    if ideal:
        calibration = Calibration(
            errors.zero_counts, errors.counts_per_mps2, 0.0, pair_m, sampling_hz, source="file", mount=mount
        )
    else:
        calibration = replace(errors.calibration(cal_rng, pair_m, sampling_hz), mount=mount)
    kind = BoardKind.PAIR if n_sensors == 2 else BoardKind.SINGLE
    return Simulation(recording=recording, calibration=calibration, truth=truth, board=kind)


IMU_NOISE_MPS2 = 0.012
"""LSM6DSO accelerometer noise density 70 µg/√Hz over a 104 Hz part's ~50 Hz bandwidth: ≈ 0.005 m/s², doubled."""
IMU_ZERO_SPREAD_G = 0.02
"""The part's zero-g offset: ±20 mg typical (datasheet), drawn as one sigma."""
IMU_GAIN_SPREAD = 0.01
"""The part's sensitivity tolerance: ±1 %."""
CAL_ZERO_ERROR_G = 0.002
"""What the wizard leaves of an IMU accelerometer's offset: 2 mg (the pair's 0.3 counts are 1.8 mg)."""


def _imu_errors(rng: np.random.Generator) -> Calibration:
    """The true offsets and sensitivities of one simulated IMU part (the gyroscope's offset is in the rate)."""
    nominal = IMU.nominal_calibration()
    zero = rng.normal(0.0, IMU_ZERO_SPREAD_G * IMU.accel_counts_per_g, 3)
    gain = nominal.counts_per_mps2 * (1.0 + rng.normal(0.0, IMU_GAIN_SPREAD, 3))
    assert nominal.counts_per_radps is not None
    gyro_gain = nominal.counts_per_radps * (1.0 + rng.normal(0.0, IMU_GAIN_SPREAD, 3))
    return replace(nominal, zero_counts=zero, counts_per_mps2=gain, counts_per_radps=gyro_gain)
