#!/usr/bin/python3
"""Counts the trail moving things leave in a map (bench/trail_bench.sh; not in ctest).

trail_count.py FLEET_DIR MAP.ply [--objects OBJECTS.json] [--margin M]

FLEET_DIR: a `hybridmap simulate --fleet ... --people` output (robot_K/ run directories) or one
run directory. The swept volumes are every person's cylinder (people.json: radius, height) and
every other robot's box (robots.json: size, yaw) at each scan's stamp, widened by --margin
(5 cm), from 5 cm above the floor (the floor under them is static). A map point (MAP.ply, LOD 0,
`hybridmap map export --lod 0`) inside them is a trail point unless it lies within --margin of a
static surface's point of the simulation's truth (labels/*.labels of every scan, not a person nor
a robot, placed by groundtruth.txt ∘ extrinsic.txt): a desk a person walked past stays static.
static_points: the map points within --margin of a static surface (what clearing must keep).
With --objects (`hybridmap objects --json`), the recognised objects are matched to the truth
(objects.json: same model within 0.3 m). Prints one JSON object.
"""
import argparse
import glob
import json
import os
import struct
import sys

import numpy as np
from scipy.spatial import cKDTree


def read_pcd(path):
    with open(path, "rb") as f:
        fields, count, data_kind = [], 0, None
        while True:
            line = f.readline().decode("ascii").strip()
            key, _, rest = line.partition(" ")
            if key == "FIELDS":
                fields = rest.split()
            elif key == "POINTS":
                count = int(rest)
            elif key == "DATA":
                data_kind = rest
                break
        if data_kind != "binary":
            raise SystemExit(f"{path}: only binary PCD is read")
        raw = np.frombuffer(f.read(count * 4 * len(fields)), dtype="<f4").reshape(count, len(fields))
    return raw[:, [fields.index("x"), fields.index("y"), fields.index("z")]].astype(np.float64)


def read_ply(path):
    with open(path, "rb") as f:
        props, count, fmt = [], 0, None
        while True:
            line = f.readline().decode("ascii").strip()
            parts = line.split()
            if parts[0] == "format":
                fmt = parts[1]
            elif parts[0] == "element" and parts[1] == "vertex":
                count = int(parts[2])
            elif parts[0] == "property" and count and len(props) >= 0:
                props.append((parts[1], parts[2]))
            elif parts[0] == "end_header":
                break
        sizes = {"float": "f4", "float32": "f4", "double": "f8", "uchar": "u1", "uint8": "u1",
                 "int": "i4", "uint": "u4", "short": "i2", "ushort": "u2"}
        if fmt == "ascii":
            rows = np.loadtxt(f, max_rows=count, ndmin=2)
            names = [p[1] for p in props]
            return rows[:, [names.index("x"), names.index("y"), names.index("z")]]
        endian = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(name, endian + sizes[kind]) for kind, name in props])
        data = np.frombuffer(f.read(count * dtype.itemsize), dtype=dtype, count=count)
    return np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)


def quat_matrix(qx, qy, qz, qw):
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def pose(values):
    t = np.array(values[0:3])
    return quat_matrix(*values[3:7]), t


def numbers(path):
    """The rows of numbers of a text file, without comments."""
    return [[float(v) for v in line.split()] for line in open(path)
            if line.strip() and not line.lstrip().startswith("#")]


def run_dirs(root):
    if os.path.exists(os.path.join(root, "groundtruth.txt")):
        return [root]
    return sorted(d for d in glob.glob(os.path.join(root, "robot_*")) if os.path.isdir(d))


