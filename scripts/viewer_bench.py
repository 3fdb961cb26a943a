#!/usr/bin/env python3
"""Measures the viewer against issues 13 and 26: frames per second that reach the page while
its camera moves (an orbit), by source (neural, baked (GPU), baked (server)) and size, and the
time from a still camera to its complete side x side neural frame. One JSON line on stdout.

Two clients:
- a raw WebSocket (the default): the camera is sent at --hz (60: one per animation frame, as
  a page that is dragged sends it) and every frame the server sends counts; with a baked copy
  these are the server's baked frames (what a page without WebGL2 gets);
- --browser: the viewer's page in headless Chromium (Selenium; WebGL2 through SwiftShader
  unless the machine has a GPU Chromium uses), its canvas side x side, the camera moved on every
  animation frame by the page's own orbit hook; every picture that reaches the canvas counts
  (drawn by the page from the baked copy, or a frame from the server). --nogl opens the page
  with ?nogl (the server draws the baked copy), --gl with ?gl (the page draws it even where its
  WebGL2 runs on the CPU, as SwiftShader does, which it otherwise leaves to the server).

The viewer bakes the model in the background (nerfc view's default, which takes minutes on a
300 s lego model) or uses --baked DIR; the measurement starts once the baked copy is ready
(--no-bake: neural frames only, as before issue 26).
Usage: python3 scripts/viewer_bench.py build/nerfc MODEL.nrf [--baked DIR | --no-bake]
       [--seconds 10] [--side 512] [--hz 60] [--browser [--nogl | --gl]]"""
import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import viewer_util as U  # noqa: E402


def wait_baked(ws, hello, timeout):
    """Seconds until the baked copy is ready (0 when it was), or None (none, or it failed)."""
    b, t0 = hello.get("baked", {"state": "none"}), time.time()
    while b["state"] == "baking" and time.time() - t0 < timeout:
        try:
            op, pl = ws.recv_until(lambda op, pl: op == 1 and b'"baked"' in pl, timeout)
        except TimeoutError:
            break
        b = json.loads(pl)
    return round(time.time() - t0, 1) if b["state"] == "ready" else None


