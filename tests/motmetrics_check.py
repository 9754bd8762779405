#!/usr/bin/env python3
"""Recomputes `robot-agent eval --out DIR`'s tracking metrics from its MOTChallenge files
with py-motmetrics (an outside implementation) and fails if they disagree with
DIR/metrics.json. `site-server eval --out` writes the same files for the site's tracks
(mode `site`) and for each robot's alone in the site frame (modes `robot-1`, `robot-2`, ...).

Usage: python3 tests/motmetrics_check.py DIR [MODE ...]   (default: lidar_only fusion)
Needs: pip install motmetrics scipy
Workers hidden from the robot (gt conf 0) are "don't care": an estimate matched to one
is dropped before scoring, as robot-agent's own scorer does.
"""
import collections
import json
import sys

import motmetrics as mm
import numpy as np
from scipy.optimize import linear_sum_assignment

THRESHOLD_M = 1.0


def load(path):
    rows = collections.defaultdict(list)
    with open(path) as f:
        for line in f:
            c = line.strip().split(",")
            rows[int(c[0])].append((int(c[1]), float(c[6]), float(c[7]), float(c[8])))
    return rows


def drop_dont_care(gt, tracks):
    if not tracks or all(g[1] > 0 for g in gt):
        return tracks
    cost = np.array([[np.hypot(g[2] - t[2], g[3] - t[3]) for t in tracks] for g in gt])
    cost = np.where(cost <= THRESHOLD_M, cost, 1e6)
    rows, cols = linear_sum_assignment(cost)
    drop = {c for r, c in zip(rows, cols) if cost[r, c] < 1e6 and gt[r][1] == 0}
    return [t for k, t in enumerate(tracks) if k not in drop]


def main():
    out = sys.argv[1]
    ours = json.load(open(f"{out}/metrics.json"))
    gt = load(f"{out}/mot/gt.txt")
    failures = 0
    for mode in sys.argv[2:] or ("lidar_only", "fusion"):
        tracks = load(f"{out}/mot/{mode}.txt")
        acc = mm.MOTAccumulator(auto_id=True)
        for frame in sorted(set(gt) | set(tracks)):
            g = gt.get(frame, [])
            t = drop_dont_care(g, tracks.get(frame, []))
            visible = [x for x in g if x[1] > 0]
            G = np.array([[x[2], x[3]] for x in visible]).reshape(-1, 2)
            T = np.array([[x[2], x[3]] for x in t]).reshape(-1, 2)
            dist = np.sqrt(mm.distances.norm2squared_matrix(G, T, max_d2=THRESHOLD_M**2))
            acc.update([x[0] for x in visible], [x[0] for x in t], dist)
        s = mm.metrics.create().compute(
            acc, metrics=["mota", "idf1", "num_switches", "num_false_positives", "num_misses", "motp"], name=mode
        )
        theirs = {
            "mota": float(s["mota"].iloc[0]),
            "idf1": float(s["idf1"].iloc[0]),
            "id_switches": int(s["num_switches"].iloc[0]),
            "false_positives": int(s["num_false_positives"].iloc[0]),
            "misses": int(s["num_misses"].iloc[0]),
            # MOTP of a run with no match is NaN in py-motmetrics, 0 in robot-agent.
            "mean_position_error_m": float(np.nan_to_num(s["motp"].iloc[0], nan=0.0)),
        }
        # `site-server eval`: robot-K's figures are the K-th of per_robot_on_site.
        if mode.startswith("robot-"):
            mine_all = ours["per_robot_on_site"][int(mode.split("-")[1]) - 1]
        else:
            mine_all = ours[mode]
        for key, value in theirs.items():
            mine = mine_all[key]
            ok = abs(mine - value) < 1e-6 if isinstance(value, float) else mine == value
            print(f"{mode:>10} {key:<22} robot-agent {mine:<12.6g} py-motmetrics {value:<12.6g} {'ok' if ok else 'MISMATCH'}")
            failures += not ok
    if failures:
        print(f"{failures} metrics disagree")
        sys.exit(1)
    print(f"py-motmetrics agrees with {out}/metrics.json")


if __name__ == "__main__":
    main()
