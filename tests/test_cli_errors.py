#!/usr/bin/env python3
"""nerfc on bad inputs: every failure exits non-zero without crashing, prints exactly one line
to stderr (starting "nerfc") naming the offending file or option, and nothing on stdout.
Usage: python3 test_cli_errors.py PATH_TO_NERFC (standard library only)."""
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check import report, summary  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"


def run(args, timeout=60):
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "2")
    p = subprocess.run([NERFC] + args, capture_output=True, text=True, errors="replace",
                       timeout=timeout, env=env)
    return p.returncode, p.stdout, p.stderr


def crashed(rc):
    return rc < 0 or rc in (134, 136, 139)


def expect_error(name, args, needles):
    """args must fail: rc > 0, no crash, nothing on stdout, one stderr line naming needles."""
    if isinstance(needles, str):
        needles = [needles]
    try:
        rc, out, err = run(args)
    except subprocess.TimeoutExpired:
        report(False, name, "timed out")
        return
    lines = err.splitlines()
    problems = []
    if crashed(rc):
        problems.append("crashed (rc %d)" % rc)
    elif rc == 0:
        problems.append("exit status 0")
    if out:
        problems.append("stdout not empty: %r" % out[:200])
    if len(lines) != 1:
        problems.append("%d stderr lines: %r" % (len(lines), err[:400]))
    elif not lines[0].startswith("nerfc"):
        problems.append("stderr does not start with 'nerfc': %r" % lines[0])
    for n in needles:
        if n not in err:
            problems.append("stderr does not name %r: %r" % (n, err[:400]))
    report(not problems, name, "; ".join(problems))


def png_rgba(path, w, h, pixels):
    """pixels: list of rows of (r, g, b, a) tuples; 8-bit RGBA PNG via zlib + struct."""
    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + bytes(v for px in row for v in px) for row in pixels)
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    with open(path, "wb") as f:
        f.write(data)


POSES = [
    # camera at (0, 0, 4) looking down -z at the origin
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]],
    # camera at (0, -4, 0) looking along +y, z up
    [[1, 0, 0, 0], [0, 0, -1, -4], [0, 1, 0, 0], [0, 0, 0, 1]],
]


def make_dataset(d, w=8, h=8, frames=None, splits=("train", "test")):
    """A tiny Blender-format dataset: per split two RGBA frames (a disk on transparent)."""
    for split in splits:
        os.makedirs(os.path.join(d, split), exist_ok=True)
        fr = []
        for k, pose in enumerate(POSES):
            rows = []
            for y in range(h):
                row = []
                for x in range(w):
                    inside = (x - w / 2 + 0.5) ** 2 + (y - h / 2 + 0.5) ** 2 < (w / 3) ** 2
                    row.append((200, 40 + 20 * k, 90, 255) if inside else (0, 0, 0, 0))
                rows.append(row)
            png_rgba(os.path.join(d, split, "r_%d.png" % k), w, h, rows)
            fr.append({"file_path": "./%s/r_%d" % (split, k), "transform_matrix": pose})
        if frames is not None:
            fr = frames
        with open(os.path.join(d, "transforms_%s.json" % split), "w") as f:
            json.dump({"camera_angle_x": 0.6911112070083618, "frames": fr}, f)


def leftovers(out_dir):
    if not os.path.isdir(out_dir):
        return []
    return [n for n in os.listdir(out_dir) if n == "model.nrf" or ".tmp." in n]


