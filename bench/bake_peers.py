#!/usr/bin/env python3
"""Peers of the skull depth bake (server/benches/bake.rs): the same projected skull points onto the same texel
centres, interpolated by SciPy (griddata, linear) and by MetPy (natural neighbour, the paper's method).

Run `cargo bench -p gazeskin-server --bench bake` first (it writes bench/out/skull_points.csv and our depths
bench/out/skull_depth_{64,128}.csv), then `python3 bench/bake_peers.py`. Peers that are not installed are
skipped with a notice (`pip install scipy metpy`). MetPy's natural neighbour runs in Python loops and needs
minutes for 1024 x 1024, so it runs on a smaller grid and its 1024 x 1024 time is scaled per query and
labelled as extrapolated. Times are medians of a few runs on one thread, nothing is asserted.
"""

import argparse
import os
import statistics
import sys
import time

try:
    import numpy as np
except ImportError:
    print("numpy is not installed (pip install numpy); no peer can run")
    sys.exit(0)

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "out")


def read_points(path):
    """The projected skull vertices (N x 2 u, N depths) and the map's domain and resolution."""
    meta = {}
    with open(path) as f:
        for line in f:
            if line.startswith("#"):
                parts = line[1:].split()
                if parts and parts[0] in ("domain_min", "domain_max", "resolution"):
                    meta[parts[0]] = [float(v) for v in parts[1:]]
    data = _load_rows(path)
    return data[:, :2], data[:, 2], meta["domain_min"], meta["domain_max"], int(meta["resolution"][0])


def _load_rows(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.startswith("#") or line[:1].isalpha():  # comments and the header row
                continue
            rows.append([float(v) for v in line.split(",")])
    return np.asarray(rows)


def texel_centres(lo, hi, n):
    """Texel centres as gazeskin_shared::texture::TextureInfo::texel_center: row 0 at the top (largest y)."""
    f = (np.arange(n) + 0.5) / n
    xs = lo[0] + f * (hi[0] - lo[0])
    ys = hi[1] - f * (hi[1] - lo[1])
    gx, gy = np.meshgrid(xs, ys)  # gx[j, i], gy[j, i]: row j, column i
    return gx, gy


def median_time(runs, fn):
    times, result = [], None
    for _ in range(runs):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def read_ours(n):
    path = os.path.join(OUT, f"skull_depth_{n}.csv")
    if not os.path.exists(path):
        return None
    return _load_rows(path)[:, 0].reshape(n, n)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", default=os.path.join(OUT, "skull_points.csv"))
    ap.add_argument("--metpy-res", type=int, default=64, help="MetPy grid (texels square), 64 or 128")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    if not os.path.exists(args.points):
        print(f"{args.points} is missing; run `cargo bench -p gazeskin-server --bench bake` first")
        return
    pts, depth, lo, hi, n = read_points(args.points)
    print(f"# Skull depth bake peers: {len(pts)} points, {n} x {n} texel centres, domain {lo} .. {hi}")
    print()
    rows = []
    notes = []

    try:
        import scipy
        from scipy.interpolate import griddata
    except ImportError:
        print("scipy is not installed (pip install scipy): skipping scipy.interpolate.griddata")
        griddata = None
    if griddata is not None:
        gx, gy = texel_centres(lo, hi, n)
        secs, lin = median_time(args.runs, lambda: griddata(pts, depth, (gx, gy), method="linear"))
        rows.append((f"scipy {scipy.__version__} griddata linear", f"{n}", n * n, secs, secs, "measured"))

        def linear_then_nearest():
            z = griddata(pts, depth, (gx, gy), method="linear")
            hole = np.isnan(z)
            z[hole] = griddata(pts, depth, (gx[hole], gy[hole]), method="nearest")
            return z

        secs2, _ = median_time(args.runs, linear_then_nearest)
        rows.append((f"scipy {scipy.__version__} linear + nearest outside hull", f"{n}", n * n, secs2, secs2,
                     "measured"))
        notes.append(f"griddata linear leaves {int(np.isnan(lin).sum())} of {n * n} texels (outside the hull) NaN; "
                     "the second row fills them with the nearest point, as our bake does")

    try:
        import metpy
        from metpy.interpolate import natural_neighbor_to_points
    except ImportError:
        print("metpy is not installed (pip install metpy): skipping metpy natural neighbour")
        natural_neighbor_to_points = None
    if natural_neighbor_to_points is not None:
        m = args.metpy_res
        gx, gy = texel_centres(lo, hi, m)
        xi = np.column_stack([gx.ravel(), gy.ravel()])
        secs, nn = median_time(1, lambda: natural_neighbor_to_points(pts, depth, xi))
        nn = np.asarray(nn, dtype=float).reshape(m, m)
        scaled = secs * (n * n) / (m * m)
        rows.append((f"metpy {metpy.__version__} natural_neighbor_to_points", f"{m}", m * m, secs, scaled,
                     f"extrapolated x{(n * n) // (m * m)} per query"))
        ours = read_ours(m)
        if ours is not None:
            inside = ~np.isnan(nn)
            diff = np.abs(nn[inside] - ours[inside])
            notes.append(f"metpy vs our bake at {m} x {m}: {int(inside.sum())} texels inside the hull, "
                         f"max |difference| {diff.max():.2e} mm, mean {diff.mean():.2e} mm "
                         "(ours is 16-bit quantized: half a step is about 4e-4 mm)")

    print("| peer | grid | queries | median s | ns per query | 1024 x 1024 s | how |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for name, grid, q, secs, full, how in rows:
        print(f"| {name} | {grid} x {grid} | {q} | {secs:.3f} | {secs * 1e9 / q:.0f} | {full:.2f} | {how} |")
    print()
    for note in notes:
        print(f"- {note}")


if __name__ == "__main__":
    main()
