#!/usr/bin/python3
"""Reads hybridmap exports back with independent readers and prints what it found as JSON.

  check_exports.py ply FILE   Open3D triangle mesh + point cloud reader
  check_exports.py pcd FILE   Open3D point cloud reader
  check_exports.py xml FILE   xml.etree for the manifest, Open3D for the side files it names

Run with Debian's /usr/bin/python3 (python3-open3d). Exit status 2 when a reader is missing.
"""
import json
import os
import sys
import xml.etree.ElementTree as ET

try:
    import numpy as np
    import open3d as o3d
except ImportError as e:  # pragma: no cover
    print(f"missing reader: {e} (install python3-open3d: scripts/setup)", file=sys.stderr)
    sys.exit(2)


def bounds(points):
    if len(points) == 0:
        return None
    a = np.asarray(points)
    return {"min": a.min(axis=0).tolist(), "max": a.max(axis=0).tolist()}


def read_ply(path):
    mesh = o3d.io.read_triangle_mesh(path, enable_post_processing=False)
    cloud = o3d.io.read_point_cloud(path)
    return {
        "vertices": len(mesh.vertices),
        "triangles": len(mesh.triangles),
        "has_colours": mesh.has_vertex_colors(),
        "cloud_points": len(cloud.points),
        "bounds": bounds(mesh.vertices),
        "max_index": int(np.asarray(mesh.triangles).max()) if len(mesh.triangles) else -1,
    }


def read_pcd(path):
    cloud = o3d.io.read_point_cloud(path)
    colours = np.asarray(cloud.colors)
    return {
        "points": len(cloud.points),
        "has_colours": cloud.has_colors(),
        "bounds": bounds(cloud.points),
        "distinct_colours": int(len(np.unique(np.round(colours * 255), axis=0))) if len(colours) else 0,
    }


def read_xml(path):
    root = ET.parse(path).getroot()
    base = os.path.dirname(path)
    out = {"root": root.tag, "map": root.get("map"), "version": root.get("version"),
           "layers": {}, "planes": [], "objects": [], "meshes": []}
    for layer in root.find("layers"):
        entry = dict(layer.attrib)
        f = layer.get("file")
        if f:
            full = os.path.join(base, f)
            entry["exists"] = os.path.exists(full)
            if f.endswith(".pcd"):
                entry["read"] = read_pcd(full)
            elif f.endswith(".ply"):
                entry["read"] = read_ply(full)
        out["layers"][layer.get("name")] = entry
    for p in root.find("structure"):
        out["planes"].append({"id": int(p.get("id")), "kind": p.get("kind"),
                              "coefficients": [float(p.get(k)) for k in "abcd"],
                              "points": int(p.get("points")),
                              "outline": len(p.find("outline").text.split(","))})
    for o in root.find("objects"):
        pos, ori, size = o.find("position"), o.find("orientation"), o.find("size")
        model = o.find("model")
        out["objects"].append({
            "id": o.get("id"), "model_id": o.get("model_id"), "class": o.get("class"),
            "confidence": float(o.get("confidence")),
            "position": [float(pos.get(k)) for k in "xyz"],
            "orientation": [float(ori.get(k)) for k in ("qx", "qy", "qz", "qw")],
            "size": [float(size.get(k)) for k in "xyz"],
            "model_exists": model is not None and os.path.exists(os.path.join(base, model.get("vrml"))),
        })
    for m in root.find("meshes"):
        out["meshes"].append({k: int(v) for k, v in m.attrib.items()})
    return out


def main():
    kind, path = sys.argv[1], sys.argv[2]
    reader = {"ply": read_ply, "pcd": read_pcd, "xml": read_xml}[kind]
    print(json.dumps(reader(path)))


if __name__ == "__main__":
    main()
