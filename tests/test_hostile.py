#!/usr/bin/env python3
"""A corpus of broken datasets and model files, each given to nerfc: every one must be refused
with exit status 1-125 (no signal), exactly one line on stderr that names the offending file
(and the field where there is one), nothing on stdout, within a time limit, and no output file
left behind. Unusual but valid inputs (16-bit, grey, palette and RGB-only PNGs, JPEG, image paths
with and without extensions, non-ASCII and space-containing folder names) must be accepted.
Usage: python3 test_hostile.py PATH_TO_NERFC (standard library only)."""
import json
import os
import resource
import signal
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check import report, summary  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
# a vanilla field keeps every run well under a second
TINY = ["--field", "vanilla", "--steps", "1", "--mlp-width", "8", "--mlp-depth", "2", "--samples",
        "4,4", "--rays", "16", "--quiet", "--threads", "1"]


def run(args, timeout=60, max_file_bytes=None, env_extra=None):
    """max_file_bytes: a file-size limit (RLIMIT_FSIZE, with SIGXFSZ ignored) that makes every
    write past it fail as on a full disk."""
    env = dict(os.environ, OMP_NUM_THREADS="1", **(env_extra or {}))

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_file_bytes, max_file_bytes))
    try:
        p = subprocess.run([NERFC] + args, capture_output=True, text=True, errors="replace",
                           timeout=timeout, env=env, preexec_fn=limit if max_file_bytes else None)
    except subprocess.TimeoutExpired:
        return None, "", ""
    return p.returncode, p.stdout, p.stderr


def refused(name, args, needles, out_path=None, max_file_bytes=None, env_extra=None):
    """args must fail cleanly; needles must all appear in the one stderr line; out_path (a file
    or folder the command would write) must not exist afterwards."""
    rc, out, err = run(args, max_file_bytes=max_file_bytes, env_extra=env_extra)
    problems = []
    lines = err.splitlines()
    if rc is None:
        problems.append("hung (timed out)")
    elif rc < 0 or rc > 125:
        problems.append("killed by a signal (rc %d)" % rc)
    elif rc == 0:
        problems.append("accepted (exit 0)")
    if out:
        problems.append("stdout not empty: %r" % out[:200])
    if rc is not None and len(lines) != 1:
        problems.append("%d stderr lines: %r" % (len(lines), err[:400]))
    elif lines and not lines[0].startswith("nerfc"):
        problems.append("stderr does not start with 'nerfc': %r" % lines[0])
    for n in needles:
        if n not in err:
            problems.append("stderr does not name %r: %r" % (n, err[:400]))
    if out_path and os.path.exists(out_path):
        if os.path.isdir(out_path) and os.listdir(out_path):
            problems.append("left %s: %s" % (out_path, os.listdir(out_path)))
        elif not os.path.isdir(out_path):
            problems.append("left %s" % out_path)
    if os.environ.get("NRF_TEST_VERBOSE"):
        print("%-60s %s" % (name[:60], err.strip()[:300]))
    report(not problems, name, "; ".join(problems))


def accepted(name, args, check=None):
    rc, out, err = run(args)
    ok = rc == 0 and (check is None or check())
    report(ok, name, "rc %s stderr %r" % (rc, err[-400:]))


# ---------------------------------------------------------------- PNG / JPEG writers
def chunk(tag, data):
    c = struct.pack(">I", len(data)) + tag + data
    return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def png_bytes(w, h, bit_depth=8, colour_type=6, rows=None, extra=b""):
    ch = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour_type]
    bpp = ch * bit_depth // 8
    if rows is None:
        rows = [bytes((x * 37 + y * 11 + k * 5) % 256 for x in range(w) for k in range(bpp))
                for y in range(h)]
    raw = b"".join(b"\x00" + r for r in rows)
    return (b"\x89PNG\r\n\x1a\n" +
            chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, colour_type, 0, 0, 0)) +
            extra + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def write(path, data):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# ---------------------------------------------------------------- datasets
W = H = 8
# three cameras 4 units from the origin, looking at it (OpenGL convention)
POSES = [
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]],
    [[0, 0, 1, 4], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]],
    [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, -4], [0, 0, 0, 1]],
]


