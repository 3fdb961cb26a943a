#!/usr/bin/env python3
"""Writes a copy of a Blender-format scene whose training poses are perturbed: every training
camera rotated by DEG degrees about a random axis (about its own centre) and moved by DIST
units in a random direction; val and test poses stay exact. The images are linked, not copied.

    python3 bench/perturb_poses.py SRC OUT [--deg 2] [--dist 0.06] [--seed 0]

Then `nerfc train --data OUT --optimize-cameras`, `nerfc eval --data OUT --split test` and
`python3 bench/pose_error.py OUT/transforms_train_true.json CAMERAS.json` for the error left."""
import argparse, json, math, os, random


def rot(axis, ang):
    x, y, z = axis
    c, s, C = math.cos(ang), math.sin(ang), 1 - math.cos(ang)
    return [[x * x * C + c, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, y * y * C + c, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, z * z * C + c]]


def unit(rng):
    while True:
        v = [rng.gauss(0, 1) for _ in range(3)]
        n = math.sqrt(sum(a * a for a in v))
        if n > 1e-6:
            return [a / n for a in v]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("src")
    ap.add_argument("out")
    ap.add_argument("--deg", type=float, default=2.0)
    ap.add_argument("--dist", type=float, default=0.06)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    os.makedirs(a.out, exist_ok=True)
    for entry in os.listdir(a.src):
        p = os.path.join(a.src, entry)
        q = os.path.join(a.out, entry)
        if os.path.isdir(p) and not os.path.exists(q):
            os.symlink(os.path.abspath(p), q)
    for split in ("val", "test"):
        src = os.path.join(a.src, "transforms_%s.json" % split)
        if os.path.exists(src):
            with open(src) as f, open(os.path.join(a.out, "transforms_%s.json" % split), "w") as g:
                g.write(f.read())
    with open(os.path.join(a.src, "transforms_train.json")) as f:
        tr = json.load(f)
    with open(os.path.join(a.out, "transforms_train_true.json"), "w") as g:
        json.dump(tr, g)
    for fr in tr["frames"]:
        m = fr["transform_matrix"]
        R = [row[:3] for row in m[:3]]
        Q = rot(unit(rng), math.radians(a.deg))
        R2 = [[sum(R[i][k] * Q[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        t = unit(rng)
        for i in range(3):
            m[i][:3] = R2[i]
            m[i][3] += a.dist * t[i]
    with open(os.path.join(a.out, "transforms_train.json"), "w") as g:
        json.dump(tr, g, indent=1)


if __name__ == "__main__":
    main()
