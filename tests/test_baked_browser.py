#!/usr/bin/env python3
"""The baked asset end to end: a tiny model trained with --bakeable, `nerfc export baked`,
`nerfc render --baked` and `nerfc eval --baked` of it, and its page (DIR/index.html: WebGL2)
served over HTTP and opened in headless Chromium (SwiftShader), whose frame of a camera must
match `nerfc render --baked --camera-path` of the same camera (PSNR >= 35 dB), for a bounded
scene (Blender), for an unbounded one (a real capture: the lattice in contracted space) and
for a forward-facing one (LLFF, trained with NDC rays: the lattice over the NDC box).
The browser part is skipped (exit 77) without chromium, chromedriver or python3-selenium.
Usage: test_baked_browser.py PATH_TO_NERFC"""
import base64
import functools
import http.server
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import viewer_util as U  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"


def run(*args):
    return subprocess.run([NERFC] + list(args), check=True, timeout=600, capture_output=True,
                          text=True)


def page_frame(folder, profile, cam):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    handler = functools.partial(Quiet, directory=folder)
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=300,300",
              "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-first-run",
              "--user-data-dir=" + profile):
        o.add_argument(a)
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)
    drv.set_script_timeout(300)
    try:
        drv.get("http://127.0.0.1:%d/index.html" % srv.server_address[1])
        for _ in range(600):
            st = drv.execute_script("return [window.nrfReady || false, window.nrfError || null]")
            if st[0] or st[1]:
                break
            import time
            time.sleep(0.1)
        if not st[0]:
            raise RuntimeError("the page did not load the asset: %s" % st[1])
        b64 = drv.execute_script("return window.nrfRender(arguments[0])", cam)
        errs = [e for e in drv.get_log("browser") if e.get("level") == "SEVERE"]
        if errs:
            raise RuntimeError("console errors: %s" % errs[:3])
        return base64.b64decode(b64)
    finally:
        drv.quit()
        srv.shutdown()


def make_capture(d):
    """make_dataset's disk as a real capture: one instant-ngp transforms.json of all its views
    (every 8th held out), which nerfc takes as unbounded (contracted space)."""
    U.make_dataset(d)
    frames = []
    for split in ("train", "test"):
        name = os.path.join(d, "transforms_%s.json" % split)
        with open(name) as f:
            t = json.load(f)
        for fr in t["frames"]:
            fr["file_path"] += ".png"
            frames.append(fr)
        os.remove(name)
    with open(os.path.join(d, "transforms.json"), "w") as f:
        json.dump({"camera_angle_x": t["camera_angle_x"], "w": 32, "h": 32, "frames": frames}, f)


def bake(tmp, data, name, contract, steps):
    """A tiny --bakeable model of data and its export baked folder (a 128^3 lattice, not fitted
    to the views: the page is compared with the CPU, whatever the colours)."""
    run_dir = os.path.join(tmp, "run_" + name)
    run("train", "--data", data, "--out", run_dir, "--steps", str(steps), "--bakeable", *U.TINY)
    model, folder = os.path.join(run_dir, "model.nrf"), os.path.join(tmp, name + ".baked")
    out = run("export", "baked", "--model", model, "--out", folder, "--res", "128", "--fit", "0")
    assert os.path.exists(os.path.join(folder, "baked.nrf")), out.stderr
    assert os.path.exists(os.path.join(folder, "index.html")), out.stderr
    with open(os.path.join(folder, "baked.nrf"), "rb") as f:
        assert (b'"contract":1' in f.read(65536)) == contract, name
    # the page is self-contained: the renderer (view/assets/baked_gl.js) is inlined into it
    with open(os.path.join(folder, "index.html")) as f:
        page = f.read()
    assert 'src="baked_gl.js"' not in page and "window.NrfBaked = { load, create }" in page
    return model, folder


def cpu_frame(tmp, folder, c2w, w, h, fov):
    """nerfc render --baked of one camera (model frame) -> (w, h, channels, pixels)."""
    path = os.path.join(tmp, "cam.json")
    with open(path, "w") as f:
        json.dump({"camera_type": "perspective", "render_width": w, "render_height": h,
                   "fps": 1, "seconds": 1,
                   "camera_path": [{"camera_to_world": list(c2w) + [0, 0, 0, 1], "fov": fov,
                                    "aspect": 1.0}]}, f)
    cpu_dir = os.path.join(tmp, "cpu_" + os.path.basename(folder))
    run("render", "--baked", folder, "--camera-path", path, "--frame", "model", "--out", cpu_dir)
    names = sorted(n for n in os.listdir(cpu_dir) if n.endswith(".png"))
    with open(os.path.join(cpu_dir, names[0]), "rb") as f:
        return U.png_decode(f.read())