def socket_bench(a, port):
    ws = U.WS(port, token=U.page_token(port), timeout=a.bake_timeout + 60)
    _, hello = ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
    hello = json.loads(hello)
    bake_s = wait_baked(ws, hello, a.bake_timeout)
    ws.s.settimeout(60)
    sc = hello["scene"]
    centre, up, radius, fov = sc["centre"], sc["up"], sc["radius"], sc["fov"]
    elev = 0.5
    cam = {"type": "camera", "fov": fov, "w": a.side, "h": a.side, "mode": "rgb",
           "bg": [1, 1, 1], "moving": True}
    got = []  # (time, w, h, full, source) of every frame, from a reader thread

    def reader():
        try:
            while True:
                op, pl = ws.recv()
                if op == 2:
                    h = U.frame_header(pl)[0]
                    got.append((time.time(), h["w"], h["h"], h["full"], h.get("source", "neural")))
        except (EOFError, OSError):
            pass

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    t0, az = time.time(), 0.0
    while time.time() - t0 < a.seconds:
        az += 0.03 * 30 / a.hz
        ws.send_json(dict(cam, c2w=U.orbit_pose(centre, up, radius, elev, az)))
        time.sleep(1 / a.hz)
    moving = [g for g in got if t0 + 1 <= g[0] <= t0 + a.seconds]  # after the first second
    sizes = sorted((g[1], g[2]) for g in moving)
    sources = {}
    for g in moving:
        sources[g[4]] = sources.get(g[4], 0) + 1
    # the camera stops: time until its complete full-size frame
    time.sleep(2)
    n0 = len(got)
    az += 0.5
    t1 = time.time()
    ws.send_json(dict(cam, c2w=U.orbit_pose(centre, up, radius, elev, az), moving=False))
    still_s = None
    while time.time() - t1 < 300 and still_s is None:
        for g in got[n0:]:
            if g[3] and g[1] == a.side and g[4] == "neural":
                still_s = g[0] - t1
        time.sleep(0.01)
    ws.close()
    return {"client": "socket", "camera_hz": a.hz, "bake_wait_s": bake_s,
            "moving_fps": round(len(moving) / (a.seconds - 1), 2),
            "moving_frames_by_source": sources,
            "moving_frame_median": sizes[len(sizes) // 2] if sizes else None,
            "still_seconds": round(still_s, 3) if still_s else None}


def browser_bench(a, url):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    tmp = tempfile.mkdtemp(prefix="nrf_viewer_bench_")
    o = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run",
                "--window-size=%d,%d" % (a.side + 400, a.side + 200), "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--user-data-dir=" + os.path.join(tmp, "p")):
        o.add_argument(arg)
    drv = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)
    drv.set_script_timeout(a.seconds + 120)
    try:
        sw = "nogl" if a.nogl else "gl" if a.gl else ""
        drv.get(url + ("&" if "?" in url else "?") + sw if sw else url)
        # the stage (the picture) exactly side x side
        drv.execute_script("const s = document.getElementById('stage'); s.style.flex = 'none';"
                           "s.style.width = s.style.height = arguments[0] + 'px';", a.side)
        t0, st = time.time(), None
        while time.time() - t0 < a.bake_timeout:
            st = drv.execute_script("return window.nerfc && window.nerfc.state()")
            if st and st["hello"] and st["baked"]["state"] != "baking" and \
                    st["glState"] not in ("off", "loading"):
                break
            time.sleep(0.5)
        bake_s = round(time.time() - t0, 1)
        st = drv.execute_script("return window.nerfc.state()")
        if st["baked"]["state"] != "ready":
            bake_s = None
        # orbit on every animation frame for the given seconds; count what reaches the canvas
        res = drv.execute_async_script("""
          const secs = arguments[0], done = arguments[arguments.length - 1], N = window.nerfc;
          const t0 = performance.now(), c0 = N.state().counts;
          let sizes = [], last = N.state().frames, t1 = 0, c1 = null;
          function step() {
            const now = performance.now(), s = N.state();
            if (now - t0 > 1000 && !c1) { c1 = s.counts; t1 = now; last = s.frames; sizes = []; }
            if (s.frames !== last) { last = s.frames; if (s.shown) sizes.push(s.shown.w * 10000 + s.shown.h); }
            if (now - t0 > 1000 * secs) {
              const c2 = s.counts, n = {};
              for (const k in c2) n[k] = c2[k] - c1[k];
              sizes.sort((x, y) => x - y);
              const m = sizes.length ? sizes[sizes.length >> 1] : 0;
              done({counts: n, seconds: (now - t1) / 1000, median: [Math.floor(m / 10000), m % 10000],
                    label: s.label});
              N.drag(false);
              return;
            }
            N.orbit(0.03);
            requestAnimationFrame(step);
          }
          N.drag(true);
          requestAnimationFrame(step);""", a.seconds)
        total = sum(res["counts"].values())
        # the camera stops: time until the model's own frame of it is on show
        time.sleep(2)
        seq0 = drv.execute_script("return window.nerfc.state().camSeq")
        t1 = time.time()
        drv.execute_script("window.nerfc.orbit(0.5)")
        still_s = None
        while time.time() - t1 < 300:
            st = drv.execute_script("return window.nerfc.state()")
            sh = st["shown"]
            if not st["moving"] and st["camSeq"] > seq0 and sh and sh["seq"] == st["camSeq"] and \
                    sh["source"] == "neural" and sh["w"] == a.side and st["lastFrame"]["full"]:
                still_s = time.time() - t1
                break
            time.sleep(0.01)
        return {"client": "chromium" + (" ?" + sw if sw else ""), "bake_wait_s": bake_s,
                "gl": st["glState"], "moving_fps": round(total / res["seconds"], 2),
                "moving_frames_by_source": res["counts"], "moving_frame_median": res["median"],
                "moving_label": res["label"],
                "still_seconds": round(still_s, 3) if still_s is not None else None}
    finally:
        drv.quit()
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("nerfc")
    ap.add_argument("model")
    ap.add_argument("--seconds", type=float, default=10)
    ap.add_argument("--side", type=int, default=512)
    ap.add_argument("--hz", type=float, default=60, help="camera messages per second (socket)")
    ap.add_argument("--baked", help="an export baked folder instead of the background bake")
    ap.add_argument("--no-bake", action="store_true", help="neural frames only")
    ap.add_argument("--browser", action="store_true", help="the page in headless Chromium")
    ap.add_argument("--nogl", action="store_true", help="with --browser: the page's ?nogl")
    ap.add_argument("--gl", action="store_true",
                    help="with --browser: the page's ?gl (WebGL2 even where it runs on the CPU)")
    ap.add_argument("--bake-timeout", type=float, default=1800)
    a = ap.parse_args()
    port = U.free_port()
    args = [a.nerfc, "view", "--model", a.model, "--port", str(port)]
    if a.baked:
        args += ["--baked", a.baked]
    if a.no_bake:
        args += ["--no-bake"]
    p, url = U.start(args)
    try:
        r = browser_bench(a, url) if a.browser else socket_bench(a, port)
        print(json.dumps(dict({"bench": "viewer", "model": a.model, "baked": a.baked,
                               "still_side": a.side}, **r,
                              cpus=os.cpu_count(), date=time.strftime("%Y-%m-%d %H:%M"))))
    finally:
        U.stop(p)


if __name__ == "__main__":
    main()
