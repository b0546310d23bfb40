#!/usr/bin/env python3
"""Peer of our non-rigid ICP (server/src/nicp.rs): trimesh's `registration.nricp_amberg` (Amberg et al. 2007,
the same method) on the same pair of meshes, with settings translated from our `NicpConfig` defaults.

    python3 bench/nricp_peer.py MOVING.obj TEMPLATE.obj [--landmarks L.json] [--active A.json] [--out R.obj]

MOVING is the character mesh to register, TEMPLATE the captured subject's mesh (both mm). The optional
landmarks file is a JSON list of [moving_vertex_index, template_x, template_y, template_z]; the optional
active file lists the moving vertices that take part (a JSON list of indices or of booleans, or indices
separated by white space). Only the triangles with all three vertices active are registered; every other
vertex keeps its position. The registered mesh is written as OBJ (same vertex order and faces as MOVING) and
one markdown row is printed: vertices, active vertices, seconds of `nricp_amberg`, and the mean and largest
distance of the registered active vertices to TEMPLATE (mm). `--header` prints the table header first,
`--json PATH` writes the same numbers as JSON. `--make-example DIR` writes a small synthetic pair (a flat grid
and a bent one, with corner landmarks) to DIR and exits.

Settings. trimesh scales the moving mesh into a unit box (centroid C, bounding-box diagonal S) and weights
each edge of the stiffness term by 1 / its length; ours works in units of the mean edge length h with unit
edge weights. The same cost then needs ws = alpha * (h / S)^2 and trimesh_gamma = gamma * S / h for the
stiffness, wl = beta for the landmarks (our beta_k = landmark_weight * sqrt(alpha_k / alpha_0)), the
distance threshold max_distance_mm / S and eps = tolerance_mm / S. Differences that remain: trimesh weights
matches by cos(normal angle)^wn (default wn 0.5 here) where we reject beyond 60 degrees, it does not reject
matches on the template's boundary, it has no landmark-only first step, and it factors every system afresh
with SciPy's spsolve (SuperLU), one thread. Nothing is asserted; the row is for BENCHMARKS.md.

Needs `pip install "trimesh==5.2.*" scipy rtree` (rtree for trimesh's closest-point queries).
"""

import argparse
import json
import math
import os
import sys
import time

try:
    import numpy as np
except ImportError:
    print("numpy is not installed (pip install numpy); the peer cannot run")
    sys.exit(2)

DEFAULT_STIFFNESS = [100.0, 50.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5]


def read_obj(path):
    """Vertices (n x 3 float64) and triangles (m x 3 int64) of an OBJ file, in file order: polygons become
    fans, `v/vt/vn` keeps the first index, negative indices count from the end."""
    vertices, faces = [], []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                idx = []
                for token in parts[1:]:
                    i = int(token.split("/")[0])
                    idx.append(i - 1 if i > 0 else len(vertices) + i)
                for k in range(1, len(idx) - 1):
                    faces.append([idx[0], idx[k], idx[k + 1]])
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(t) and (t.min() < 0 or t.max() >= len(v)):
        raise SystemExit(f"{path}: a face indexes past the {len(v)} vertices; check the file")
    if not np.all(np.isfinite(v)):
        raise SystemExit(f"{path}: non-finite vertex coordinates; fix the file")
    return v, t


