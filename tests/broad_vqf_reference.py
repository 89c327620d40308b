#!/usr/bin/env python3
"""The per-trial reference for the estimator's BROAD bar: VQF (Laidig & Seel,
"VQF: Highly accurate IMU orientation estimation with bias estimation and
magnetic disturbance rejection", Information Fusion 91, 2023), the best
published filter on BROAD, run with its published implementation and
default parameters (pip install vqf numpy) on every trial in
../shared/data/imu-broad, scored with the same 6D inclination RMSE over the
movement phase as tests/tests/broad.rs. Real-time VQF is causal like the
runtime's filter; offline VQF (forward-backward) is printed for comparison.

    python3 tests/broad_vqf_reference.py
"""
import pathlib
import sys

import numpy as np
from vqf import VQF, offlineVQF

data = pathlib.Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "imu-broad"
if not data.is_dir():
    sys.exit("SKIPPED: ../shared/data/imu-broad is absent")


def inclination_error_deg(q_est, q_truth):
    """2 acos √(w² + z²) of q_est ⊗ q_truth*: the heading-free part."""
    w1, x1, y1, z1 = q_est.T
    w2, x2, y2, z2 = q_truth.T
    x2, y2, z2 = -x2, -y2, -z2
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return np.degrees(2 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0, 1)))


for trial in sorted(p.stem for p in data.glob("*.csv")):
    a = np.genfromtxt(data / f"{trial}.csv", delimiter=",", skip_header=1)
    t, gyr, acc, truth, movement = a[:, 0], np.ascontiguousarray(a[:, 1:4]), np.ascontiguousarray(a[:, 4:7]), a[:, 7:11], a[:, 11] == 1
    ts = float(np.median(np.diff(t)))
    scored = movement & np.all(np.isfinite(truth), axis=1)
    rmse = []
    for q in (VQF(ts).updateBatch(gyr, acc)["quat6D"], offlineVQF(gyr, acc, None, ts)["quat6D"]):
        rmse.append(np.sqrt(np.mean(inclination_error_deg(q[scored], truth[scored]) ** 2)))
    print(f"{trial}: VQF {rmse[0]:.3f}°, offline VQF {rmse[1]:.3f}°")