def main():
    if not os.access(NERFC, os.X_OK):
        print("nerfc not found at %s" % NERFC)
        return 1
    tmp = tempfile.mkdtemp(prefix="nrf_cli_errors_")
    try:
        return body(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def body(tmp):
    good = os.path.join(tmp, "good")
    make_dataset(good)
    run_dir = os.path.join(tmp, "run")
    # a vanilla field keeps the model file small and the run well under a second
    tiny = ["--field", "vanilla", "--steps", "1", "--mlp-width", "16", "--samples", "4,4",
            "--rays", "16", "--quiet"]
    rc, out, err = run(["train", "--data", good, "--out", run_dir] + tiny)
    model = os.path.join(run_dir, "model.nrf")
    ok = rc == 0 and os.path.isfile(model)
    report(ok, "tiny training run", "rc %d, stderr %r" % (rc, err[:400]))
    if not ok:
        summary()
        return 1
    rc, out, err = run(["info", model])
    report(rc == 0 and out and not err, "info on the good model", "rc %d %r" % (rc, err[:300]))

    # --help: exit 0, usage on stdout, nothing on stderr
    for cmd in ["train", "eval", "render", "info", "demo", "view"]:
        rc, out, err = run([cmd, "--help"])
        report(rc == 0 and out.startswith("usage: nerfc %s" % cmd) and not err,
               "%s --help" % cmd, "rc %d stdout %r stderr %r" % (rc, out[:100], err[:200]))
    rc, out, err = run(["--help"])
    report(rc == 0 and "usage: nerfc" in out and not err, "nerfc --help")
    rc, out, err = run([])
    report(rc == 2 and not out and "usage" in err, "nerfc with no arguments",
           "rc %d stdout %r" % (rc, out[:100]))

    # unknown subcommand / options
    expect_error("unknown subcommand", ["frobnicate"], "'frobnicate'")
    expect_error("unknown subcommand like an option", ["--frobnicate"], "'--frobnicate'")
    for cmd in ["train", "eval", "render", "demo", "view"]:
        expect_error("%s: unknown option" % cmd, [cmd, "--bogus-option"], "--bogus-option")
        expect_error("%s: stray argument" % cmd, [cmd, "stray"], "stray")
    expect_error("train: unknown option after good ones",
                 ["train", "--data", good, "--out", os.path.join(tmp, "x"), "--colour", "red"],
                 "--colour")
    expect_error("view: no model", ["view"], "--model")
    expect_error("view: a missing model", ["view", "--model", os.path.join(tmp, "none.nrf")],
                 "none.nrf")
    expect_error("view: a bad port", ["view", "--model", model, "--port", "70000"], "--port")
    expect_error("train: a viewer option without --viewer",
                 ["train", "--data", good, "--out", os.path.join(tmp, "x"), "--port", "7008"],
                 "--viewer")
    expect_error("info: option instead of file", ["info", "--bogus-option"], "--bogus-option")
    expect_error("info: two files", ["info", model, model], "FILE")

    # missing required options and values
    expect_error("train without --data", ["train"], "--data")
    expect_error("train without --data (with --out)", ["train", "--out", os.path.join(tmp, "y")],
                 "--data")
    expect_error("eval without options", ["eval"], "--model")
    expect_error("eval without --data", ["eval", "--model", model], "--data")
    expect_error("eval without --model", ["eval", "--data", good], "--model")
    expect_error("render without options", ["render"], "--model")
    expect_error("render without --out", ["render", "--model", model, "--orbit", "2"], "--out")
    expect_error("render with --data and --orbit",
                 ["render", "--model", model, "--data", good, "--orbit", "2", "--out",
                  os.path.join(tmp, "r")], "--orbit")
    expect_error("info without a file", ["info"], "FILE")
    for cmd, opt in [("train", "--data"), ("train", "--steps"), ("eval", "--model"),
                     ("render", "--out"), ("demo", "--out")]:
        expect_error("%s %s without a value" % (cmd, opt), [cmd, opt], opt)

    # bad option values
    base = ["train", "--data", good, "--out", os.path.join(tmp, "badval")]
    for opt, val in [("--steps", "abc"), ("--steps", "0"), ("--steps", "-5"), ("--steps", "1.5"),
                     ("--steps", "99999999999999999999999"), ("--steps", ""),
                     ("--downscale", "0"), ("--downscale", "65"), ("--rays", "0"),
                     ("--samples", "1,2"), ("--samples", "abc"), ("--samples", "8"),
                     ("--lr", "nan"), ("--lr", "inf"), ("--lr", "-1"), ("--time", "0"),
                     ("--near", "inf"), ("--far", "-2"), ("--mlp-width", "15"),
                     ("--mlp-width", "x"), ("--mlp-depth", "0"), ("--threads", "0"),
                     ("--seed", "-1"), ("--chunk", "0"), ("--background", "purple"),
                     ("--field", "zipnerf")]:
        expect_error("train %s %r" % (opt, val), base + [opt, val], opt)
    rc, out, err = run(["train", "--help"])
    for opt, val in [("--levels", "0"), ("--feat", "abc"), ("--log2-table", "99"),
                     ("--batch-samples", "-1")]:
        if opt in out:  # hash-grid options, where the build has them
            expect_error("train --field ngp %s %r" % (opt, val),
                         base + ["--field", "ngp", opt, val], opt)
    expect_error("train --downscale 3 not dividing 8x8",
                 ["train", "--data", good, "--out", os.path.join(tmp, "ds3"), "--downscale", "3",
                  "--quiet"], "transforms_train.json")
    expect_error("train --far <= --near",
                 ["train", "--data", good, "--out", os.path.join(tmp, "nf"), "--near", "5",
                  "--far", "3", "--quiet"], "--far")
    ebase = ["eval", "--model", model, "--data", good]
    for opt, val in [("--split", "bogus"), ("--downscale", "0"), ("--limit", "0"),
                     ("--background", "random"), ("--threads", "abc")]:
        expect_error("eval %s %r" % (opt, val), ebase + [opt, val], opt)
    rbase = ["render", "--model", model, "--out", os.path.join(tmp, "rv")]
    for opt, val in [("--orbit", "0"), ("--width", "-3"), ("--height", "abc"),
                     ("--background", "random")]:
        expect_error("render %s %r" % (opt, val), rbase + [opt, val], opt)
    expect_error("demo --time 1", ["demo", "--out", os.path.join(tmp, "demo"), "--time", "1"],
                 "--time")
    report(not os.path.exists(os.path.join(tmp, "demo")), "failed demo creates nothing")

    # bad datasets
    expect_error("train --data /nonexistent", ["train", "--data", "/nonexistent", "--out",
                                               os.path.join(tmp, "r1")],
                 "/nonexistent")
    report(leftovers(os.path.join(tmp, "r1")) == [], "no model after missing data")

    bad_json = os.path.join(tmp, "bad_json")
    make_dataset(bad_json)
    with open(os.path.join(bad_json, "transforms_train.json"), "w") as f:
        f.write('{"camera_angle_x": 0.69, "frames": [ {"file_path": "./train/r_0",')
    out2 = os.path.join(tmp, "r2")
    expect_error("malformed transforms_train.json",
                 ["train", "--data", bad_json, "--out", out2] + tiny,
                 os.path.join(bad_json, "transforms_train.json"))
    report(leftovers(out2) == [], "no model after malformed json", str(leftovers(out2)))

    missing_img = os.path.join(tmp, "missing_img")
    make_dataset(missing_img)
    os.remove(os.path.join(missing_img, "train", "r_1.png"))
    out3 = os.path.join(tmp, "r3")
    expect_error("dataset with a missing image",
                 ["train", "--data", missing_img, "--out", out3] + tiny, "train/r_1")
    report(leftovers(out3) == [], "no model after missing image", str(leftovers(out3)))

    corrupt_img = os.path.join(tmp, "corrupt_img")
    make_dataset(corrupt_img)
    img0 = os.path.join(corrupt_img, "train", "r_0.png")
    with open(img0, "rb") as f:
        png = f.read()
    with open(img0, "wb") as f:
        f.write(png[: len(png) // 2])
    expect_error("dataset with a truncated image",
                 ["train", "--data", corrupt_img, "--out", os.path.join(tmp, "r4")] + tiny,
                 "train/r_0.png")

    sizes = os.path.join(tmp, "sizes")
    make_dataset(sizes)
    png_rgba(os.path.join(sizes, "train", "r_1.png"), 4, 4, [[(1, 2, 3, 255)] * 4] * 4)
    expect_error("dataset with images of different sizes",
                 ["train", "--data", sizes, "--out", os.path.join(tmp, "r5")] + tiny,
                 "train/r_1.png")

    nonrigid = os.path.join(tmp, "nonrigid")
    make_dataset(nonrigid, frames=[{"file_path": "./train/r_0",
                                    "transform_matrix": [[2, 0, 0, 0], [0, 2, 0, 0],
                                                         [0, 0, 2, 4], [0, 0, 0, 1]]}])
    expect_error("dataset with a non-rigid pose",
                 ["train", "--data", nonrigid, "--out", os.path.join(tmp, "r6")] + tiny,
                 "transforms_train.json")

    # a failing train must leave an existing model untouched and no temporaries
    with open(model, "rb") as f:
        before = f.read()
    expect_error("train over an existing run with a bad dataset",
                 ["train", "--data", missing_img, "--out", run_dir, "--force"] + tiny, "train/r_1")
    with open(model, "rb") as f:
        report(f.read() == before, "existing model untouched by a failed train")
    report([n for n in os.listdir(run_dir) if ".tmp." in n] == [], "no temporaries in run dir")
    # model.nrf cannot be written (a directory is in the way): the error names it
    blocked = os.path.join(tmp, "blocked")
    os.makedirs(os.path.join(blocked, "model.nrf"))
    expect_error("train whose model.nrf is a directory",
                 ["train", "--data", good, "--out", blocked] + tiny, "model.nrf")
    report([n for n in os.listdir(blocked) if ".tmp." in n] == [],
           "no temporaries after a failed model write", str(os.listdir(blocked)))
    # --out is a regular file
    afile = os.path.join(tmp, "afile")
    with open(afile, "w") as f:
        f.write("x")
    expect_error("train --out is a file", ["train", "--data", good, "--out", afile] + tiny, "afile")

    # info on bad files
    expect_error("info on a missing file", ["info", os.path.join(tmp, "missing.nrf")],
                 os.path.join(tmp, "missing.nrf"))
    empty = os.path.join(tmp, "empty.nrf")
    open(empty, "wb").close()
    expect_error("info on an empty file", ["info", empty], empty)
    junk = os.path.join(tmp, "junk.nrf")
    with open(junk, "wb") as f:
        f.write(bytes((i * 7919 + 13) % 251 for i in range(5000)))
    expect_error("info on random bytes", ["info", junk], junk)
    expect_error("info on a directory", ["info", tmp], tmp)
    n = len(before)
    for cut in sorted({1, 4, 8, 16, 64, n // 4, n // 2, n - 100, n - 1}):
        if cut <= 0 or cut >= n:
            continue
        t = os.path.join(tmp, "trunc_%d.nrf" % cut)
        with open(t, "wb") as f:
            f.write(before[:cut])
        expect_error("info on a model truncated to %d of %d bytes" % (cut, n), ["info", t], t)
    flipped = bytearray(before)
    flipped[n // 2] ^= 0xFF
    fl = os.path.join(tmp, "flipped.nrf")
    with open(fl, "wb") as f:
        f.write(flipped)
    expect_error("info on a model with a flipped byte", ["info", fl], fl)

    # eval / render on bad models and data
    missing_model = os.path.join(tmp, "missing.nrf")
    expect_error("eval --model missing.nrf", ["eval", "--model", missing_model, "--data", good],
                 missing_model)
    expect_error("eval on a truncated model",
                 ["eval", "--model", os.path.join(tmp, "trunc_%d.nrf" % (n // 2)), "--data",
                  good], "trunc_%d.nrf" % (n // 2))
    expect_error("eval on a junk model", ["eval", "--model", junk, "--data", good], junk)
    expect_error("eval --data /nonexistent", ["eval", "--model", model, "--data", "/nonexistent"],
                 "/nonexistent")
    expect_error("eval on a split that is not there",
                 ["eval", "--model", model, "--data", good, "--split", "val"],
                 "transforms_val.json")
    expect_error("eval with a missing image",
                 ["eval", "--model", model, "--data", missing_img, "--split", "train"],
                 "train/r_1")
    expect_error("render --model missing.nrf",
                 ["render", "--model", missing_model, "--orbit", "2", "--out",
                  os.path.join(tmp, "rr")], missing_model)
    report(not os.path.exists(os.path.join(tmp, "rr")), "failed render creates no out dir")
    expect_error("render --data /nonexistent",
                 ["render", "--model", model, "--data", "/nonexistent", "--out",
                  os.path.join(tmp, "rr2")], "/nonexistent")
    expect_error("render --out is a file",
                 ["render", "--model", model, "--orbit", "1", "--width", "4", "--height", "4",
                  "--out", afile], "afile")

    expect_error("train on a folder with no dataset", ["train", "--data", tmp, "--steps", "1",
                 "--out", os.path.join(tmp, "nd")], "no dataset")
    # process: clear errors before anything runs
    expect_error("process without --out", ["process", good], "--out")
    expect_error("process on a missing folder",
                 ["process", "/nonexistent_imgs", "--out", os.path.join(tmp, "pp")],
                 "/nonexistent_imgs" if shutil.which("colmap") else "colmap")
    saved = os.environ.get("PATH", "")
    os.environ["PATH"] = "/nonexistent_bin"
    try:
        expect_error("process when colmap is not installed",
                     ["process", good, "--out", os.path.join(tmp, "pp2")], "colmap")
        expect_error("process --video when ffmpeg is not installed",
                     ["process", "--video", afile, "--out", os.path.join(tmp, "pp3")], "install")
    finally:
        os.environ["PATH"] = saved

    # render: camera paths and video
    rout = os.path.join(tmp, "rcp")
    missing_cp = os.path.join(tmp, "missing_camera_path.json")
    expect_error("render --camera-path on a missing file",
                 ["render", "--model", model, "--camera-path", missing_cp, "--out", rout],
                 missing_cp)
    broken_cp = os.path.join(tmp, "broken_camera_path.json")
    with open(broken_cp, "w") as f:
        f.write('{"render_width": 8, "render_height": 8, "camera_path": '
                '[{"camera_to_world": [1, 0,')
    expect_error("render --camera-path on truncated JSON",
                 ["render", "--model", model, "--camera-path", broken_cp, "--out", rout], broken_cp)
    with open(broken_cp, "w") as f:
        json.dump({"keyframes": [], "render_width": 8}, f)
    expect_error("render --camera-path without a camera_path array",
                 ["render", "--model", model, "--camera-path", broken_cp, "--out", rout],
                 [broken_cp, "camera_path"])
    with open(broken_cp, "w") as f:
        json.dump({"render_width": 8, "render_height": 8,
                   "camera_path": [{"camera_to_world": [1, 0, 0, 0] * 4, "fov": 50}]}, f)
    expect_error("render --camera-path with a non-rigid pose",
                 ["render", "--model", model, "--camera-path", broken_cp, "--out", rout],
                 [broken_cp, "camera_path[0]"])
    with open(broken_cp, "w") as f:
        json.dump({"camera_path": [{"camera_to_world": POSES[0], "fov": 0}]}, f)
    expect_error("render --camera-path with fov 0",
                 ["render", "--model", model, "--camera-path", broken_cp, "--out", rout],
                 [broken_cp, "fov"])
    # the scene frame: --frame and nerfstudio's dataparser_transforms.json
    good_cp = os.path.join(tmp, "good_camera_path.json")
    with open(good_cp, "w") as f:
        json.dump({"render_width": 8, "render_height": 8,
                   "camera_path": [{"camera_to_world": POSES[0], "fov": 50}]}, f)
    expect_error("render --frame bogus",
                 ["render", "--model", model, "--camera-path", good_cp, "--frame", "bogus",
                  "--out", rout], ["--frame", "bogus"])
    expect_error("render --dataparser-transforms without --camera-path",
                 ["render", "--model", model, "--orbit", "2", "--dataparser-transforms", good_cp,
                  "--out", rout], "--dataparser-transforms")
    expect_error("render --dataparser-transforms with --frame model",
                 ["render", "--model", model, "--camera-path", good_cp, "--frame", "model",
                  "--dataparser-transforms", good_cp, "--out", rout], "--frame model")
    dpt = os.path.join(tmp, "dataparser_transforms.json")
    for what, content, needle in [
            ("missing file", None, dpt),
            ("not JSON", "{\"transform\": [", dpt),
            ("no transform", json.dumps({"scale": 1.0}), "transform"),
            ("no scale", json.dumps({"transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}),
             "scale"),
            ("zero scale", json.dumps({"transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                                       "scale": 0}), "scale"),
            ("not rigid", json.dumps({"transform": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                                      "scale": 1}), "transform"),
            ("short row", json.dumps({"transform": [[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                                      "scale": 1}), "row 0")]:
        if os.path.exists(dpt):
            os.remove(dpt)
        if content is not None:
            with open(dpt, "w") as f:
                f.write(content)
        expect_error("render --dataparser-transforms: %s" % what,
                     ["render", "--model", model, "--camera-path", good_cp,
                      "--dataparser-transforms", dpt, "--out", rout], [dpt, needle])
    expect_error("export mesh --frame bogus",
                 ["export", "mesh", "--model", model, "--out", os.path.join(tmp, "m.ply"),
                  "--frame", "bogus"], "--frame")
    expect_error("export points --downscale without --data",
                 ["export", "points", "--model", model, "--out", os.path.join(tmp, "p.ply"),
                  "--downscale", "2"], "--downscale")
    expect_error("info --frame bogus", ["info", model, "--frame", "bogus"], "--frame")
    report(not os.path.exists(rout), "failed camera-path renders create no out dir")
    expect_error("render --orbit with --spiral",
                 ["render", "--model", model, "--orbit", "2", "--spiral", "2", "--out", rout],
                 "--spiral")
    expect_error("render --interpolate without --data",
                 ["render", "--model", model, "--interpolate", "5", "--out", rout], "--data")
    expect_error("render --radius without --orbit",
                 ["render", "--model", model, "--spiral", "2", "--radius", "3", "--out", rout],
                 "--radius")
    for opt, val in [("--radius", "0"), ("--elevation", "95"), ("--fps", "0"), ("--spiral", "0"),
                     ("--interpolate", "x")]:
        expect_error("render %s %r" % (opt, val), rbase + ["--orbit", "2", opt, val], opt)
    expect_error("render --depth with --video and no --out",
                 ["render", "--model", model, "--orbit", "2", "--depth", "--video",
                  os.path.join(tmp, "d.mp4")], "--out")
    video = os.path.join(tmp, "v", "orbit.mp4")
    os.environ["PATH"] = "/nonexistent_bin"
    try:
        expect_error("render --video when ffmpeg is not on PATH",
                     ["render", "--model", model, "--orbit", "2", "--width", "4", "--height", "4",
                      "--video", video], "ffmpeg")
    finally:
        os.environ["PATH"] = saved
    report(not os.path.exists(os.path.dirname(video)),
           "render --video without ffmpeg writes nothing")
    if shutil.which("ffmpeg"):
        # ffmpeg knows no container for this name and fails once frames arrive (after the
        # progress lines): the last line says so and no partial file is left behind
        vdir = os.path.join(tmp, "vbad")
        rc, out, err = run(["render", "--model", model, "--orbit", "2", "--width", "4",
                            "--height", "4", "--video", os.path.join(vdir, "out.nosuchformat")])
        last = err.splitlines()[-1] if err.splitlines() else ""
        report(rc > 0 and not crashed(rc) and not out and last.startswith("nerfc render") and
               "ffmpeg" in last, "render --video that ffmpeg cannot write",
               "rc %d stderr %r" % (rc, err[-400:]))
        left = os.listdir(vdir) if os.path.isdir(vdir) else []
        report(left == [], "failed video leaves no file", str(left))

    if summary():
        return 1
    if not shutil.which("ffmpeg"):
        # exit 77: ctest reports the test as skipped (SKIP_RETURN_CODE), not as passed
        print("SKIPPED: the failing-ffmpeg cases need ffmpeg (sh scripts/install-deps.sh)")
        return 77
    return 0


if __name__ == "__main__":
    sys.exit(main())