def compare(tmp, folder, c2w, label):
    """The page's frame of a camera against the CPU's: PSNR >= 35 dB, the object in view."""
    w = h = 80
    fov = 30.0
    cpu = cpu_frame(tmp, folder, c2w, w, h, fov)
    foc = 0.5 * h / math.tan(0.5 * fov * math.pi / 180)
    cam = {"c2w": c2w, "fx": foc, "fy": foc, "cx": 0.5 * w, "cy": 0.5 * h, "w": w, "h": h,
           "bg": [1, 1, 1]}
    rgb = page_frame(folder, os.path.join(tmp, "profile_" + label), cam)
    p = U.psnr((w, h, 3, rgb), cpu)
    ink = sum(1 for i in range(w * h) if min(cpu[3][cpu[2] * i:cpu[2] * i + 3]) < 240)
    diff = [abs(rgb[3 * i + k] - cpu[3][cpu[2] * i + k]) for i in range(w * h) for k in range(3)]
    print("%s: browser vs CPU baked render: %.2f dB (%d of %d pixels on the object; %d of %d "
          "values differ, by at most %d)" % (label, p, ink, w * h, sum(1 for v in diff if v),
                                             len(diff), max(diff)))
    assert ink > 300, "%s: the test camera does not see the object" % label
    return p


def main():
    with tempfile.TemporaryDirectory(prefix="nrf_baked_") as tmp:
        data = os.path.join(tmp, "data")
        U.make_dataset(data)
        model, folder = bake(tmp, data, "scene", False, 80)
        # eval --baked scores the asset like a model; --model and --baked together are refused
        ev = json.loads(run("eval", "--baked", folder, "--data", data, "--json").stdout)
        neural = json.loads(run("eval", "--model", model, "--data", data, "--json").stdout)
        print("eval: baked %.2f dB, neural %.2f dB" % (ev["psnr"], neural["psnr"]))
        # the bake counts density only where the model's occupancy grid lets its renderer sample
        # (this model's field holds faint matter all over its box, most of it in empty cells)
        # (2026-12-18: baked 17.53 dB, neural 17.05 dB)
        assert ev["psnr"] > neural["psnr"] - 1.0, (ev, neural)
        r = subprocess.run([NERFC, "eval", "--baked", folder, "--model", model, "--data", data],
                           capture_output=True, text=True)
        assert r.returncode == 2 and "--baked" in r.stderr, r.stderr
        # the same disk as a real capture: an unbounded scene, its lattice in contracted space
        cap = os.path.join(tmp, "capture")
        make_capture(cap)
        # (80 steps leave its field below the bake's density floor: 0 blocks; 200 steps: 256)
        _, cfolder = bake(tmp, cap, "capture", True, 200)
        # a forward-facing capture, trained with NDC rays: the lattice over its NDC box
        llff = os.path.join(tmp, "llff")
        U.make_llff(llff)
        # (200 steps leave this tiny field faint and fuzzy, under its bake's density floor:
        # neural 14.23 dB, baked 12.11; 600 steps: 14.85 and 14.43)
        nmodel, nfolder = bake(tmp, llff, "ndc", False, 600)
        with open(os.path.join(nfolder, "baked.nrf"), "rb") as f:
            assert b'"ndc":1' in f.read(65536)
        ev = json.loads(run("eval", "--baked", nfolder, "--data", llff, "--json").stdout)
        neural = json.loads(run("eval", "--model", nmodel, "--data", llff, "--json").stdout)
        print("NDC eval: baked %.2f dB, neural %.2f dB" % (ev["psnr"], neural["psnr"]))
        # (2026-12-25: baked 14.43 dB, neural 14.85 dB)
        assert ev["psnr"] > neural["psnr"] - 1.0, (ev, neural)
        try:
            import selenium  # noqa: F401
        except ImportError:
            print("SKIPPED (browser part): python3-selenium is not installed")
            return U.SKIP
        if not shutil.which("chromedriver") or not (shutil.which("chromium") or
                                                   shutil.which("chromium-browser")):
            print("SKIPPED (browser part): chromium or chromedriver is not installed")
            return U.SKIP
        # a camera of each, rendered on the CPU and by the page (model frame); the capture's
        # cameras sit 2.7 from its centre in the model frame, the Blender scene's 4
        p = compare(tmp, folder, U.orbit_pose((0, 0, 0), (0, 0, 1), 4.0, 0.5, 0.7), "bounded")
        assert p >= 35.0, p  # 2026-12-18: inf (every value the same)
        p = compare(tmp, cfolder, U.orbit_pose((0, 0, 0), (0, 0, 1), 2.7, 0.5, 0.7), "contracted")
        assert p >= 35.0, p
        # the NDC scene from the reference camera's place (the model frame: LLFF's recentred
        # poses look down -z), a little to the side
        p = compare(tmp, nfolder, [1, 0, 0, 0.05, 0, 1, 0, 0.02, 0, 0, 1, 0], "ndc")
        assert p >= 35.0, p
    print("passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
