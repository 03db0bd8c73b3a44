"""How well does the Husky bag determine its IMU's mount about the up axis? (docs/real-data.md)

Three looks at the angle by which the IMU's horizontal axes are turned about its up axis from
the nominal mount of the bag's README (roll +90°, yaw −90°, i.e. R_base←imu = Rz(−90°)·Rx(90°)):

1. ``roamfree calibrate`` with ``examples/husky.yaml`` and variants of it (noise scale,
   averaging, half of the bag), each printing δθ of ``q = q_nominal ⊗ exp(δθ)`` about the
   IMU's axes (y is up) with the information matrix's 1σ (``--calibrations``; ~1 min each);
2. a regression independent of roamfree: the accelerometer's horizontal specific force
   (1 s box averages, its mean removed, which removes gravity's share along the up axis and
   any constant bias) against the base's acceleration predicted from the odometry's v and ω
   (dv/dt forward, v·ω lateral, with the lever arm's ω² and dω/dt terms), both expressed about
   the gyro's up axis (the principal axis of the rates above 0.2 rad/s); the angle is the
   Procrustes angle atan2(Σ p×m·u, Σ p·m), its spread from a bootstrap over 20 s blocks;
3. the IMU's own orientation output: the heading of the base's forward axis it implies
   (through the nominal mount) against the GPS course over straight 4 s stretches.

Run: ``python bench/husky_mount.py [--data DIR] [--calibrations]``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pymap3d
import yaml
from roamfree.api import rpy_degrees_to_quaternion
from roamfree.commands.split_check import _rotation_difference_deg
from roamfree.quaternions import quat_to_rot

HERE = Path(__file__).resolve().parent
FOLDER = Path("robot_localization_bags") / "husky_test1"
LEVER = np.array([0.0, -0.3, 0.52])  # base_link → imu_link (README)
VARIANTS = {
    "as shipped": ({}, []),
    "accelerometer variance x4": ({"Acc": {"covariance": {"variance_scale": 4.0}}}, []),
    "accelerometer variance x64": ({"Acc": {"covariance": {"variance_scale": 64.0}}}, []),
    "every sensor averaged over 1 s": ({s: {"average": {"period": 1.0}} for s in ("Odo", "Gyro", "Acc")}, []),
    "first 200 s": ({}, ["--duration", "200"]),
    "from 195 s on": ({}, ["--start", "195"]),
}


#: R_base←imu of the README's nominal mount (roll +90°, yaw −90°)
NOMINAL = quat_to_rot(rpy_degrees_to_quaternion(90.0, 0.0, -90.0))


def box_average(t, x, period):
    """x averaged over [t − period/2, t + period/2] (from the running sum of x·dt)."""
    c = np.concatenate([[0.0], np.cumsum(x[1:] * np.diff(t))])
    return (np.interp(t + period / 2, t, c) - np.interp(t - period / 2, t, c)) / period


def load(folder: Path):
    imu = np.genfromtxt(folder / "imu_data.csv", delimiter=",", names=True)
    odo = np.genfromtxt(folder / "husky_velocity_controller_odom.csv", delimiter=",", names=True)
    fix = np.genfromtxt(folder / "fix.csv", delimiter=",", names=True)
    return imu, odo, fix


def up_axis(imu) -> np.ndarray:
    w = np.stack([imu["wx_rad_s"], imu["wy_rad_s"], imu["wz_rad_s"]], axis=1)
    u = np.linalg.svd(w[np.abs(w).max(axis=1) > 0.2], full_matrices=False)[2][0]
    return u * np.sign(u @ NOMINAL.T @ np.array([0.0, 0.0, 1.0]))


def regression(imu, odo, period: float, rng) -> tuple[float, float]:
    t0 = odo["stamp_s"][0]
    ti, to = imu["stamp_s"] - t0, odo["stamp_s"] - t0
    v = box_average(ti, np.interp(ti, to, odo["vx_m_s"]), period)
    w = box_average(ti, np.interp(ti, to, odo["wz_rad_s"]), period)
    dv, dw = np.gradient(v, ti), np.gradient(w, ti)
    a_base = np.stack([dv - w**2 * LEVER[0] - dw * LEVER[1], v * w + dw * LEVER[0] - w**2 * LEVER[1], 0 * v], axis=1)
    f = np.stack([box_average(ti, imu[c], period) for c in ("ax_m_s2", "ay_m_s2", "az_m_s2")], axis=1)
    u = up_axis(imu)
    keep = (ti > 2) & (ti < ti[-1] - 2)
    p, m = (a_base @ NOMINAL)[keep], f[keep]  # base acceleration in the nominal IMU frame; measured
    p, m = p - p.mean(0), m - m.mean(0)
    p, m = p - np.outer(p @ u, u), m - np.outer(m @ u, u)

    def angle(i):
        return np.degrees(np.arctan2(np.sum(np.cross(p[i], m[i]) @ u), np.sum(p[i] * m[i])))

    blocks = (ti[keep] // 20).astype(int)
    ids = np.unique(blocks)
    members = [np.flatnonzero(blocks == b) for b in ids]
    boot = [angle(np.concatenate([members[j] for j in rng.integers(0, len(ids), len(ids))])) for _ in range(300)]
    return angle(np.arange(len(p))), float(np.std(boot))


def imu_heading_vs_course(imu, odo, fix) -> tuple[int, float, float]:
    t0 = odo["stamp_s"][0]
    ti, to, tf = imu["stamp_s"] - t0, odo["stamp_s"] - t0, fix["stamp_s"] - t0
    e, n, _ = pymap3d.geodetic2enu(fix["latitude_deg"], fix["longitude_deg"], 0 * tf,
                                   fix["latitude_deg"][0], fix["longitude_deg"][0], 0.0)  # fmt: skip
    q = np.stack([imu["qw"], imu["qx"], imu["qy"], imu["qz"]], axis=1)
    r_world_base = quat_to_rot(q) @ NOMINAL.T
    heading = np.arctan2(r_world_base[:, 1, 0], r_world_base[:, 0, 0])
    wz = np.interp(ti, to, odo["wz_rad_s"])
    offsets = []
    for k in range(len(tf)):
        j = np.searchsorted(tf, tf[k] + 4.0)
        if j >= len(tf):
            break
        inside = (ti > tf[k]) & (ti < tf[j])
        if np.hypot(e[j] - e[k], n[j] - n[k]) < 3 or not inside.any() or np.abs(wz[inside]).max() > 0.05:
            continue
        course = np.arctan2(n[j] - n[k], e[j] - e[k])
        offsets.append(np.angle(np.mean(np.exp(1j * heading[inside])) * np.exp(-1j * course)))
    offsets = np.degrees(offsets)
    return len(offsets), float(np.median(offsets)), float(np.std(offsets))


def merge(into: dict, change: dict) -> None:
    for k, v in change.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            merge(into[k], v)
        else:
            into[k] = v


def calibrations(bag: Path) -> None:
    base = yaml.safe_load((HERE.parent / "examples" / "husky.yaml").read_text())
    print("\n| run | δθ about the IMU's x, y (up), z (°) | 1σ (°) |\n|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (change, argv) in VARIANTS.items():
            config = copy.deepcopy(base)
            merge(config["sensors"], change)
            path = Path(tmp) / "husky.yaml"
            path.write_text(yaml.safe_dump(config))
            out = Path(tmp) / "out"
            cmd = [sys.executable, "-m", "roamfree", "calibrate", str(path), str(bag), "--out", str(out), "--quiet",
                   "--no-report", *argv]  # fmt: skip
            subprocess.run(cmd, check=True, capture_output=True)
            s = json.loads((out / "summary.json").read_text())
            mount = next(p for p in s["parameters"] if p["name"] == "Gyro_misalignment")
            delta = _rotation_difference_deg(rpy_degrees_to_quaternion(90, 0, -90), mount["quaternion"])
            print(
                f"| {name} | {', '.join(f'{d:.2f}' for d in delta)} | {', '.join(f'{x:.2f}' for x in mount['sigma'])} |"
            )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=os.environ.get("ROAMFREE_DATA", str(HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--calibrations", action="store_true", help="also run roamfree calibrate on the variants")
    args = ap.parse_args(argv)
    folder = Path(args.data) / FOLDER
    if not folder.is_dir():
        raise SystemExit(f"the Husky data is not at {folder}: give --data or $ROAMFREE_DATA")
    imu, odo, fix = load(folder)
    u = up_axis(imu)
    print(f"gyro up axis vs the nominal mount's: {np.degrees(np.arccos(u @ NOMINAL.T @ [0, 0, 1.0])):.2f}°")
    rng = np.random.default_rng(0)
    print("\n| averaging (s) | angle about up from the nominal (°) | block-bootstrap spread (°) |\n|---|---|---|")
    for period in (0.5, 1.0, 2.0, 4.0):
        angle, spread = regression(imu, odo, period, rng)
        print(f"| {period:g} | {angle:.2f} | {spread:.2f} |")
    count, median, spread = imu_heading_vs_course(imu, odo, fix)
    print(f"\nIMU orientation heading − GPS course over {count} straight 4 s stretches: median {median:.1f}°, "
          f"spread {spread:.1f}°")  # fmt: skip
    if args.calibrations:
        calibrations(folder / "test1.bag")


if __name__ == "__main__":
    main()
