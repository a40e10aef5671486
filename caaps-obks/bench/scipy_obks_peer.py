#!/usr/bin/env python3
"""SciPy peer of the OBKS settle: the same residual (geometry, contact map,
bilinear interpolation, box) solved by scipy.optimize.least_squares(method='trf',
bounds=...) from the same plane-fit start, timed per query.

Setup and run (from the workspace root):

    python3 -m venv ../obks-venv && ../obks-venv/bin/pip install numpy scipy
    cargo run --release -p caaps-obks --example export_peer_case -- /tmp/obks_peer_case.json
    ../obks-venv/bin/python caaps-obks/bench/scipy_obks_peer.py /tmp/obks_peer_case.json
"""
import json
import math
import sys
import time

import numpy as np
from scipy.optimize import least_squares


def load(path):
    with open(path) as f:
        return json.load(f)


class Settle:
    def __init__(self, case):
        self.res = case["resolution"]
        self.nx, self.ny = case["nx"], case["ny"]
        self.h = np.asarray(case["contact"], dtype=float).reshape(self.ny, self.nx)
        self.rw = case["wheel_radius"]
        self.p = np.asarray(case["rocker_pivot"], dtype=float)
        self.b = np.asarray(case["bogie_pivot"], dtype=float)
        self.w = np.asarray(case["wheels"], dtype=float)

    def height(self, x, y):
        fx, fy = x / self.res, y / self.res
        if not (0.0 <= x <= (self.nx - 1) * self.res and 0.0 <= y <= (self.ny - 1) * self.res):
            raise ValueError("off map")
        ix = min(int(math.floor(fx)), self.nx - 2)
        iy = min(int(math.floor(fy)), self.ny - 2)
        tx, ty = fx - ix, fy - iy
        h = self.h
        a = h[iy, ix] + tx * (h[iy, ix + 1] - h[iy, ix])
        b = h[iy + 1, ix] + tx * (h[iy + 1, ix + 1] - h[iy + 1, ix])
        return a + ty * (b - a)

    @staticmethod
    def ry(t, v):
        c, s = math.cos(t), math.sin(t)
        return np.array([c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]])

    def residuals(self, u, x, y, yaw):
        z, roll, pitch, delta, bl, br = u
        cy, sy = math.cos(yaw), math.sin(yaw)
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
        ryp = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
        rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
        rot = rz @ ryp @ rx
        t = np.array([x, y, z])
        r = np.empty(6)
        for i in range(6):
            sigma, beta = (1.0, bl) if i < 3 else (-1.0, br)
            m = np.array([1.0, sigma, 1.0])
            p, w = self.p * m, self.w[i % 3] * m
            if i % 3 == 0:
                q = p + self.ry(sigma * delta, w - p)
            else:
                b = self.b * m
                q = p + self.ry(sigma * delta, (b - p) + self.ry(beta, w - b))
            c = t + rot @ q
            r[i] = c[2] - self.rw - self.height(c[0], c[1])
        return r


def main():
    case = load(sys.argv[1] if len(sys.argv) > 1 else "obks_peer_case.json")
    s = Settle(case)
    times, agree, conv = [], 0, 0
    for q in case["queries"]:
        lo, hi = np.asarray(q["lo"]), np.asarray(q["hi"])
        u0 = np.clip(np.asarray(q["u0"]), lo, hi)
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            sol = least_squares(s.residuals, u0, bounds=(lo, hi), method="trf",
                                args=(q["x"], q["y"], q["yaw"]))
            best = min(best, time.perf_counter() - t0)
        times.append(best)
        if np.max(np.abs(sol.fun)) < case["tolerance"]:
            conv += 1
            if q["converged_rust"] and np.max(np.abs(sol.x - np.asarray(q["u_rust"]))) < 0.02:
                agree += 1
    med = float(np.median(times)) * 1e6
    rust = case["rust_median_us"]
    print(f"queries {len(times)}; scipy converged {conv}; agree with Rust (|du| < 0.02) {agree}")
    print(f"scipy least_squares(trf) median per query: {med:.1f} us")
    print(f"rust OBKS settle median per query:         {rust:.2f} us")
    print(f"ratio scipy / rust: {med / rust:.0f}x")


if __name__ == "__main__":
    main()
