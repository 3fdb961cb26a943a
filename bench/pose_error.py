#!/usr/bin/env python3
"""Mean rotation (degrees) and translation error of poses against true ones, matched by
file_path (or, for `nerfc export cameras`, by training-image index in the true file's order):
python3 bench/pose_error.py TRUE.json POSES.json [--json]. Both files hold transforms.json-style
frames (camera-to-world, OpenGL axes)."""
import json, math, os, sys


def key(p):
    return os.path.splitext(os.path.basename(p))[0]


def load(path, order=None):
    """Frames by image name; frames without file_path (nerfc export cameras) by their "image"
    index into order, the names of the true file's frames."""
    with open(path) as f:
        frames = json.load(f)["frames"]
    out = {}
    for i, fr in enumerate(frames):
        if "file_path" in fr:
            out[key(fr["file_path"])] = fr["transform_matrix"]
        elif order is not None:
            out[order[fr.get("image", i)]] = fr["transform_matrix"]
    return out


def main():
    with open(sys.argv[1]) as f:
        order = [key(fr["file_path"]) for fr in json.load(f)["frames"]]
    true, got = load(sys.argv[1]), load(sys.argv[2], order)
    rot, tr, n = 0.0, 0.0, 0
    for k, a in true.items():
        if k not in got:
            continue
        b = got[k]
        tr_ = sum(a[i][j] * b[i][j] for i in range(3) for j in range(3))  # trace(Ra^T Rb)
        rot += math.degrees(math.acos(max(-1.0, min(1.0, (tr_ - 1) / 2))))
        tr += math.sqrt(sum((a[i][3] - b[i][3]) ** 2 for i in range(3)))
        n += 1
    if n == 0:
        sys.exit("pose_error.py: no frame of %s is in %s" % (sys.argv[2], sys.argv[1]))
    r = {"frames": n, "rotation_deg": rot / n, "translation": tr / n}
    print(json.dumps(r) if "--json" in sys.argv else
          "%d frames: rotation %.3f deg, translation %.4f" % (n, r["rotation_deg"], r["translation"]))


if __name__ == "__main__":
    main()