def ngp_dataset(d, frames=None, top=None, images=None):
    """instant-ngp style: d/transforms.json + d/images/i.png; frames/top override the JSON."""
    imgs = images or {}
    for i in range(len(POSES)):
        name = "images/%d.png" % i
        write(os.path.join(d, name), imgs.get(i, png_bytes(W, H, 8, 2)))
    fr = [{"file_path": "images/%d.png" % i, "transform_matrix": p} for i, p in enumerate(POSES)]
    doc = {"fl_x": 10.0, "fl_y": 10.0, "cx": 4.0, "cy": 4.0, "w": W, "h": H,
           "frames": fr if frames is None else frames}
    if top is not None:
        doc = top
    write(os.path.join(d, "transforms.json"),
          doc if isinstance(doc, (bytes, str)) else json.dumps(doc))
    return os.path.join(d, "transforms.json")


def blender_dataset(d, images=None):
    """Blender style: d/transforms_{train,test}.json + d/{train,test}/r_i.png (RGBA)."""
    imgs = images or {}
    for split in ("train", "test"):
        fr = []
        for i, p in enumerate(POSES):
            write(os.path.join(d, split, "r_%d.png" % i),
                  imgs.get((split, i), png_bytes(W, H, 8, 6)))
            fr.append({"file_path": "./%s/r_%d" % (split, i), "transform_matrix": p})
        write(os.path.join(d, "transforms_%s.json" % split),
              json.dumps({"camera_angle_x": 0.69, "frames": fr}))


