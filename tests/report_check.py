#!/usr/bin/env python3
"""Recomputes a site report from the raw rows of the server's SQLite file, independently
of the server's code, and compares it with the report the server gave.

    python3 tests/report_check.py DB.sqlite3 REPORT.json GAP_S STEP_S CELL_M RANGE_M

Definitions as in site-server/src/reports.rs (and its README): person updates count for
the time to the track's next update (at most GAP_S); a robot's position at an update is
its latest frame at or before it, at most GAP_S old, its velocity the difference to the
frame before (at most GAP_S earlier); near misses are runs of a track's consecutive
updates closer than near_miss_m to a robot, no two more than GAP_S apart; coverage samples
every STEP_S on CELL_M cells of the plan's and zones' bounding box (else the robots'
positions grown by RANGE_M), observed within RANGE_M of a robot's latest position (at
most 2 s old). Exit 1 with the differences if any figure differs by more than 1e-6.
"""

import bisect
import json
import math
import sqlite3
import sys
from collections import defaultdict


def contains(poly, p):
    xs, ys = [v[0] for v in poly], [v[1] for v in poly]
    if not (min(xs) <= p[0] <= max(xs) and min(ys) <= p[1] <= max(ys)):
        return False
    inside = False
    for i, a in enumerate(poly):
        b = poly[(i + 1) % len(poly)]
        if (a[1] > p[1]) != (b[1] > p[1]):
            x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
            if p[0] < x:
                inside = not inside
    return inside


def points(v, out):
    if isinstance(v, list):
        if len(v) >= 2 and all(isinstance(c, (int, float)) for c in v[:2]):
            out.append((float(v[0]), float(v[1])))
        else:
            for x in v:
                points(x, out)
    elif isinstance(v, dict):
        for k in ("coordinates", "features", "geometry", "geometries"):
            if k in v:
                points(v[k], out)


def robots_at(fixes, t, max_age, gap):
    out = []
    for robot, f in sorted(fixes.items()):
        stamps = [x[0] for x in f]
        k = bisect.bisect_right(stamps, t)
        if k == 0 or t - f[k - 1][0] > max_age:
            continue
        now = f[k - 1]
        v = (0.0, 0.0)
        if k >= 2:
            before = f[k - 2]
            dt = now[0] - before[0]
            if 0 < dt <= gap:
                v = ((now[1] - before[1]) * 1e9 / dt, (now[2] - before[2]) * 1e9 / dt)
        out.append((robot, (now[1], now[2]), v))
    return out