def static_truth(run, margin):
    """Points of static surfaces in the map frame, and the count of moving things' points.

    A point is a moving thing's when its label names a person or a robot, or when it lies inside
    a person's or another robot's volume at its own scan's stamp (the simulator labels many of a
    person's points `structure`: 1 of 5 scans of the twin rooms' branch labelled it right)."""
    names = json.load(open(os.path.join(run, "labels", "surfaces.json")))["surfaces"]
    moving = np.array([n.startswith("person") or n.startswith("robot:") for n in names])
    er, et = pose(numbers(os.path.join(run, "extrinsic.txt"))[0])
    truth = [row[1:] for row in numbers(os.path.join(run, "groundtruth.txt"))]
    scans = sorted(glob.glob(os.path.join(run, "scan_*.pcd")))
    static, n_moving = [], 0
    for k, (scan, gt) in enumerate(zip(scans, truth)):
        labels = np.fromfile(os.path.join(run, "labels", os.path.basename(scan)[:-4] + ".labels"),
                             dtype="<i4")
        p = read_pcd(scan)
        r, t = pose(gt)
        p = (p @ er.T + et) @ r.T + t
        valid = labels >= 0
        is_moving = np.zeros(len(labels), dtype=bool)
        is_moving[valid] = moving[labels[valid]]
        is_moving |= in_volumes(p, [run], margin, stamp=k)
        n_moving += int(is_moving.sum())
        keep = valid & ~is_moving
        static.append(np.round(p[keep] / 0.02) * 0.02)  # 2 cm, enough for a 5 cm test
    return np.unique(np.concatenate(static), axis=0), n_moving


def in_volumes(points, runs, margin, stamp=None):
    """Inside any volume at any stamp of the runs' tracks (only at index `stamp` when given)."""
    inside = np.zeros(len(points), dtype=bool)
    xy, z = points[:, :2], points[:, 2]
    for run in runs:
        people = os.path.join(run, "people.json")
        for person in json.load(open(people)) if os.path.exists(people) else []:
            r = person["radius_m"] + margin
            up = (z > 0.05) & (z < person["height_m"] + margin)
            for s in track(person, stamp):
                inside |= up & (np.sum((xy - [s["x"], s["y"]]) ** 2, axis=1) < r * r)
        robots = os.path.join(run, "robots.json")
        for robot in json.load(open(robots)) if os.path.exists(robots) else []:
            sx, sy, sz = robot["size_m"]
            up = (z > 0.05) & (z < sz + margin)
            for s in track(robot, stamp):
                c, si = np.cos(s["yaw"]), np.sin(s["yaw"])
                d = xy - [s["x"], s["y"]]
                lx, ly = d[:, 0] * c + d[:, 1] * si, -d[:, 0] * si + d[:, 1] * c
                inside |= up & (np.abs(lx) < sx / 2 + margin) & (np.abs(ly) < sy / 2 + margin)
    return inside


def track(thing, stamp):
    return thing["track"] if stamp is None else thing["track"][stamp:stamp + 1]


def score_objects(found_path, runs):
    truth = json.load(open(os.path.join(runs[0], "objects.json")))
    truth = [o for o in truth if o.get("in_library")]
    found = json.load(open(found_path))
    found = found.get("objects", found) if isinstance(found, dict) else found
    matched, names = 0, []
    for t in truth:
        tp = np.array([t["pose"]["x"], t["pose"]["y"]])
        for f in found:
            fp = f.get("pose", f)
            model = f.get("model_id", f.get("model", ""))
            if model == t["model_id"] and np.hypot(fp["x"] - tp[0], fp["y"] - tp[1]) < 0.3:
                matched += 1
                names.append(t["id"])
                break
    return {"library_objects": len(truth), "recognised": matched, "found": len(found),
            "recognised_ids": names}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet_dir")
    ap.add_argument("map_ply")
    ap.add_argument("--objects")
    ap.add_argument("--margin", type=float, default=0.05)
    a = ap.parse_args()
    runs = run_dirs(a.fleet_dir)
    static, n_moving = [], 0
    for run in runs:
        s, m = static_truth(run, a.margin)
        static.append(s)
        n_moving += m
    tree = cKDTree(np.unique(np.concatenate(static), axis=0))
    points = read_ply(a.map_ply)
    inside = in_volumes(points, runs, a.margin)
    near_static = np.zeros(len(points), dtype=bool)
    if inside.any():
        dist, _ = tree.query(points[inside], distance_upper_bound=a.margin)
        near_static[np.flatnonzero(inside)] = np.isfinite(dist)
    dist, _ = tree.query(points, distance_upper_bound=a.margin)
    out = {"map_points": int(len(points)), "in_swept_volumes": int(inside.sum()),
           "trail_points": int((inside & ~near_static).sum()),
           "static_points": int(np.isfinite(dist).sum()),
           "moving_points_in_scans": n_moving}
    if a.objects:
        out["objects"] = score_objects(a.objects, runs)
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