def write_obj(path, vertices, faces):
    with open(path, "w") as f:
        for p in vertices:
            f.write(f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n")
        for t in faces:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def read_active(path, n):
    """A boolean mask of n entries from a JSON list of indices or booleans, or white-space separated indices."""
    with open(path) as f:
        text = f.read()
    try:
        items = json.loads(text)
    except json.JSONDecodeError:
        items = [int(x) for x in text.split()]
    mask = np.zeros(n, dtype=bool)
    if items and all(isinstance(x, bool) for x in items):
        if len(items) != n:
            raise SystemExit(f"{path}: {len(items)} flags for {n} vertices; give one flag per moving vertex")
        mask[:] = items
    else:
        idx = np.asarray(items, dtype=np.int64)
        if len(idx) and (idx.min() < 0 or idx.max() >= n):
            raise SystemExit(f"{path}: an index is outside the {n} moving vertices")
        mask[idx] = True
    return mask


def mean_edge_length(vertices, faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    return float(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean())


def make_example(out_dir):
    """A flat 21 x 21 grid (1 mm) 1 mm above a bent 41 x 41 grid (0.7 mm, z = 0.02 x^2), corner landmarks."""
    os.makedirs(out_dir, exist_ok=True)

    def grid(nx, ny, spacing, origin, f):
        v = [f(origin + i * spacing, origin + j * spacing) for j in range(ny) for i in range(nx)]
        t = []
        for j in range(ny - 1):
            for i in range(nx - 1):
                a = j * nx + i
                t += [[a, a + 1, a + nx + 1], [a, a + nx + 1, a + nx]]
        return np.asarray(v, dtype=np.float64), np.asarray(t, dtype=np.int64)

    tv, tt = grid(41, 41, 0.7, -14.0, lambda x, y: (x, y, 0.02 * x * x))
    mv, mt = grid(21, 21, 1.0, -10.0, lambda x, y: (x, y, 1.0))
    write_obj(os.path.join(out_dir, "peer_template.obj"), tv, tt)
    write_obj(os.path.join(out_dir, "peer_moving.obj"), mv, mt)
    landmarks = [[int(i), float(mv[i, 0]), float(mv[i, 1]), 0.02 * float(mv[i, 0]) ** 2] for i in (0, 20, 420, 440)]
    with open(os.path.join(out_dir, "peer_landmarks.json"), "w") as f:
        json.dump(landmarks, f)
    print(f"wrote peer_moving.obj, peer_template.obj, peer_landmarks.json to {out_dir}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("moving", nargs="?", help="moving (character) mesh, OBJ, mm")
    ap.add_argument("template", nargs="?", help="template (captured subject) mesh, OBJ, mm")
    ap.add_argument("--landmarks", help="JSON list of [moving_vertex_index, x, y, z]")
    ap.add_argument("--active", help="active moving vertices: JSON list of indices or booleans, or indices")
    ap.add_argument("--out", help="registered mesh, OBJ (default bench/out/nricp_peer_registered.obj)")
    ap.add_argument("--stiffness", type=float, nargs="+", default=DEFAULT_STIFFNESS, help="our alphas")
    ap.add_argument("--iterations", type=int, default=3, help="iterations per stiffness (our default 3)")
    ap.add_argument("--landmark-weight", type=float, default=10.0, help="our beta at the first stiffness")
    ap.add_argument("--gamma", type=float, default=1.0, help="our translation weight")
    ap.add_argument("--normal-weight", type=float, default=0.5, help="trimesh's wn (cos^wn weighting)")
    ap.add_argument("--max-distance-mm", type=float, default=10.0)
    ap.add_argument("--tolerance-mm", type=float, default=1e-3)
    ap.add_argument("--label", default=None, help="first cell of the row")
    ap.add_argument("--header", action="store_true", help="print the markdown table header first")
    ap.add_argument("--json", help="also write the numbers as JSON to this path")
    ap.add_argument("--make-example", metavar="DIR", help="write a small synthetic pair to DIR and exit")
    args = ap.parse_args()

    if args.make_example:
        make_example(args.make_example)
        return 0
    if not args.moving or not args.template:
        ap.error("give MOVING.obj and TEMPLATE.obj (or --make-example DIR)")
    try:
        import trimesh
        from trimesh.registration import nricp_amberg
    except ImportError:
        print('trimesh is not installed (pip install "trimesh==5.2.*" scipy rtree); the peer is skipped')
        return 2

    mv, mt = read_obj(args.moving)
    tv, tt = read_obj(args.template)
    active = read_active(args.active, len(mv)) if args.active else np.ones(len(mv), dtype=bool)

    # The registered part: triangles with three active vertices, re-indexed.
    sub_faces = mt[active[mt].all(axis=1)]
    used = np.unique(sub_faces)
    if len(used) == 0:
        raise SystemExit("no triangle has all three vertices active; mark a connected region as active")
    local = -np.ones(len(mv), dtype=np.int64)
    local[used] = np.arange(len(used))
    source = trimesh.Trimesh(mv[used], local[sub_faces], process=False)
    target = trimesh.Trimesh(tv, tt, process=False)

    src_landmarks, tgt_positions = None, None
    if args.landmarks:
        with open(args.landmarks) as f:
            rows = json.load(f)
        keep = [r for r in rows if 0 <= int(r[0]) < len(mv) and local[int(r[0])] >= 0]
        if len(keep) < len(rows):
            print(f"note: {len(rows) - len(keep)} landmarks name vertices outside the registered part; dropped")
        if keep:
            src_landmarks = np.asarray([local[int(r[0])] for r in keep], dtype=np.int64)
            tgt_positions = np.asarray([r[1:4] for r in keep], dtype=np.float64)

    # Our settings in trimesh's units (see the module docstring).
    h = mean_edge_length(source.vertices, source.faces)
    scale = float(source.scale)
    alpha0 = args.stiffness[0]
    steps = []
    for alpha in args.stiffness:
        beta = args.landmark_weight * math.sqrt(alpha / alpha0) if src_landmarks is not None else 0.0
        steps.append([alpha * (h / scale) ** 2, beta, args.normal_weight, args.iterations])

    t0 = time.perf_counter()
    registered = nricp_amberg(
        source,
        target,
        source_landmarks=src_landmarks,
        target_positions=tgt_positions,
        steps=steps,
        eps=args.tolerance_mm / scale,
        gamma=args.gamma * scale / h,
        distance_threshold=args.max_distance_mm / scale,
    )
    seconds = time.perf_counter() - t0

    out_vertices = mv.copy()
    out_vertices[used] = registered
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "nricp_peer_registered.obj")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    write_obj(out, out_vertices, mt)

    _, distance, _ = trimesh.proximity.closest_point(target, registered)
    landmark_rms = float("nan")
    if src_landmarks is not None:
        landmark_rms = float(np.sqrt(np.mean(np.sum((registered[src_landmarks] - tgt_positions) ** 2, axis=1))))
    label = args.label or f"trimesh {trimesh.__version__} nricp_amberg"
    if args.header:
        print("| peer | vertices | active | seconds | mean distance mm | max distance mm | landmark rms mm |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
    print(
        f"| {label} | {len(mv)} | {len(used)} | {seconds:.3f} | {distance.mean():.4f} | {distance.max():.4f} "
        f"| {landmark_rms:.4f} |"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "peer": label,
                    "vertices": len(mv),
                    "active": int(len(used)),
                    "seconds": seconds,
                    "mean_distance_mm": float(distance.mean()),
                    "max_distance_mm": float(distance.max()),
                    "landmark_rms_mm": landmark_rms,
                    "registered_obj": out,
                },
                f,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
