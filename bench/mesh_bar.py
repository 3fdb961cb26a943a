#!/usr/bin/env python3
"""The bar of issue 28 (meshes people use), rerunnable: docs/mesh.md.

lego: `nerfc export mesh --model LEGO --out DIR/lego.glb` with the defaults; reports its triangles,
its size, the glTF validator's errors and warnings, and, rendered by three.js in headless Chromium
at the first N test cameras of lego_400 (transforms_test.json), the silhouette IoU against the
alpha masks (alpha > 0.5 both) and the PSNR against the test images on white.

cup: `nerfc export mesh --model CUP --out DIR/cup.ply` with the defaults; reports the median
distance from COLMAP's sparse points (sparse/0/points3D.bin) inside the mesh's box to the mesh,
as a fraction of the camera radius (the training cameras' mean distance from the scene centre,
as `nerfc info` prints it), and the share of its triangles in pieces (welded by position) smaller than 1% of
the mesh.

Usage: bench/mesh_bar.py --nerfc build/nerfc [--lego MODEL] [--cup MODEL] [--data DIR]
       [--out DIR] [--views N] [--skip-export]
NRF_MESH_BAR_ARGS="--resolution 384 ..." adds export options to the lego export (experiments).
Prints one JSON object with every figure; exits 1 when a bar line is missed."""
import argparse
import json
import math
import re
import os
import struct
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import mesh_browser as MB  # noqa: E402

ENV = dict(os.environ, OMP_WAIT_POLICY="passive")


def export(nerfc, model, out, extra=()):
    if os.path.basename(out).startswith("lego"):
        extra = list(extra) + os.environ.get("NRF_MESH_BAR_ARGS", "").split()
    t0 = time.time()
    r = subprocess.run([nerfc, "export", "mesh", "--model", model, "--out", out] + list(extra),
                       capture_output=True, text=True, env=ENV)
    sys.stderr.write(r.stderr)
    if r.returncode != 0:
        raise SystemExit("export failed (%d)" % r.returncode)
    return time.time() - t0


def lego_bar(a, res):
    glb = os.path.join(a.out, "lego.glb")
    if not a.skip_export:
        res["lego_export_seconds"] = round(export(a.nerfc, a.lego, glb), 1)
    res["lego_triangles"] = MB.glb_triangles(glb)
    res["lego_mb"] = round(os.path.getsize(glb) / 1e6, 2)
    v = MB.validate(glb)
    res["lego_validator_errors"], res["lego_validator_warnings"] = v["numErrors"], v["numWarnings"]
    if v["numErrors"] or v["numWarnings"]:
        res["lego_validator_messages"] = v["messages"][:5]
    data = os.path.join(a.data, "lego_400")
    with open(os.path.join(data, "transforms_test.json")) as f:
        meta = json.load(f)
    fov = math.degrees(meta["camera_angle_x"])
    R = np.eye(4)
    R[:3, :3] = MB.gltf_axes((0, 0, 1))  # Blender data: frame identity, +z up
    ious, psnrs = [], []
    with MB.Browser(glb) as b:
        for fr in meta["frames"][:a.views]:
            gt = MB.read_png_rgba(os.path.join(data, fr["file_path"] + ".png"))
            h, w = gt.shape[:2]
            c2w = R @ np.asarray(fr["transform_matrix"], dtype=np.float64)
            img = b.render(c2w, fov, w, h)
            iou, p = MB.score(img, gt)
            ious.append(iou)
            psnrs.append(p)
            if a.save:
                np.save(os.path.join(a.out, "view_%02d.npy" % len(ious)), img)
        errs = b.errors()
    res["lego_iou_mean"] = round(float(np.mean(ious)), 4)
    res["lego_iou_min"] = round(float(np.min(ious)), 4)
    res["lego_psnr_mean"] = round(float(np.mean(psnrs)), 2)
    res["lego_psnr_min"] = round(float(np.min(psnrs)), 2)
    res["lego_per_view"] = [[round(i, 4), round(p, 2)] for i, p in zip(ious, psnrs)]
    if errs:
        res["lego_console_errors"] = [e["message"][:200] for e in errs[:3]]
    return (res["lego_triangles"] <= 300000 and res["lego_mb"] <= 50 and
            res["lego_validator_errors"] == 0 and res["lego_iou_mean"] >= 0.97 and
            res["lego_psnr_mean"] >= 25)