def main():
    db, report_path = sys.argv[1], sys.argv[2]
    gap_s, step_s, cell_m, range_m = map(float, sys.argv[3:7])
    report = json.load(open(report_path))
    lo, hi, near_m = report["from_ns"], report["to_ns"], report["near_miss_m"]
    gap = int(gap_s * 1e9)
    c = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    ups = c.execute(
        "SELECT track_id, stamp_ns, x, y, vx, vy FROM site_tracks WHERE stamp_ns BETWEEN ? AND ? AND label = 'person' "
        "ORDER BY track_id, stamp_ns, row", (lo, hi)).fetchall()
    fixes = defaultdict(list)
    for robot, stamp, x, y in c.execute(
            "SELECT robot_id, stamp_ns, x, y FROM frames WHERE stamp_ns BETWEEN ? AND ? ORDER BY robot_id, stamp_ns, run_id, seq",
            (lo - max(gap, 2_000_000_000), hi)):
        fixes[robot].append((stamp, x, y))
    zones = {}
    for zid, spec in c.execute("SELECT id, spec FROM zones"):
        poly = [tuple(p) for p in json.loads(spec)["polygon"]]
        if len(poly) > 3 and poly[0] == poly[-1]:
            poly.pop()
        zones[zid] = poly
    plan = [json.loads(g) for (g,) in c.execute("SELECT geojson FROM site_plan")]

    hours, exposure, people = 0.0, defaultdict(float), set()
    misses, open_ = [], {}
    for i, (track, stamp, x, y, vx, vy) in enumerate(ups):
        people.add(track)
        nxt = ups[i + 1] if i + 1 < len(ups) and ups[i + 1][0] == track else None
        dt = min(nxt[1] - stamp, gap) / 1e9 if nxt else 0.0
        hours += dt / 3600.0
        for zid, poly in zones.items():
            if contains(poly, (x, y)):
                exposure[zid] += dt
        if i == 0 or ups[i - 1][0] != track or stamp - ups[i - 1][1] > gap:
            misses.extend(open_.values())
            open_ = {}
        near = set()
        for robot, r, rv in robots_at(fixes, stamp, gap, gap):
            p = (x - r[0], y - r[1])
            d = math.hypot(*p)
            if not d < near_m:
                continue
            near.add(robot)
            v = (vx - rv[0], vy - rv[1])
            closing = -(p[0] * v[0] + p[1] * v[1]) / d if d > 0 else 0.0
            m = open_.setdefault(robot, {"track_id": track, "robot_id": robot, "start_ns": stamp, "end_ns": stamp,
                                         "closest_m": d, "closest_ns": stamp, "x": x, "y": y, "min_ttc_s": None})
            m["end_ns"] = stamp
            if d < m["closest_m"]:
                m.update(closest_m=d, closest_ns=stamp, x=x, y=y)
            if closing > 0.05:
                t = d / closing
                m["min_ttc_s"] = t if m["min_ttc_s"] is None else min(m["min_ttc_s"], t)
        for robot in [r for r in open_ if r not in near]:
            misses.append(open_.pop(robot))
    misses.extend(open_.values())
    misses.sort(key=lambda m: (m["start_ns"], m["track_id"], m["robot_id"]))

    # Coverage.
    pts = []
    for p in plan:
        points(p, pts)
    for poly in zones.values():
        pts.extend(poly)
    grow = 0.0
    if not pts:
        pts = [(f[1], f[2]) for fs in fixes.values() for f in fs]
        grow = range_m
    mean = ever_share = 0.0
    samples = cells = 0
    if pts:
        x0, y0 = min(p[0] for p in pts) - grow, min(p[1] for p in pts) - grow
        x1, y1 = max(p[0] for p in pts) + grow, max(p[1] for p in pts) + grow
        nx, ny = max(1, math.ceil((x1 - x0) / cell_m)), max(1, math.ceil((y1 - y0) / cell_m))
        cells = nx * ny
        ever, total, t = set(), 0.0, lo
        while t <= hi:
            seen = set()
            for _, r, _ in robots_at(fixes, t, 2_000_000_000, 0):
                for iy in range(ny):
                    for ix in range(nx):
                        cx, cy = x0 + (ix + 0.5) * cell_m, y0 + (iy + 0.5) * cell_m
                        if math.hypot(cx - r[0], cy - r[1]) <= range_m:
                            seen.add((ix, iy))
            total += len(seen) / cells
            ever |= seen
            samples += 1
            t += int(step_s * 1e9)
        mean = total / samples if samples else 0.0
        ever_share = len(ever) / cells

    # Alerts that started in the range, and what was done to them.
    counts = defaultdict(int)
    for kind, aid in c.execute("SELECT kind, id FROM alerts WHERE started_ns BETWEEN ? AND ? AND (ended_ns IS NULL OR ended_ns >= ?)",
                               (lo, hi, lo)):
        counts[kind] += 1
        actions = {a for (a,) in c.execute("SELECT action FROM alert_actions WHERE alert_id = ?", (aid,))}
        counts["acknowledged"] += bool(actions)
        counts["resolved"] += "resolve" in actions

    diffs = []

    def close(name, a, b):
        if a is None or b is None:
            if a is not b:
                diffs.append(f"{name}: server {a}, recomputed {b}")
        elif abs(a - b) > 1e-6 * max(1.0, abs(b)):
            diffs.append(f"{name}: server {a}, recomputed {b}")

    close("worker_hours", report["worker_hours"], hours)
    close("people", report["people"], len(people))
    close("updates", report["updates"], len(ups))
    for z in report["zones"]:
        close(f"exposure {z['id']}", z["exposure_s"], exposure.get(z["id"], 0.0))
    if len(report["near_misses"]) != len(misses):
        diffs.append(f"near misses: server {len(report['near_misses'])}, recomputed {len(misses)}")
    else:
        for k, (a, b) in enumerate(zip(report["near_misses"], misses)):
            for key in ("track_id", "start_ns", "end_ns", "closest_ns"):
                close(f"near miss {k} {key}", a[key], b[key])
            if a["robot_id"] != b["robot_id"]:
                diffs.append(f"near miss {k} robot: {a['robot_id']} vs {b['robot_id']}")
            for key in ("closest_m", "x", "y", "min_ttc_s"):
                close(f"near miss {k} {key}", a[key], b[key])
    cov = report["coverage"]
    close("coverage mean", cov["mean_share"], mean)
    close("coverage ever", cov["ever_share"], ever_share)
    close("coverage samples", cov["samples"], samples)
    close("coverage cells", cov["cells"], cells)
    for kind in ("proximity", "intrusion", "zone_proximity", "acknowledged", "resolved"):
        close(f"alerts {kind}", report["alerts"][kind], counts[kind])
    if diffs:
        print("report differs from the raw rows:\n  " + "\n  ".join(diffs))
        sys.exit(1)
    print(f"report agrees with the raw rows: {len(ups)} updates, {len(misses)} near misses, {len(zones)} zones, "
          f"{samples} coverage samples, {hours:.4f} worker-hours")


if __name__ == "__main__":
    main()
