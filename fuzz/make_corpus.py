#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz targets into fuzz/corpus/<target>/ (standard library only;
the model seed needs a built nerfc, the JPEG seeds ffmpeg, each skipped when absent).
Usage: python3 fuzz/make_corpus.py [PATH_TO_NERFC] [TARGET...]"""
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "corpus")
SEP = b"\n--nrf-file--\n"


def put(target, name, data):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# ---------------------------------------------------------------- images
def chunk(tag, data):
    c = struct.pack(">I", len(data)) + tag + data
    return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
         (0, 1, 1, 2))


def png(w, h, bit_depth, colour_type, rows, extra=b"", interlace=0, bpp=0):
    """rows: packed scanlines; interlace=1 (bit depth >= 8, bpp bytes per pixel) reorders them
    into the seven Adam7 passes."""
    if interlace:
        passes = []
        for x0, y0, dx, dy in ADAM7:
            for y in range(y0, h, dy):
                line = b"".join(rows[y][x * bpp:(x + 1) * bpp] for x in range(x0, w, dx))
                if line:
                    passes.append(line)
        rows = passes
    raw = b"".join(b"\x00" + r for r in rows)
    return (b"\x89PNG\r\n\x1a\n" +
            chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, colour_type, 0, 0, interlace)) +
            extra + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def images():
    w, h = 5, 3
    put("image", "rgba8.png", png(w, h, 8, 6, [bytes(v for x in range(w)
                                                     for v in (x * 50, y * 80, 7, 200))
                                               for y in range(h)]))
    put("image", "rgb8.png", png(w, h, 8, 2, [bytes(v for x in range(w) for v in (x, y, 9))
                                              for y in range(h)]))
    put("image", "grey8.png", png(w, h, 8, 0, [bytes(x * 60 for x in range(w)) for y in range(h)]))
    put("image", "greyalpha8.png",
        png(w, h, 8, 4, [bytes(v for x in range(w) for v in (x * 60, 128)) for y in range(h)]))
    put("image", "rgb16.png", png(w, h, 16, 2, [b"".join(struct.pack(">HHH", x * 9000, y, 65535)
                                                         for x in range(w)) for y in range(h)]))
    put("image", "grey16.png", png(w, h, 16, 0, [b"".join(struct.pack(">H", x * 9000)
                                                          for x in range(w)) for y in range(h)]))
    put("image", "grey1.png", png(9, 2, 1, 0, [b"\xaa\x80", b"\x55\x00"]))
    pal = chunk(b"PLTE", bytes([255, 0, 0, 0, 255, 0, 0, 0, 255]))
    trns = chunk(b"tRNS", bytes([255, 128, 0]))
    put("image", "palette.png", png(w, h, 8, 3, [bytes(x % 3 for x in range(w)) for y in range(h)],
                                    pal + trns))
    put("image", "interlaced.png", png(w, h, 8, 2, [bytes(v for x in range(w) for v in (x, y, 9))
                                                    for y in range(h)], interlace=1, bpp=3))
    put("image", "huge_header.png", png(200000, 200000, 8, 6, [b""]))
    if shutil.which("ffmpeg"):
        with tempfile.TemporaryDirectory() as t:
            for name, args in (("rgb.jpg", ["-f", "lavfi", "-i", "testsrc=size=16x8", "-frames:v", "1"]),
                               ("grey.jpg", ["-f", "lavfi", "-i", "testsrc=size=16x8", "-frames:v",
                                             "1", "-pix_fmt", "gray"])):
                p = os.path.join(t, name)
                subprocess.run(["ffmpeg", "-loglevel", "error", "-y"] + args + [p], check=True)
                with open(p, "rb") as f:
                    put("image", name, f.read())


# ---------------------------------------------------------------- npy
def npy(descr, shape, payload, fortran=False, version=1):
    hdr = "{'descr': '%s', 'fortran_order': %s, 'shape': %s, }" % (
        descr, "True" if fortran else "False",
        "(%s)" % (", ".join(map(str, shape)) + ("," if len(shape) == 1 else "")))
    lenfmt = "<H" if version == 1 else "<I"
    pre = 10 if version == 1 else 12
    pad = (64 - (pre + len(hdr) + 1) % 64) % 64
    hdr = hdr + " " * pad + "\n"
    return b"\x93NUMPY" + bytes([version, 0]) + struct.pack(lenfmt, len(hdr)) + hdr.encode() + payload


def npys():
    vals = [float(i) * 0.5 for i in range(17 * 2)]
    put("npy", "f8_2x17.npy", npy("<f8", (2, 17), struct.pack("<34d", *vals)))
    put("npy", "f4_fortran.npy", npy("<f4", (3, 2), struct.pack("<6f", *range(6)), fortran=True))
    put("npy", "f8_be_v2.npy", npy(">f8", (4,), struct.pack(">4d", 1, 2, 3, 4), version=2))
    put("npy", "u1_scalar_v3.npy", npy("|u1", (), b"\x07", version=3))
    put("npy", "empty.npy", npy("<f8", (0, 17), b""))


# ---------------------------------------------------------------- transforms.json
def transforms():
    pose = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]
    pose2 = [[0, 0, 1, 4], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]]
    put("transforms", "blender_style.json", json.dumps({
        "camera_angle_x": 0.69, "frames": [
            {"file_path": "img", "transform_matrix": pose},
            {"file_path": "./img.png", "transform_matrix": pose2}]}))
    put("transforms", "ngp_style.json", json.dumps({
        "fl_x": 10.0, "fl_y": 10.5, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
        "k1": 0.01, "k2": -0.002, "p1": 0.001, "p2": 0.0, "aabb_scale": 4,
        "scale": 0.33, "offset": [0.5, 0.5, 0.5],
        "frames": [{"file_path": "img.png", "transform_matrix": pose, "mask_path": "mask.png"},
                   {"file_path": "img.png", "transform_matrix": pose2, "sharpness": 20},
                   {"file_path": "missing.png", "transform_matrix": pose}]}))
    put("transforms", "nerfstudio_style.json", json.dumps({
        "camera_model": "OPENCV_FISHEYE", "fl_x": 9.0, "fl_y": 9.0, "cx": 4, "cy": 3,
        "w": 8, "h": 6, "k1": 0.1, "k2": 0.01, "k3": 0.0, "k4": 0.0,
        "frames": [{"file_path": "img.png", "transform_matrix": pose, "fl_x": 11.0, "w": 8,
                    "h": 6},
                   {"file_path": "img.png", "transform_matrix": pose2, "camera_angle_x": 1.0}]}))


# ---------------------------------------------------------------- Blender transforms_train.json
def blender():
    pose = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]
    pose2 = [[0, 0, 1, 4], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]]
    put("blender", "two_frames.json", json.dumps({
        "camera_angle_x": 0.6911112070083618, "frames": [
            {"file_path": "./r_0", "rotation": 0.012566370614359171, "transform_matrix": pose},
            {"file_path": "r_1.png", "transform_matrix": pose2}]}, indent=4))
    put("blender", "one_frame.json", json.dumps({
        "camera_angle_x": 1.2, "frames": [{"file_path": "./r_0", "transform_matrix": pose2}]}))


# ---------------------------------------------------------------- nerfstudio camera paths
def camera_paths():
    flat = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4, 0, 0, 0, 1]
    nested = [[0, 0, 1, 4], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]]
    put("camera_path", "nerfstudio.json", json.dumps({
        "keyframes": [], "camera_type": "perspective", "render_height": 48, "render_width": 64,
        "fps": 24, "seconds": 2, "smoothness_value": 0.5, "is_cycle": False,
        "camera_path": [{"camera_to_world": flat, "fov": 50, "aspect": 1.333},
                        {"camera_to_world": nested, "fov": 60, "aspect": 1.333},
                        {"camera_to_world": flat[:12], "fov": 40}]}, indent=2))
    put("camera_path", "size_from_aspect.json", json.dumps({
        "render_height": 30, "camera_path": [{"camera_to_world": nested[:3], "fov": 45,
                                              "aspect": 2.0}]}))


# ---------------------------------------------------------------- COLMAP
def colmap():
    cams_txt = ("# Camera list\n1 PINHOLE 8 6 10 10 4 3\n2 SIMPLE_RADIAL 8 6 9 4 3 0.01\n"
                "3 OPENCV 8 6 9 9 4 3 0.01 0.001 0.0001 0.0002\n"
                "4 OPENCV_FISHEYE 8 6 9 9 4 3 0.1 0.01 0 0\n5 SIMPLE_PINHOLE 8 6 9 4 3\n"
                "6 RADIAL 8 6 9 4 3 0.01 0.001\n")
    imgs_txt = ("# Image list\n"
                "1 1 0 0 0 0 0 4 1 img.png\n4.5 3.5 1 2.0 2.0 -1\n"
                "2 0.7071 0 0.7071 0 0 0 4 3 sub/b.png\n\n"
                "3 0.5 0.5 0.5 0.5 1 2 3 4 c.png\n1 1 2\n")
    pts_txt = "# 3D points\n1 0.1 0.2 0.3 255 128 0 0.5 1 0 3 1\n2 -1 0 1 1 2 3 0.1\n"
    put("colmap_text", "full.txt", cams_txt.encode() + SEP + imgs_txt.encode() + SEP + pts_txt.encode())
    put("colmap_text", "no_points.txt", cams_txt.encode() + SEP + imgs_txt.encode())

    models = {"SIMPLE_PINHOLE": (0, 3), "PINHOLE": (1, 4), "SIMPLE_RADIAL": (2, 4),
              "RADIAL": (3, 5), "OPENCV": (4, 8), "OPENCV_FISHEYE": (5, 8)}
    cams = [(1, "PINHOLE", [10, 10, 4, 3]), (2, "OPENCV", [9, 9, 4, 3, 0.01, 0.001, 0.0, 0.0]),
            (3, "OPENCV_FISHEYE", [9, 9, 4, 3, 0.1, 0.01, 0, 0]), (4, "SIMPLE_RADIAL", [9, 4, 3, 0.01])]
    cb = struct.pack("<Q", len(cams))
    for cid, model, params in cams:
        mid, n = models[model]
        assert n == len(params)
        cb += struct.pack("<iiQQ", cid, mid, 8, 6) + struct.pack("<%dd" % n, *params)
    imgs = [(1, (1, 0, 0, 0), (0, 0, 4), 1, b"img.png", [(4.5, 3.5, 1)]),
            (2, (0.7071, 0, 0.7071, 0), (0, 0, 4), 2, b"b.png", []),
            (3, (0.5, 0.5, 0.5, 0.5), (1, 2, 3), 3, b"c.png", [(1, 1, -1), (2, 2, 1)])]
    ib = struct.pack("<Q", len(imgs))
    for iid, q, t, cid, name, pts in imgs:
        ib += struct.pack("<i4d3di", iid, *q, *t, cid) + name + b"\x00" + struct.pack("<Q", len(pts))
        for x, y, p in pts:
            ib += struct.pack("<ddq", x, y, p)
    pb = struct.pack("<Q", 2)
    pb += struct.pack("<Q3d3Bd", 1, 0.1, 0.2, 0.3, 255, 128, 0, 0.5) + struct.pack("<Q", 2)
    pb += struct.pack("<iiii", 1, 0, 3, 1)
    pb += struct.pack("<Q3d3Bd", 2, -1, 0, 1, 1, 2, 3, 0.1) + struct.pack("<Q", 0)
    put("colmap_bin", "full.bin", cb + SEP + ib + SEP + pb)
    put("colmap_bin", "no_points.bin", cb + SEP + ib)


# ---------------------------------------------------------------- .nrf
def models(nerfc):
    if not nerfc or not os.path.exists(nerfc):
        print("no nerfc given: model seeds skipped")
        return
    with tempfile.TemporaryDirectory() as t:
        data = os.path.join(t, "data")
        os.makedirs(data)
        frames = []
        for i, (x, z) in enumerate(((0, 4), (4, 0), (0, -4), (-4, 0))):
            # camera at (x, 0, z) looking at the origin, +y up
            fwd = (-x / 4.0, 0.0, -z / 4.0)
            right = (-fwd[2], 0.0, fwd[0])
            m = [[right[0], 0, -fwd[0], x], [right[1], 1, -fwd[1], 0], [right[2], 0, -fwd[2], z],
                 [0, 0, 0, 1]]
            name = "r_%d.png" % i
            rows = [bytes(v for xx in range(8) for v in (xx * 30, y * 30, 100 + i * 30, 255))
                    for y in range(8)]
            with open(os.path.join(data, name), "wb") as f:
                f.write(png(8, 8, 8, 6, rows))
            frames.append({"file_path": "./r_%d" % i, "transform_matrix": m})
        for split in ("train", "val", "test"):
            with open(os.path.join(data, "transforms_%s.json" % split), "w") as f:
                json.dump({"camera_angle_x": 0.6, "frames": frames}, f)
        env = dict(os.environ, OMP_NUM_THREADS="1")
        for name, extra in (("ngp_tiny.nrf", ["--levels", "2", "--log2-table", "8", "--grid-res",
                                              "8", "--batch-samples", "1024"]),
                            ("vanilla_tiny.nrf", ["--model", "vanilla", "--width", "8", "--depth",
                                                  "2", "--samples", "4,4", "--rays", "16"])):
            run = os.path.join(t, name)
            subprocess.run([nerfc, "train", "--data", data, "--out", run, "--steps", "2",
                            "--quiet"] + extra, check=True, env=env)
            with open(os.path.join(run, "model.nrf"), "rb") as f:
                put("nrf", name, f.read())


if __name__ == "__main__":
    # python3 fuzz/make_corpus.py [NERFC] [TARGET...]: only the named targets' seeds are
    # rewritten when targets are given (the model seeds record training times, so they differ
    # from run to run)
    args = sys.argv[1:]
    nerfc = args.pop(0) if args and os.sep in args[0] else None
    makers = {"image": images, "npy": npys, "transforms": transforms, "blender": blender, "camera_path": camera_paths,
              "colmap_text": colmap, "colmap_bin": colmap, "nrf": lambda: models(nerfc)}
    for t in args or list(makers):
        if os.path.isdir(os.path.join(OUT, t)):
            shutil.rmtree(os.path.join(OUT, t))
    done = set()
    for t in args or list(makers):
        if makers[t] not in done:
            makers[t]()
            done.add(makers[t])
    for t in sorted(os.listdir(OUT)):
        print("%-12s %d seeds" % (t, len(os.listdir(os.path.join(OUT, t)))))
