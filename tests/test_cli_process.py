#!/usr/bin/env python3
"""nerfc process writes one dataset: transforms.json with the sparse points as sparse_pc.ply
("ply_file_path"), colmap's model kept in colmap/ where format detection leaves it alone, so
train and eval print no "several datasets" warning and centre the scene on the sparse points.
colmap itself is replaced by a fake on PATH that writes a known text model (no colmap needed).
Also: broken sparse_pc.ply files are refused with one line naming the file.
Usage: python3 test_cli_process.py PATH_TO_NERFC (standard library only)."""
import math
import os
import struct
import subprocess
import sys
import tempfile
import zlib

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
failed = []


def check(ok, what):
    if not ok:
        failed.append(what)
        print("FAIL: " + what)


def png_rgb(path, w, h, seed):
    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + bytes(((x * 37 + y * 11 + c * 70 + seed * 13) % 256)
                                   for x in range(w) for c in range(3)) for y in range(h))
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix (rows)."""
    tr = R[0][0] + R[1][1] + R[2][2]
    if tr > 0:
        s = 0.5 / math.sqrt(tr + 1)
        return (0.25 / s, (R[2][1] - R[1][2]) * s, (R[0][2] - R[2][0]) * s, (R[1][0] - R[0][1]) * s)
    i = max(range(3), key=lambda k: R[k][k])
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2 * math.sqrt(1 + R[i][i] - R[j][j] - R[k][k])
    q = [0, 0, 0, 0]
    q[0] = (R[k][j] - R[j][k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (R[j][i] + R[i][j]) / s
    q[1 + k] = (R[k][i] + R[i][k]) / s
    return tuple(q)


# the fake colmap's model: 5 cameras on a ring looking at the origin, 301 points around CENTRE
CENTRE = (0.4, -0.3, 0.2)
FAKE = r'''#!/usr/bin/env python3
import math, os, sys
args = sys.argv[1:]
if args[0] != "mapper":
    sys.exit(0)
out = args[args.index("--output_path") + 1]
imgs = sorted(os.listdir(args[args.index("--image_path") + 1]))
os.makedirs(out + "/0", exist_ok=True)
with open(out + "/0/cameras.txt", "w") as f:
    f.write("1 OPENCV 16 12 14 14 8 6 0.01 0 0 0\n")
with open(out + "/0/images.txt", "w") as f:
    for i, name in enumerate(imgs):
        a = 2 * math.pi * i / len(imgs)
        C = (4 * math.cos(a), 4 * math.sin(a), 1.0)
        fwd = [-c for c in C]
        n = math.sqrt(sum(v * v for v in fwd)); fwd = [v / n for v in fwd]
        right = [fwd[1], -fwd[0], 0.0]
        n = math.sqrt(sum(v * v for v in right)); right = [v / n for v in right]
        down = [fwd[1] * right[2] - fwd[2] * right[1], fwd[2] * right[0] - fwd[0] * right[2],
                fwd[0] * right[1] - fwd[1] * right[0]]
        R = [right, down, fwd]
        t = [-sum(R[r][k] * C[k] for k in range(3)) for r in range(3)]
        q = QUAT(R)
        f.write("%d %r %r %r %r %r %r %r 1 %s\n\n" % ((i + 1,) + tuple(q) + tuple(t) + (name,)))
with open(out + "/0/points3D.txt", "w") as f:
    for p in range(301):
        x = CENTRE[0] + 0.5 * math.sin(p * 1.3); y = CENTRE[1] + 0.5 * math.cos(p * 0.7)
        z = CENTRE[2] + 0.3 * math.sin(p * 2.1)
        f.write("%d %r %r %r 128 128 128 0.5\n" % (p + 1, x, y, z))
'''


def run(args, env):
    p = subprocess.run([NERFC] + args, capture_output=True, text=True, env=env, timeout=120)
    return p.returncode, p.stdout, p.stderr


def main():
    tmp = tempfile.mkdtemp(prefix="nrf_process_")
    photos, out, fakebin = (os.path.join(tmp, n) for n in ("photos", "ds", "bin"))
    os.makedirs(photos)
    os.makedirs(fakebin)
    for i in range(5):
        png_rgb(os.path.join(photos, "img%02d.png" % i), 16, 12, i)
    import inspect
    with open(os.path.join(fakebin, "colmap"), "w") as f:
        f.write(FAKE.replace("QUAT(R)", "quat(R)").replace("CENTRE", repr(CENTRE))
                .replace("import math, os, sys", "import math, os, sys\n" + inspect.getsource(quat)))
    os.chmod(os.path.join(fakebin, "colmap"), 0o755)
    env = dict(os.environ)
    env["PATH"] = fakebin + ":" + env.get("PATH", "")
    env["OMP_NUM_THREADS"] = "2"
    env["OMP_WAIT_POLICY"] = "passive"  # a busy machine: no spinning threads

    rc, so, se = run(["process", photos, "--out", out], env)
    check(rc == 0, "process exits 0 (rc %d: %s)" % (rc, se[-400:]))
    import json
    tjf = os.path.join(out, "transforms.json")
    tj = json.load(open(tjf)) if os.path.isfile(tjf) else {}
    check(tj.get("ply_file_path") == "sparse_pc.ply", "transforms.json names sparse_pc.ply")
    check(len(tj.get("frames", [])) == 5, "transforms.json has the 5 registered frames")
    plyf = os.path.join(out, "sparse_pc.ply")
    ply = open(plyf, "rb").read() if os.path.isfile(plyf) else b""
    check(b"element vertex 301\n" in ply, "sparse_pc.ply holds the 301 points")
    check(os.path.isfile(os.path.join(out, "colmap", "sparse", "0", "images.txt")),
          "colmap's model is kept in colmap/sparse/0")

    common = ["--threads", "2", "--quiet"]
    rc, so, se = run(["train", "--data", out, "--out", os.path.join(tmp, "run"), "--steps", "2",
                      "--batch-samples", "4096", "--levels", "4", "--log2-table", "12",
                      "--grid-res", "16"] + common, env)
    check(rc == 0, "train exits 0 (rc %d: %s)" % (rc, se[-400:]))
    rc2, so2, se2 = run(["eval", "--model", os.path.join(tmp, "run", "model.nrf"), "--data", out,
                         "--threads", "2"], env)
    check(rc2 == 0, "eval exits 0 (rc %d: %s)" % (rc2, se2[-400:]))
    for name, err in (("train", se), ("eval", se2)):
        check("several datasets" not in err, "%s prints no 'several datasets' warning: %s" %
              (name, err[:300]))
    # train's log (quiet keeps warnings and the scene line out; run again without --quiet)
    rc, so, se = run(["train", "--data", out, "--out", os.path.join(tmp, "run2"), "--steps", "1",
                      "--batch-samples", "4096", "--levels", "4", "--log2-table", "12",
                      "--grid-res", "16", "--threads", "2"], env)
    check(rc == 0 and "several datasets" not in se, "train (verbose): no 'several datasets'")
    line = [l for l in se.splitlines() if l.startswith("scene: centre")]
    check(len(line) == 1 and "median of the sparse points" in line[0],
          "the centre is the median of the sparse points: %r" % line)
    if line:
        nums = line[0].split("(")[1].split(")")[0].split(",")
        c = [float(v) for v in nums]
        check(all(abs(c[k] - CENTRE[k]) < 0.1 for k in range(3)),
              "centre %r near the points' centre %r" % (c, CENTRE))
    # --format colmap still reads the kept model
    rc, so, se = run(["train", "--data", out, "--format", "colmap", "--out",
                      os.path.join(tmp, "run3"), "--steps", "1", "--batch-samples", "4096",
                      "--levels", "4", "--log2-table", "12", "--grid-res", "16"] + common, env)
    check(rc == 0, "--format colmap reads colmap/sparse/0 (rc %d: %s)" % (rc, se[-300:]))

    # broken sparse_pc.ply: one line naming the file, non-zero exit
    good = ply
    cases = {
        "truncated": good[:len(good) - 7],
        "not ply": b"hello\n",
        "no end_header": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
        "no z": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                b"end_header\n1 2\n",
        "big endian": b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nend_header\n",
        "nan": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
               b"property float z\nend_header\n1 nan 2\n",
        "text in data": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                        b"property float y\nproperty float z\nend_header\n1 two 3\n",
        "huge count": b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
                      b"property float x\nproperty float y\nproperty float z\nend_header\n",
    }
    plyp = os.path.join(out, "sparse_pc.ply")
    for what, data in cases.items():
        with open(plyp, "wb") as f:
            f.write(data)
        rc, so, se = run(["train", "--data", out, "--out", os.path.join(tmp, "bad"), "--steps",
                          "1"] + common, env)
        lines = se.strip().splitlines()
        check(rc != 0 and rc < 128 and len(lines) == 1 and "sparse_pc.ply" in lines[0],
              "broken sparse_pc.ply (%s): one line naming it (rc %d: %r)" % (what, rc, se[:300]))
    # an ASCII PLY with extra properties (as nerfstudio writes it) is read
    with open(plyp, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                "end_header\n0.4 -0.3 0.2 1 2 3\n0.5 -0.2 0.3 4 5 6\n0.3 -0.4 0.1 7 8 9\n")
    rc, so, se = run(["train", "--data", out, "--out", os.path.join(tmp, "run4"), "--steps", "1",
                      "--batch-samples", "4096", "--levels", "4", "--log2-table", "12",
                      "--grid-res", "16", "--threads", "2"], env)
    check(rc == 0 and "median of the sparse points (0.400, -0.300, 0.200)" in se,
          "ASCII sparse_pc.ply with colours: centre from its points (%s)" % se[-300:])

    subprocess.run(["rm", "-rf", tmp])
    if failed:
        print("%d checks failed" % len(failed))
        return 1
    print("all process checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
