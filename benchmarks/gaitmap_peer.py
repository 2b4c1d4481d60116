#!/usr/bin/env python3
"""The peer of ``carewatch bench foot``: gaitmap's ZUPT Kalman filter (RtsKalman, default parameters).

gaitmap pins numpy < 2.1 and brings numba/llvmlite/pandas/scikit-learn (about 600 MB), so it cannot share
CareWatch's environment; it runs in a venv of its own and answers in JSON:

    python3 -m venv /tmp/gaitmap-venv && /tmp/gaitmap-venv/bin/pip install gaitmap==2.6.0
    carewatch bench foot --gaitmap-python /tmp/gaitmap-venv/bin/python

Input (argv): the foot data folder and the recording names.  Output (stdout): one JSON object mapping each
name to ``{"t": [...], "x": [...], "y": [...]}`` (s, m) at the recording's own rate.
Conventions: gaitmap wants the gyroscope in deg/s and gravity on +z (as the files are); the wrapper
RegionLevelTrajectory gravity-aligns the start.
"""

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from gaitmap.trajectory_reconstruction import RegionLevelTrajectory, RtsKalman
from gaitmap.utils.consts import SF_COLS, SF_GYR


def main() -> None:
    root, names = Path(sys.argv[1]), sys.argv[2:]
    index = {entry["name"]: entry for entry in json.loads((root / "index.json").read_text())}
    out = {}
    for name in names:
        imu = pd.read_csv(root / f"{name}.imu.csv.gz")
        fs = float(index[name]["sampling_hz"])
        data = pd.DataFrame(imu[["ax", "ay", "az", "gx", "gy", "gz"]].to_numpy(), columns=SF_COLS)
        data[SF_GYR] = np.rad2deg(data[SF_GYR])
        roi = pd.DataFrame({"roi_id": [0], "start": [0], "end": [len(data)]})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            trajectory = RegionLevelTrajectory(ori_method=None, pos_method=None, trajectory_method=RtsKalman())
            position = trajectory.estimate(data, regions_of_interest=roi, sampling_rate_hz=fs).position_.loc[0]
        xy = position[["pos_x", "pos_y"]].to_numpy()
        t = float(imu["t"].iloc[0]) + np.arange(len(xy)) / fs
        out[name] = {"t": t.round(4).tolist(), "x": xy[:, 0].round(4).tolist(), "y": xy[:, 1].round(4).tolist()}
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
