"""``carewatch bench speed``: pipeline cost for 1 h and 24 h of two-sensor data.

The analysis runs in a child process so its peak memory (``ru_maxrss``) is
its own; the recording is handed over as an int16 ``.npy`` file mapped into
memory, as a worker would read chunks from the database.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIM_HOURS = 1.0
"""The simulated day is this much ``mixed`` activity, tiled (it starts and ends at rest)."""


def _peak_rss_mib() -> float:
    """This process's peak resident memory, MiB.

    ``VmHWM`` belongs to the process's own address space, which ``exec``
    starts anew; ``ru_maxrss`` would carry the parent's peak over a fork.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child(path: str, sampling_hz: float, calibration_json: str, method: str) -> None:
    from carewatch.signal.foot import FOOT_METHOD, FootPipeline
    from carewatch.signal.pipeline import Pipeline
    from carewatch.signal.types import Calibration, Recording

    samples = np.load(path, mmap_mode="r")
    cal = json.loads(calibration_json)
    calibration = Calibration(
        zero_counts=np.array(cal["zero_counts"]),
        counts_per_mps2=np.array(cal["counts_per_mps2"]),
        misalignment_rad=cal["misalignment_rad"],
        separation_m=cal["separation_m"],
        sampling_hz=cal["sampling_hz"],
        mount=cal["mount"],
    )
    n = len(samples)
    recording = Recording(
        t=np.arange(min(n, 2)) / sampling_hz, samples=samples, units="counts", sampling_hz=sampling_hz
    )
    before = _peak_rss_mib()
    started, cpu_started = time.perf_counter(), time.process_time()
    pipeline = FootPipeline() if method == FOOT_METHOD else Pipeline(method=method)
    result = pipeline.run(recording, calibration)
    seconds, cpu_seconds = time.perf_counter() - started, time.process_time() - cpu_started
    print(
        json.dumps(
            {
                "seconds": seconds,
                "cpu_seconds": cpu_seconds,
                "peak_rss_mib": _peak_rss_mib(),
                "rss_before_mib": before,
                "bouts": len(result.bouts),
                "samples": n,
            }
        )
    )


def _make_day(hours: float, seed: int, mount: str) -> tuple[np.ndarray, dict, float]:
    from carewatch.sim import simulate

    sim = simulate("mixed", seed=seed, duration_s=SIM_HOURS * 3600, mount=mount)
    block = sim.recording.samples.astype(np.int16)
    fs = sim.recording.sampling_hz
    n = int(hours * 3600 * fs)
    reps = int(np.ceil(n / len(block)))
    return np.tile(block, (reps, 1, 1))[:n], sim.calibration.to_json(), fs


def run_speed_bench(hours_list=(1.0, 24.0), method: str = "anchored", seed: int = 5, progress=None) -> list[dict]:
    """Time the pipeline on each duration; returns one row per duration.

    ``method`` ``zupt`` times the foot mount (a simulated slipper board), any
    other the body pipeline with that baseline method.
    """
    from carewatch.signal.foot import FOOT_METHOD

    progress = progress or (lambda message: print(message, file=sys.stderr, flush=True))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        day, calibration, fs = _make_day(max(hours_list), seed, "foot" if method == FOOT_METHOD else "body")
        progress(f"simulated {max(hours_list):g} h of data")
        for hours in hours_list:
            path = Path(tmp) / f"rec-{hours:g}h.npy"
            np.save(path, day[: int(hours * 3600 * fs)])
            code = (
                "import sys; from carewatch.bench.speed import _child; "
                "_child(sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4])"
            )
            output = subprocess.run(
                [sys.executable, "-c", code, str(path), str(fs), json.dumps(calibration), method],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            row = json.loads(output.strip().splitlines()[-1])
            row.update(hours=hours, x_real_time=hours * 3600 / row["seconds"], method=method)
            rows.append(row)
            progress(
                f"{hours:g} h: {row['seconds']:.2f} s, {row['x_real_time']:.0f}x real time, peak {row['peak_rss_mib']:.0f} MiB"
            )
    return rows


FOOT_TIME_TARGET = 4.0
"""The slipper pipeline's time for a day over the body pipeline's (issue 25)."""


def format_speed(rows: list[dict]) -> str:
    lines = [
        "| recording | method | samples | seconds | CPU seconds | × real time | seconds per hour of data | peak memory (MiB) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['hours']:g} h | {r['method']} | {r['samples']:,} | {r['seconds']:.2f} | {r['cpu_seconds']:.2f} | "
            f"{r['x_real_time']:,.0f} | {r['seconds'] / r['hours']:.3f} | {r['peak_rss_mib']:.0f} |"
        )
    lines.extend(foot_over_body(rows))
    return "\n".join(lines)


def foot_over_body(rows: list[dict]) -> list[str]:
    """For each length timed with both the slipper (``zupt``) and a body method: the ratio of their times."""
    from carewatch.signal.foot import FOOT_METHOD

    out = []
    for hours in sorted({r["hours"] for r in rows}):
        foot = [r for r in rows if r["hours"] == hours and r["method"] == FOOT_METHOD]
        body = [r for r in rows if r["hours"] == hours and r["method"] != FOOT_METHOD]
        if foot and body:
            f, b = foot[0], body[0]
            out.append(
                f"\n{hours:g} h, slipper over body ({b['method']}): {f['seconds'] / b['seconds']:.1f} × wall, "
                f"{f['cpu_seconds'] / b['cpu_seconds']:.1f} × CPU (target ≤ {FOOT_TIME_TARGET:g} ×; CPU time is "
                f"what the analysis itself costs, wall time also what else runs on the machine)"
            )
    return out