def read_ply(path):
    """nerfc's binary PLY: positions and triangles."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    props, nv, nf, in_v = [], 0, 0, False
    for line in data[:end].decode().splitlines():
        w = line.split()
        if w[:2] == ["element", "vertex"]:
            nv, in_v = int(w[2]), True
        elif w[:2] == ["element", "face"]:
            nf, in_v = int(w[2]), False
        elif w[0] == "property" and in_v:
            props.append((w[2], {"float": "<f4", "uchar": "u1"}[w[1]]))
    vt = np.dtype(props)
    verts = np.frombuffer(data, dtype=vt, count=nv, offset=end)
    pos = np.stack([verts["x"], verts["y"], verts["z"]], axis=1).astype(np.float64)
    ft = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    faces = np.frombuffer(data, dtype=ft, count=nf, offset=end + nv * vt.itemsize)
    assert (faces["n"] == 3).all()
    return pos, faces["i"].astype(np.int64)


def colmap_points(sparse):
    with open(os.path.join(sparse, "points3D.bin"), "rb") as f:
        d = f.read()
    n = struct.unpack_from("<Q", d, 0)[0]
    off, pts = 8, []
    for _ in range(n):
        x, y, z = struct.unpack_from("<3d", d, off + 8)
        tl = struct.unpack_from("<Q", d, off + 8 + 24 + 3 + 8)[0]
        off += 8 + 24 + 3 + 8 + 8 + 8 * tl
        pts.append((x, y, z))
    return np.array(pts)


def point_triangle_dist(p, A, B, C):
    """Distance from point p [3] to each triangle (A, B, C [n][3]) (Ericson's regions)."""
    ab, ac, ap = B - A, C - A, p - A
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - B
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - C
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    den = va + vb + vc
    den = np.where(np.abs(den) > 1e-30, den, 1e-30)
    v, w = vb / den, vc / den
    q = A + ab * v[:, None] + ac * w[:, None]  # inside
    def seg(P, Q):
        e = Q - P
        t = np.clip(((p - P) * e).sum(1) / np.maximum((e * e).sum(1), 1e-30), 0, 1)
        return P + e * t[:, None]
    qa, qb, qc = seg(A, B), seg(B, C), seg(C, A)
    inside = (va >= 0) & (vb >= 0) & (vc >= 0)
    dq = np.linalg.norm(q - p, axis=1)
    de = np.minimum(np.minimum(np.linalg.norm(qa - p, axis=1), np.linalg.norm(qb - p, axis=1)),
                    np.linalg.norm(qc - p, axis=1))
    return np.where(inside, np.minimum(dq, de), de)


def mesh_distances(pos, tri, pts, cap):
    """Distance of each point to the mesh, exact below cap (cap where further)."""
    h = cap
    A, B, C = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    lo = np.floor(np.minimum(np.minimum(A, B), C) / h).astype(np.int64)
    hi = np.floor(np.maximum(np.maximum(A, B), C) / h).astype(np.int64)
    cells = {}
    for t in range(len(tri)):
        for x in range(lo[t, 0], hi[t, 0] + 1):
            for y in range(lo[t, 1], hi[t, 1] + 1):
                for z in range(lo[t, 2], hi[t, 2] + 1):
                    cells.setdefault((x, y, z), []).append(t)
    out = np.full(len(pts), cap)
    for i, p in enumerate(pts):
        c = np.floor(p / h).astype(np.int64)
        cand = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    cand += cells.get((c[0] + dx, c[1] + dy, c[2] + dz), [])
        if cand:
            ti = np.array(cand)
            out[i] = min(cap, float(point_triangle_dist(p, A[ti], B[ti], C[ti]).min()))
    return out


def small_piece_share(pos, tri, frac=0.01):
    """Share of triangles in pieces (welded by position) smaller than frac of the mesh."""
    q = np.round(pos / (np.ptp(pos, axis=0).max() * 1e-6)).astype(np.int64)
    _, weld = np.unique(q, axis=0, return_inverse=True)
    weld = weld.ravel()
    t = weld[tri]
    par = np.arange(weld.max() + 1)

    def find(a):
        r = a
        while par[r] != r:
            r = par[r]
        while par[a] != r:
            par[a], a = r, par[a]
        return r
    for a_, b_, c_ in t:
        ra, rb, rc = find(a_), find(b_), find(c_)
        m = min(ra, rb, rc)
        par[ra] = par[rb] = par[rc] = m
    roots = np.array([find(v) for v in t[:, 0]])
    _, inv, counts = np.unique(roots, return_inverse=True, return_counts=True)
    sizes = counts[inv]
    return float((sizes < frac * len(tri)).mean()), len(counts)


def cup_bar(a, res):
    ply = os.path.join(a.out, "cup.ply")
    if not a.skip_export:
        res["cup_export_seconds"] = round(export(a.nerfc, a.cup, ply), 1)
    pos, tri = read_ply(ply)
    res["cup_triangles"] = int(len(tri))
    sparse = os.path.join(a.data, "cup", "sparse", "0")
    pts = colmap_points(sparse)
    # the camera radius: the training cameras' mean distance from the scene centre (nerfc info)
    info = subprocess.run([a.nerfc, "info", a.cup], capture_output=True, text=True).stdout
    m = re.search(r"mean distance ([0-9.eE+-]+) from the scene centre", info)
    radius = float(m.group(1))
    lo, hi = pos.min(0), pos.max(0)
    inside = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    d = mesh_distances(pos, tri, inside, 0.1 * radius)
    res["cup_camera_radius"] = round(radius, 4)
    res["cup_points_in_box"] = int(len(inside))
    res["cup_points_total"] = int(len(pts))
    res["cup_median_dist_frac"] = round(float(np.median(d)) / radius, 5)
    res["cup_p90_dist_frac"] = round(float(np.percentile(d, 90)) / radius, 5)
    share, pieces = small_piece_share(pos, tri)
    res["cup_small_piece_share"] = round(share, 4)
    res["cup_pieces"] = pieces
    return res["cup_median_dist_frac"] <= 0.02 and share < 0.05


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--nerfc", default="build/nerfc")
    ap.add_argument("--lego", default="/tmp/e2e/lego300/run/model.nrf")
    ap.add_argument("--cup", default="/tmp/e2e/cup/run/model.nrf")
    ap.add_argument("--data", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                   "..", "..", "shared", "data"))
    ap.add_argument("--out", default="mesh_bar_out")
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--only", choices=["lego", "cup"])
    ap.add_argument("--skip-export", action="store_true", help="score the files already in --out")
    ap.add_argument("--save", action="store_true", help="keep the renders as .npy in --out")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    res, ok = {"date": time.strftime("%Y-%m-%d")}, True
    if a.only in (None, "lego"):
        ok &= lego_bar(a, res)
    if a.only in (None, "cup"):
        ok &= cup_bar(a, res)
    res["bar_met"] = bool(ok)
    print(json.dumps(res))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
