"""Helpers of the mesh tests and of bench/mesh_bar.py: the Khronos glTF validator (npm
gltf-validator, under tests/mesh_tools/node_modules), a .glb's summary, and a .glb loaded by
three.js's GLTFLoader in headless Chromium (Selenium; WebGL2 through SwiftShader), served from
this machine only, rendering cameras; silhouette IoU and PSNR against RGBA ground truth."""
import base64
import functools
import http.server
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.join(HERE, "mesh_tools")
NODE_MODULES = os.path.join(TOOLS, "node_modules")
SKIP = 77


def missing_tools():
    """None when every tool is there, else what is missing (for a skip message)."""
    if not shutil.which("node"):
        return "node is not installed"
    for pkg in ("gltf-validator", "three"):
        if not os.path.isdir(os.path.join(NODE_MODULES, pkg)):
            return "npm package %s is not installed (sh scripts/install-deps.sh)" % pkg
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "python3-selenium is not installed"
    if not shutil.which("chromedriver") or not (shutil.which("chromium") or
                                               shutil.which("chromium-browser")):
        return "chromium or chromedriver is not installed"
    return None


def validate(path):
    """The validator's summary of a .glb / .gltf: numErrors, numWarnings, messages..."""
    r = subprocess.run(["node", os.path.join(TOOLS, "validate.cjs"), path], capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError("gltf-validator did not run: %s" % r.stderr.strip())
    return json.loads(r.stdout)


def glb_json(path):
    """The JSON chunk of a .glb, checked against the container's layout."""
    with open(path, "rb") as f:
        data = f.read()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and length == len(data), (magic, version, length)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    return json.loads(data[20:20 + jlen].decode("utf-8"))


def glb_triangles(path):
    doc = glb_json(path)
    prim = doc["meshes"][0]["primitives"][0]
    return doc["accessors"][prim["indices"]]["count"] // 3


def gltf_axes(up=(0.0, 0.0, 1.0)):
    """The rotation export/gltf.c applies: the smallest rotation taking up to +z, then
    (x, y, z) -> (x, z, -y)."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    ax = np.cross(u, z)
    s, c = np.linalg.norm(ax), u[2]
    A = np.eye(3)
    if s > 1e-7:
        k = ax / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        A = np.eye(3) + s * K + (1 - c) * K @ K
    elif c < 0:
        A = np.diag([1.0, -1.0, -1.0])
    B = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    return B @ A


class Browser:
    """A .glb or .gltf (its folder served with it) in three.js in headless Chromium:
    with Browser(path) as b: b.render(...)"""

    def __init__(self, glb):
        self.glb = os.path.abspath(glb)

    def __enter__(self):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        self.tmp = tempfile.mkdtemp(prefix="nrf_mesh_web_")
        serve = os.path.join(self.tmp, "www")
        os.makedirs(serve)
        os.symlink(os.path.join(NODE_MODULES, "three"), os.path.join(serve, "three"))
        shutil.copy(os.path.join(TOOLS, "render.html"), os.path.join(serve, "index.html"))
        name = os.path.basename(self.glb)
        # the model and the files beside it (a .gltf's .bin and .png)
        folder = os.path.dirname(self.glb)
        for f in os.listdir(folder):
            if os.path.isfile(os.path.join(folder, f)) and f != "index.html":
                os.symlink(os.path.join(folder, f), os.path.join(serve, f))

        class Quiet(http.server.SimpleHTTPRequestHandler):
            def log_message(self, *a):
                pass

        handler = functools.partial(Quiet, directory=serve)
        self.srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=self.srv.serve_forever, daemon=True).start()
        o = webdriver.ChromeOptions()
        for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                  "--window-size=900,900", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--no-first-run",
                  "--user-data-dir=" + os.path.join(self.tmp, "profile")):
            o.add_argument(a)
        o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.drv = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)
        self.drv.set_script_timeout(600)
        self.drv.set_page_load_timeout(600)
        try:
            self.drv.get("http://127.0.0.1:%d/index.html?model=%s" %
                         (self.srv.server_address[1], name))
            st = [False, None]
            for _ in range(6000):
                st = self.drv.execute_script(
                    "return [window.nrfReady || false, window.nrfError || null]")
                if st[0] or st[1]:
                    break
                time.sleep(0.1)
            if not st[0]:
                raise RuntimeError("three.js did not load %s: %s" % (name, st[1]))
            self.info = self.drv.execute_script("return window.nrfInfo")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def render(self, c2w_gltf, fovy_deg, w, h):
        """RGBA float [h][w][4] in [0, 1] (rgb premultiplied by coverage)."""
        c2w = [float(v) for row in np.asarray(c2w_gltf).reshape(4, 4) for v in row]
        b64 = self.drv.execute_script("return window.nrfRender(arguments[0])",
                                      {"c2w": c2w, "fovy": fovy_deg, "w": w, "h": h})
        px = np.frombuffer(base64.b64decode(b64), dtype=np.uint8).reshape(h, w, 4)
        return px.astype(np.float64) / 255.0

    def errors(self):
        return [e for e in self.drv.get_log("browser") if e.get("level") == "SEVERE"]

    def __exit__(self, *exc):
        try:
            self.drv.quit()
        except Exception:
            pass
        self.srv.shutdown()
        shutil.rmtree(self.tmp, ignore_errors=True)


def score(render, gt):
    """(silhouette IoU, PSNR on white) of a render (premultiplied RGBA) against a ground-truth
    RGBA image (straight alpha), both float [h][w][4] in [0, 1]."""
    a = render[..., 3]
    pred = render[..., :3] + (1.0 - a)[..., None]
    ga = gt[..., 3]
    want = gt[..., :3] * ga[..., None] + (1.0 - ga)[..., None]
    m1, m2 = a > 0.5, ga > 0.5
    union = np.logical_or(m1, m2).sum()
    iou = np.logical_and(m1, m2).sum() / union if union else 1.0
    mse = float(np.mean((np.clip(pred, 0, 1) - want) ** 2))
    psnr = 10 * np.log10(1.0 / mse) if mse > 0 else float("inf")
    return float(iou), float(psnr)


def read_png_rgba(path):
    sys.path.insert(0, HERE)
    import viewer_util as U
    with open(path, "rb") as f:
        w, h, c, data = U.png_decode(f.read())
    px = np.frombuffer(bytes(data), dtype=np.uint8).reshape(h, w, c).astype(np.float64) / 255.0
    if c == 3:
        px = np.concatenate([px, np.ones((h, w, 1))], axis=2)
    return px