def main():
    if not os.access(NERFC, os.X_OK):
        print("nerfc not found at %s" % NERFC)
        return 1
    tmp = tempfile.mkdtemp(prefix="nrf_hostile_")
    try:
        body(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if summary():
        return 1
    if not shutil.which("ffmpeg"):
        # exit 77: ctest reports the test as skipped (SKIP_RETURN_CODE), not as passed
        print("SKIPPED: the JPEG case needs ffmpeg (sh scripts/install-deps.sh)")
        return 77
    return 0


def body(tmp):
    n = [0]

    def fresh():
        n[0] += 1
        return os.path.join(tmp, "case%03d" % n[0])

    def train_refused(name, d, needles):
        out = os.path.join(tmp, "out%03d" % n[0])
        refused(name, ["train", "--data", d, "--out", out] + TINY, needles, out)

    # ------------------------------------------------ transforms.json: the file itself
    good_json = json.dumps({"fl_x": 10.0, "w": W, "h": H, "frames": [
        {"file_path": "images/%d.png" % i, "transform_matrix": p} for i, p in enumerate(POSES)]})
    for label, content, needle in [
            ("truncated JSON", good_json[: len(good_json) // 2], "byte"),
            ("non-JSON bytes", bytes(range(256)) * 4, "JSON"),
            ("empty file", b"", "JSON"),
            ("JSON array at the top", "[1, 2, 3]", "object"),
            ("a JSON string", '"frames"', "object"),
            ("NUL in the middle", good_json[:40] + "\0" + good_json[40:], "JSON")]:
        d = fresh()
        path = ngp_dataset(d, top=content)
        train_refused("transforms.json: " + label, d, [path, needle])

    # ------------------------------------------------ transforms.json: keys and types
    P = POSES
    f0 = lambda **kw: dict({"file_path": "images/0.png", "transform_matrix": P[0]}, **kw)  # noqa
    cases = [
        ("missing frames", {"fl_x": 10.0, "w": W, "h": H}, ["frames"]),
        ("frames is a number", {"fl_x": 10.0, "w": W, "h": H, "frames": 3}, ["frames"]),
        ("frames is empty", {"fl_x": 10.0, "w": W, "h": H, "frames": []}, ["frame"]),
        ("a frame is a string", None, ["frame 1"], [f0(), "frame"]),
        ("no file_path", None, ["frame 0", "file_path"], [{"transform_matrix": P[0]}]),
        ("file_path is a number", None, ["frame 0", "file_path"],
         [{"file_path": 7, "transform_matrix": P[0]}]),
        ("no transform_matrix", None, ["frame 0", "transform_matrix"],
         [{"file_path": "images/0.png"}]),
        ("transform_matrix is a string", None, ["transform_matrix"],
         [f0(transform_matrix="identity")]),
        ("3x3 transform_matrix", None, ["transform_matrix"],
         [f0(transform_matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])]),
        ("3x4 transform_matrix", None, ["transform_matrix"],
         [f0(transform_matrix=P[0][:3])]),
        ("ragged transform_matrix", None, ["transform_matrix"],
         [f0(transform_matrix=[[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 4], [0, 0, 0, 1]])]),
        ("string in transform_matrix", None, ["transform_matrix"],
         [f0(transform_matrix=[[1, 0, 0, "0"], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]])]),
        ("null in transform_matrix", None, ["transform_matrix"],
         [f0(transform_matrix=[[1, 0, 0, None], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]])]),
        ("singular transform_matrix", None, ["frame 0"],
         [f0(transform_matrix=[[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 4], [0, 0, 0, 1]])]),
        ("scaled transform_matrix", None, ["frame 0"],
         [f0(transform_matrix=[[3, 0, 0, 0], [0, 3, 0, 0], [0, 0, 3, 4], [0, 0, 0, 1]])]),
        ("projective bottom row", None, ["frame 0"],
         [f0(transform_matrix=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 1, 1]])]),
        ("fl_x negative", {"fl_x": -10.0, "w": W, "h": H, "frames": [f0()]}, ["fl_x"]),
        ("fl_x is a string", {"fl_x": "10", "w": W, "h": H, "frames": [f0()]}, ["fl_x"]),
        ("w is zero", {"fl_x": 10.0, "w": 0, "h": H, "frames": [f0()]}, ["\"w\""]),
        ("w is huge", {"fl_x": 10.0, "w": 1e12, "h": H, "frames": [f0()]}, ["\"w\""]),
        ("no intrinsics at all", {"frames": [f0()]}, ["fl_x"]),
        ("unknown camera_model", {"fl_x": 10.0, "w": W, "h": H, "camera_model": "EQUIRECT",
                                  "frames": [f0()]}, ["camera_model"]),
        ("k1 is a string", {"fl_x": 10.0, "w": W, "h": H, "k1": "x", "frames": [f0()]}, ["k1"]),
        ("aabb_scale negative", {"fl_x": 10.0, "w": W, "h": H, "aabb_scale": -4,
                                 "frames": [f0()]}, ["aabb_scale"]),
        ("offset has two values", {"fl_x": 10.0, "w": W, "h": H, "offset": [0, 0],
                                   "frames": [f0()]}, ["offset"]),
        ("mask_path is missing", None, ["mask"], [f0(mask_path="masks/none.png")]),
        ("every image is missing", None, ["no frame has an existing image"],
         [f0(file_path="images/gone.png")]),
    ]
    for label, top, needles, *frames in cases:
        d = fresh()
        path = ngp_dataset(d, frames=frames[0] if frames else None, top=top)
        train_refused("transforms.json: " + label, d, [path] + needles)
    # non-finite numbers: JSON has none, but 1e999 overflows to infinity
    for label, text, needle in [
            ("infinite value in transform_matrix",
             good_json.replace('[[1, 0, 0, 0]', '[[1e999, 0, 0, 0]', 1), "frame 0"),
            ("infinite fl_x", good_json.replace('"fl_x": 10.0', '"fl_x": 1e999'), "fl_x"),
            ("NaN token", good_json.replace('"fl_x": 10.0', '"fl_x": NaN'), "JSON")]:
        assert text != good_json, label
        d = fresh()
        path = ngp_dataset(d, top=text)
        train_refused("transforms.json: " + label, d, [path, needle])

    # ------------------------------------------------ Blender transforms_train.json
    def blender_json(d, doc):
        blender_dataset(d)
        path = os.path.join(d, "transforms_train.json")
        write(path, doc if isinstance(doc, (bytes, str)) else json.dumps(doc))
        return path
    bf = lambda **kw: dict({"file_path": "./train/r_0", "transform_matrix": P[0]}, **kw)  # noqa
    good_bl = json.dumps({"camera_angle_x": 0.69, "frames": [bf()]})
    for label, doc, needles in [
            ("truncated", good_bl[:30], ["byte"]),
            ("empty", "", ["JSON"]),
            ("binary", bytes(range(256)), ["JSON"]),
            ("top-level array", "[]", ["object"]),
            ("no camera_angle_x", {"frames": [bf()]}, ["camera_angle_x"]),
            ("camera_angle_x is a string", {"camera_angle_x": "0.69", "frames": [bf()]},
             ["camera_angle_x"]),
            ("camera_angle_x is 4", {"camera_angle_x": 4, "frames": [bf()]}, ["camera_angle_x"]),
            ("camera_angle_x is infinite", good_bl.replace("0.69", "1e999"), ["camera_angle_x"]),
            ("no frames", {"camera_angle_x": 0.69}, ["frames"]),
            ("frames is an object", {"camera_angle_x": 0.69, "frames": {}}, ["frames"]),
            ("frames is empty", {"camera_angle_x": 0.69, "frames": []}, ["frames"]),
            ("a frame is a number", {"camera_angle_x": 0.69, "frames": [bf(), 5]}, ["frame 1"]),
            ("no file_path", {"camera_angle_x": 0.69, "frames": [{"transform_matrix": P[0]}]},
             ["frame 0", "file_path"]),
            ("3x3 transform_matrix", {"camera_angle_x": 0.69, "frames": [
                bf(transform_matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])]}, ["transform_matrix"]),
            ("transform_matrix of strings", {"camera_angle_x": 0.69, "frames": [
                bf(transform_matrix=[["1"] * 4] * 4)]}, ["transform_matrix"]),
            ("singular transform_matrix", {"camera_angle_x": 0.69, "frames": [
                bf(transform_matrix=[[0] * 4] * 3 + [[0, 0, 0, 1]])]}, ["frame 0"]),
            ("infinite transform_matrix", good_bl.replace("[[1, 0, 0, 0]", "[[1e999, 0, 0, 0]"),
             ["frame 0"]),
            ("missing image", {"camera_angle_x": 0.69, "frames": [
                bf(file_path="./train/nothing_here")]}, ["train/nothing_here"])]:
        d = fresh()
        path = blender_json(d, doc)
        train_refused("Blender transforms_train.json: " + label, d,
                      [path if "image" not in label else ""] + needles)

    # ------------------------------------------------ images
    good_png = png_bytes(W, H, 8, 2)
    bad_images = [
        ("empty image file", b""),
        ("truncated PNG", good_png[: len(good_png) // 2]),
        ("PNG with a bad CRC", good_png[:30] + bytes([good_png[30] ^ 0xFF]) + good_png[31:]),
        ("text file named .png", b"this is not an image\n" * 20),
        ("image of the wrong size", png_bytes(W * 2, H, 8, 2)),
        ("PNG header claiming 200000x200000", png_bytes(200000, 200000, 8, 6, rows=[b""])),
        ("PNG header claiming 16384x16384", png_bytes(16384, 16384, 8, 2, rows=[b""])),
        ("PNG header claiming 8000x8000 (within the limits) in 70 bytes",
         png_bytes(8000, 8000, 8, 2, rows=[b""])),
        ("PNG header of width 0", png_bytes(0, 8, 8, 2, rows=[b""] * 8)),
        ("PNG with bit depth 7", png_bytes(W, H, 7, 2, rows=[b""] * H)),
        ("truncated JPEG", b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"),
    ]
    for label, data in bad_images:
        d = fresh()
        ngp_dataset(d, images={1: data})
        train_refused("transforms.json dataset: " + label, d, [os.path.join("images", "1.png")])
        d = fresh()
        blender_dataset(d, images={("train", 1): data})
        train_refused("Blender dataset: " + label, d, [os.path.join("train", "r_1.png")])
    for label, data, needle in [("mask of the wrong size", png_bytes(W * 2, H, 8, 0), "16x8"),
                                ("mask that is not an image", b"not a mask", "PNG"),
                                ("empty mask", b"", "PNG")]:
        d = fresh()
        fr = [{"file_path": "images/%d.png" % i, "transform_matrix": p,
               "mask_path": "masks/%d.png" % i} for i, p in enumerate(POSES)]
        ngp_dataset(d, frames=fr)
        for i in range(len(POSES)):  # frame 0 is held out; frames 1 and 2 train
            write(os.path.join(d, "masks", "%d.png" % i), data if i == 1 else png_bytes(W, H, 8, 0))
        train_refused("transforms.json dataset: " + label, d, ["masks/1.png", needle])
    d = fresh()
    blender_dataset(d)
    os.remove(os.path.join(d, "train", "r_2.png"))
    train_refused("Blender dataset: missing image", d, ["train/r_2"])
    d = fresh()
    blender_dataset(d)
    os.remove(os.path.join(d, "train", "r_2.png"))
    os.makedirs(os.path.join(d, "train", "r_2.png"))
    train_refused("Blender dataset: image path is a folder", d, ["train/r_2"])
    if os.path.exists("/dev/zero"):
        d = fresh()
        ngp_dataset(d, frames=[f0(file_path="/dev/zero")])
        train_refused("transforms.json: image path is a device", d, ["/dev/zero"])
    fifo_d = fresh()
    ngp_dataset(fifo_d)
    os.remove(os.path.join(fifo_d, "images", "2.png"))
    os.mkfifo(os.path.join(fifo_d, "images", "2.png"))
    train_refused("transforms.json: image is a FIFO (would block)", fifo_d, ["images/2.png"])

    # ------------------------------------------------ COLMAP and LLFF
    d = fresh()
    ngp_dataset(d)
    os.remove(os.path.join(d, "transforms.json"))
    write(os.path.join(d, "sparse", "0", "cameras.txt"), "1 PINHOLE 8 8 10 10 4 4\n")
    write(os.path.join(d, "sparse", "0", "images.txt"),
          "1 1 0 0 0 0 0 4 7 0.png\n\n")  # camera 7 does not exist
    train_refused("COLMAP: image refers to a missing camera", d, ["images.txt", "camera"])
    d = fresh()
    ngp_dataset(d)
    os.remove(os.path.join(d, "transforms.json"))
    write(os.path.join(d, "sparse", "0", "cameras.bin"), struct.pack("<Q", 1 << 40))
    write(os.path.join(d, "sparse", "0", "images.bin"), struct.pack("<Q", 0))
    train_refused("COLMAP: cameras.bin claims 2^40 cameras", d, ["cameras.bin"])
    d = fresh()
    ngp_dataset(d)
    os.remove(os.path.join(d, "transforms.json"))
    write(os.path.join(d, "sparse", "0", "cameras.txt"), "1 EQUIRECTANGULAR 8 8 10 10 4 4\n")
    write(os.path.join(d, "sparse", "0", "images.txt"), "1 1 0 0 0 0 0 4 1 0.png\n\n")
    train_refused("COLMAP: unsupported camera model", d, ["cameras.txt", "EQUIRECTANGULAR"])

    def npy(shape, payload, descr="<f8"):
        hdr = "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }" % (
            descr, ", ".join(map(str, shape)) + ("," if len(shape) == 1 else ""))
        hdr += " " * ((64 - (10 + len(hdr) + 1) % 64) % 64) + "\n"
        return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(hdr)) + hdr.encode() + payload
    for label, data, needle in [
            ("poses_bounds.npy of shape (3, 15)", npy((3, 15), b"\0" * 8 * 45), "17"),
            ("truncated poses_bounds.npy", npy((3, 17), b"\0" * 100), "poses_bounds.npy"),
            ("poses_bounds.npy with a bad magic", b"\x93NUMPZ" + npy((3, 17), b"\0" * 408)[6:],
             "poses_bounds.npy"),
            ("poses_bounds.npy of strings", npy((3, 17), b"a" * 3 * 17 * 8, "<U8"), "dtype")]:
        d = fresh()
        for i in range(3):
            write(os.path.join(d, "images", "%d.png" % i), good_png)
        write(os.path.join(d, "poses_bounds.npy"), data)
        train_refused("LLFF: " + label, d, ["poses_bounds.npy", needle])

    # ------------------------------------------------ model files
    good = fresh()
    blender_dataset(good)
    run_dir = os.path.join(tmp, "goodrun")
    rc, out, err = run(["train", "--data", good, "--out", run_dir] + TINY)
    model = os.path.join(run_dir, "model.nrf")
    report(rc == 0 and os.path.isfile(model), "train on the good dataset", err[-300:])
    if not os.path.isfile(model):
        return
    with open(model, "rb") as f:
        mb = f.read()
    size = len(mb)
    hostile = [("empty", b""), ("wrong magic", b"GGUF" + mb[4:]),
               ("text file", b"hello\n" * 100), ("newer major version",
                                                  mb[:8] + bytes([mb[8] + 1]) + mb[9:])]
    for cut in (1, 7, 8, 16, 40, size // 3, size // 2, size - 8, size - 1):
        hostile.append(("truncated to %d of %d bytes" % (cut, size), mb[:cut]))
    for pos in (5, 9, 12, 20, 33, 64, 100, size // 4, size // 2, size - 20, size - 2):
        b = bytearray(mb)
        b[pos] ^= 0x5A
        hostile.append(("byte %d flipped" % pos, bytes(b)))
    hostile.append(("twice the file", mb + mb))
    hostile.append(("trailing garbage", mb + b"\0garbage"))
    for label, data in hostile:
        p = os.path.join(tmp, "hostile_model.nrf")
        write(p, data)
        refused("info on a model file: " + label, ["info", p], [p])
        out = os.path.join(tmp, "render_out")
        refused("render on a model file: " + label,
                ["render", "--model", p, "--orbit", "1", "--width", "4", "--height", "4", "--out",
                 out], [p], out)
        refused("eval on a model file: " + label, ["eval", "--model", p, "--data", good], [p])
        mesh = os.path.join(tmp, "hostile_mesh.ply")
        refused("export mesh on a model file: " + label,
                ["export", "mesh", "--model", p, "--out", mesh, "--resolution", "8"], [p], mesh)
        rdir = os.path.join(tmp, "hostile_run")
        write(os.path.join(rdir, "model.nrf"), data)
        refused("train --resume from a model file: " + label, ["train", "--resume", rdir],
                [os.path.join(rdir, "model.nrf")])
        with open(os.path.join(rdir, "model.nrf"), "rb") as f:
            report(f.read() == data, "failed resume leaves the checkpoint as it was: " + label)
    # a version this build does not know is named as such
    p = os.path.join(tmp, "newer.nrf")
    write(p, mb[:8] + bytes([mb[8] + 1]) + mb[9:])
    refused("model of a newer format version names the version", ["info", p], [p, "version"])
    newer_run = os.path.join(tmp, "newer_run")
    write(os.path.join(newer_run, "model.nrf"), mb[:8] + bytes([mb[8] + 1]) + mb[9:])
    refused("resume from a newer-version model", ["train", "--resume", newer_run],
            [os.path.join(newer_run, "model.nrf"), "version"])

    # ------------------------------------------------ configurable limits
    out = os.path.join(tmp, "limits_out")
    refused("NERFC_MAX_IMAGE_SIDE=4 refuses 8x8 images",
            ["train", "--data", good, "--out", out] + TINY,
            ["train/r_0.png", "8x8", "NERFC_MAX_IMAGE_SIDE"], out,
            env_extra={"NERFC_MAX_IMAGE_SIDE": "4"})
    refused("NERFC_MAX_IMAGE_PIXELS=63 refuses 8x8 images",
            ["train", "--data", good, "--out", out] + TINY, ["train/r_0.png", "NERFC_MAX_IMAGE"],
            out, env_extra={"NERFC_MAX_IMAGE_PIXELS": "63"})
    refused("NERFC_MAX_FRAMES=2 refuses three frames",
            ["train", "--data", good, "--out", out] + TINY,
            ["transforms_train.json", "NERFC_MAX_FRAMES"], out, env_extra={"NERFC_MAX_FRAMES": "2"})
    d = fresh()
    ngp_dataset(d)
    refused("NERFC_MAX_FRAMES=2 refuses three frames (transforms.json)",
            ["train", "--data", d, "--out", out] + TINY, ["transforms.json", "NERFC_MAX_FRAMES"],
            out, env_extra={"NERFC_MAX_FRAMES": "2"})
    for bad in ("abc", "0", "-5", "", "99999999999999999999"):
        refused("NERFC_MAX_FRAMES=%r is refused" % bad, ["info", model], ["NERFC_MAX_FRAMES"],
                env_extra={"NERFC_MAX_FRAMES": bad})
    rc, _, err = run(["train", "--data", good, "--out", out] + TINY,
                     env_extra={"NERFC_MAX_IMAGE_SIDE": "8", "NERFC_MAX_FRAMES": "3"})
    report(rc == 0 and os.path.isfile(os.path.join(out, "model.nrf")),
           "limits equal to the data accept it", err[-300:])
    shutil.rmtree(out, ignore_errors=True)

    # images whose pixels cannot fit in memory: refused before the allocation (2000 frames
    # naming one highly compressible 8000x6000 PNG: 384 GB of pixels; the capture loader stops
    # at 2^33 pixels first)
    big = png_bytes(8000, 6000, 8, 0, rows=[bytes(8000)] * 6000)
    d = fresh()
    write(os.path.join(d, "train", "big.png"), big)
    fr = [{"file_path": "./train/big", "transform_matrix": POSES[i % 3]} for i in range(2000)]
    write(os.path.join(d, "transforms_train.json"), json.dumps({"camera_angle_x": 0.69,
                                                                "frames": fr}))
    train_refused("Blender dataset bigger than the memory", d,
                  ["transforms_train.json", "GiB", "--downscale"])
    d = fresh()
    write(os.path.join(d, "images", "big.png"), big)
    fr = [{"file_path": "images/big.png", "transform_matrix": POSES[i % 3]} for i in range(600)]
    write(os.path.join(d, "transforms.json"), json.dumps({"camera_angle_x": 0.69, "frames": fr}))
    train_refused("transforms.json dataset bigger than the memory", d,
                  ["images/big.png", "--downscale"])


    # ------------------------------------------------ a full disk
    # every output write fails past 4 KiB: the command says so, the earlier file is intact and
    # no temporary file is left
    def intact(path, before, name):
        with open(path, "rb") as f:
            report(f.read() == before, name + ": earlier file intact")
        left = [x for x in os.listdir(os.path.dirname(path)) if ".tmp" in x]
        report(left == [], name + ": no temporary files", str(left))
    refused("train when the disk is full",
            ["train", "--data", good, "--out", run_dir, "--force"] + TINY, [model],
            max_file_bytes=4096)
    intact(model, mb, "train when the disk is full")
    ply = os.path.join(tmp, "exports", "mesh.ply")
    rc, out, err = run(["export", "mesh", "--model", model, "--out", ply, "--resolution", "16",
                        "--threshold", "1e-6", "--no-color"])
    report(rc == 0 and os.path.isfile(ply), "export mesh to a fresh folder", err[-300:])
    if rc == 0 and os.path.isfile(ply):
        with open(ply, "rb") as f:
            ply_before = f.read()
        if len(ply_before) > 4096:
            refused("export mesh when the disk is full",
                    ["export", "mesh", "--model", model, "--out", ply, "--resolution", "16",
                     "--threshold", "1e-6", "--no-color"], [ply], max_file_bytes=4096)
            intact(ply, ply_before, "export mesh when the disk is full")
    rdir = os.path.join(tmp, "renders_full")
    rc, out, err = run(["render", "--model", model, "--orbit", "1", "--width", "64", "--height",
                        "64", "--out", rdir])
    frames = sorted(os.listdir(rdir)) if os.path.isdir(rdir) else []
    report(rc == 0 and frames, "render to a fresh folder", err[-300:])
    if frames:
        frame = os.path.join(rdir, frames[0])
        with open(frame, "rb") as f:
            frame_before = f.read()
        refused("render when the disk is full",
                ["render", "--model", model, "--orbit", "1", "--width", "64", "--height", "64",
                 "--out", rdir], [frame], max_file_bytes=len(frame_before) // 2)
        intact(frame, frame_before, "render when the disk is full")

    # ------------------------------------------------ unusual but valid
    for label, data in [("16-bit RGB PNG", png_bytes(W, H, 16, 2)),
                        ("8-bit grey PNG", png_bytes(W, H, 8, 0)),
                        ("16-bit grey PNG", png_bytes(W, H, 16, 0)),
                        ("grey+alpha PNG", png_bytes(W, H, 8, 4)),
                        ("RGB-only PNG in a Blender dataset", png_bytes(W, H, 8, 2)),
                        ("palette PNG", png_bytes(W, H, 8, 3, extra=chunk(
                            b"PLTE", bytes(range(256)) * 3)))]:
        d = fresh()
        blender_dataset(d, images={("train", i): data for i in range(3)})
        out = os.path.join(tmp, "ok%03d" % n[0])
        accepted("accepts " + label, ["train", "--data", d, "--out", out] + TINY,
                 lambda: os.path.isfile(os.path.join(out, "model.nrf")))
    if shutil.which("ffmpeg"):
        d = fresh()
        ngp_dataset(d)
        for i in range(3):
            jp = os.path.join(d, "images", "%d.jpg" % i)
            subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-f", "lavfi", "-i",
                            "testsrc=size=8x8", "-frames:v", "1", jp], check=True)
        doc = json.load(open(os.path.join(d, "transforms.json")))
        for i, fr in enumerate(doc["frames"]):
            fr["file_path"] = "images/%d" % i  # no extension: .png then .jpg are tried
        write(os.path.join(d, "transforms.json"), json.dumps(doc))
        for i in range(3):
            os.remove(os.path.join(d, "images", "%d.png" % i))
        out = os.path.join(tmp, "okjpg")
        accepted("accepts JPEG images named without an extension",
                 ["train", "--data", d, "--out", out] + TINY,
                 lambda: os.path.isfile(os.path.join(out, "model.nrf")))
    d = fresh()
    ngp_dataset(d)
    doc = json.load(open(os.path.join(d, "transforms.json")))
    doc["frames"][0]["file_path"] = "./images/0.png"
    doc["frames"][1]["file_path"] = "images/1"
    write(os.path.join(d, "transforms.json"), json.dumps(doc))
    out = os.path.join(tmp, "okext")
    accepted("accepts image paths with and without extensions and ./",
             ["train", "--data", d, "--out", out] + TINY,
             lambda: os.path.isfile(os.path.join(out, "model.nrf")))
    # --data may name the dataset's own file, as instant-ngp takes it
    for label, ddir, fname in [("transforms.json", d, "transforms.json"),
                               ("transforms_train.json", good, "transforms_train.json")]:
        out = os.path.join(tmp, "okfile_" + fname)
        accepted("--data DIR/%s is the folder DIR" % label,
                 ["train", "--data", os.path.join(ddir, fname), "--out", out] + TINY,
                 lambda: os.path.isfile(os.path.join(out, "model.nrf")))
    other = os.path.join(good, "notes.json")
    write(other, "{}")
    out = os.path.join(tmp, "badfile")
    refused("--data naming some other file", ["train", "--data", other, "--out", out] + TINY,
            [other, "not a folder"], out)
    uni = os.path.join(tmp, "données 東京 ✓", "scène")
    blender_dataset(uni)
    out = os.path.join(tmp, "sortie ✓")
    accepted("accepts non-ASCII and spaces in dataset and output folders",
             ["train", "--data", uni, "--out", out] + TINY,
             lambda: os.path.isfile(os.path.join(out, "model.nrf")))
    accepted("eval on a non-ASCII path",
             ["eval", "--model", os.path.join(out, "model.nrf"), "--data", uni, "--json"])
    d = fresh()
    ngp_dataset(d)
    doc = json.load(open(os.path.join(d, "transforms.json")))
    doc["frames"].append(f0(file_path="images/missing.png"))
    write(os.path.join(d, "transforms.json"), json.dumps(doc))
    out = os.path.join(tmp, "okmissing")
    accepted("transforms.json: a frame whose image is missing is skipped",
             ["train", "--data", d, "--out", out] + TINY,
             lambda: os.path.isfile(os.path.join(out, "model.nrf")))


if __name__ == "__main__":
    sys.exit(main())
