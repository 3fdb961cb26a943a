#!/usr/bin/env python3
"""The viewer in a real browser: headless Chromium driven by Selenium (Debian's chromium,
chromium-driver and python3-selenium).
- `nerfc view`: the page loads with no console error and the first frame arrives; a mouse drag
  changes the camera and the picture; the full-resolution still of a given camera, asked for
  losslessly (PNG), matches `nerfc render --camera-path` of that camera (PSNR >= 45 dB); a camera
  path made in the page (keyframes from the training cameras, downloaded as camera_path.json)
  renders with `nerfc render --camera-path`, its end frames matching the page's stills of the
  keyframes; a screenshot of the page is written (NRF_VIEWER_SCREENSHOT, for the README).
- only the viewer's own page: a page served from another port (Python's http.server) cannot
  open the viewer's WebSocket, without the token, with a guessed one or even with the real one
  (its Origin is not the viewer's), nor read the viewer's page; a name of another site that
  resolves to 127.0.0.1 (DNS rebinding, by Chromium's host resolver rules) gets 403, no page;
- `nerfc train --viewer`: the stats advance (step, loss, chart history), pause holds the step,
  resume lets it go on, and frames of the model in training arrive; a second page's share and
  pause show in the first, and closing the second page while it pauses lets training go on
  within a second.
- the baked copy (`nerfc view --model M --baked DIR`, a tiny --bakeable model of a capture whose
  scene frame turns, scales and moves it): a page whose WebGL2 runs on the CPU (SwiftShader)
  leaves it to the server; with ?gl the page draws it with WebGL2 anyway; while the camera moves every picture on show is the page's own baked one and the page says "baked
  (GPU)", that picture is the copy as `nerfc render --baked --camera-path` renders the same camera
  (PSNR >= 30 dB), and when the camera stops the model's own frame replaces it ("neural"); with
  ?nogl the server draws the copy: full-size frames (max_res on the long side) while moving,
  "baked (server)", then "neural".
Skipped (exit 77) without chromium, chromedriver or selenium.
Usage: test_viewer.py PATH_TO_NERFC"""
import base64
import functools
import http.server
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check import report, summary  # noqa: E402
import viewer_util as U  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"


def browser(tmp):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=900,600",
              "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
              # WebGL2 on the CPU, for the page's renderer of the baked copy
              "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
              "--user-data-dir=" + os.path.join(tmp, "profile"),
              # names of another site that resolve to this machine (DNS rebinding)
              "--host-resolver-rules=MAP *.attacker.example 127.0.0.1"):
        o.add_argument(a)
    o.add_experimental_option("prefs", {"download.default_directory": tmp,
                                        "download.prompt_for_download": False})
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)
    drv.set_script_timeout(300)
    return drv


def state(drv):
    return drv.execute_script("return window.nerfc ? window.nerfc.state() : null")


def wait_for(drv, cond, timeout, what):
    t0, st = time.time(), None
    while time.time() - t0 < timeout:
        st = state(drv)
        if st and cond(st):
            return st
        time.sleep(0.2)
    raise TimeoutError("%s: not within %d s (state %s)" % (what, timeout, json.dumps(st)[:400]))


def still(drv, c2w, fov, w, h):
    b64 = drv.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "window.nerfc.still({c2w: arguments[0], fov: arguments[1], w: arguments[2], h: arguments[3],"
        " format: 'png', mode: 'rgb', bg: [1, 1, 1]}).then(done);", c2w, fov, w, h)
    return base64.b64decode(b64)


def console_errors(drv):
    return [e for e in drv.get_log("browser") if e.get("level") == "SEVERE"]


def write_path(path, cams, w, h):
    """A camera_path.json with the given (c2w 3x4 row-major, fov) entries."""
    with open(path, "w") as f:
        json.dump({"camera_type": "perspective", "render_width": w, "render_height": h, "fps": 1,
                   "seconds": len(cams),
                   "camera_path": [{"camera_to_world": list(c) + [0, 0, 0, 1], "fov": fov,
                                    "aspect": w / h} for c, fov in cams]}, f)


# A page of another origin (another port of this machine) that tries the viewer's socket and page.
FOREIGN_PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>another page</title></head><body><script>
const q = new URLSearchParams(location.search), port = q.get('port'), token = q.get('token');
window.results = {};
function attempt(name, url) {
  const r = window.results[name] = {opened: false, messages: 0, done: false};
  let ws;
  try { ws = new WebSocket(url); } catch (e) { r.error = String(e); r.done = true; return; }
  ws.onopen = () => { r.opened = true; };
  ws.onmessage = () => { r.messages++; };
  ws.onclose = () => { r.done = true; };
}
attempt('without the token', 'ws://127.0.0.1:' + port + '/ws');
attempt('with a guessed token', 'ws://127.0.0.1:' + port + '/ws?token=' + '0'.repeat(32));
attempt('with the real token', 'ws://127.0.0.1:' + port + '/ws?token=' + token);
attempt('through localhost', 'ws://localhost:' + port + '/ws?token=' + token);
const f = window.results['reading the page'] = {done: false};
fetch('http://127.0.0.1:' + port + '/').then((r) => r.text()).then(
  (t) => { f.token = t.includes(token); f.done = true; },
  (e) => { f.error = String(e); f.done = true; });
</script></body></html>
"""


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def foreign_page_tests(drv, tmp, model):
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--threads", "2",
                      "--max-res", "64"])
    site = os.path.join(tmp, "foreign")
    os.makedirs(site, exist_ok=True)
    with open(os.path.join(site, "page.html"), "w") as f:
        f.write(FOREIGN_PAGE)
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                          functools.partial(QuietHandler, directory=site))
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        drv.get(url)
        wait_for(drv, lambda s: s["connected"] and s["hello"], 120, "the viewer's own page")
        token = drv.execute_script(
            "return (document.querySelector('meta[name=\"nerfc-token\"]') || {}).content || ''")
        report(len(token) == 32, "the viewer's page carries its token", "%r" % token)
        # even the real token (as if it had leaked) does not let another origin in
        drv.get("http://127.0.0.1:%d/page.html?port=%d&token=%s" % (srv.server_port, port, token))
        t0, res = time.time(), None
        while time.time() - t0 < 20:
            res = drv.execute_script("return window.results")
            if res and all(r["done"] for r in res.values()):
                break
            time.sleep(0.2)
        time.sleep(1)  # a socket that opened would have had its hello by now
        res = drv.execute_script("return window.results")
        for name, r in sorted(res.items()):
            if name == "reading the page":
                report(r["done"] and not r.get("token"),
                       "a page from another port cannot read the viewer's page", "%r" % r)
            else:
                report(not r["opened"] and r["messages"] == 0,
                       "a page from another port cannot open the socket %s" % name, "%r" % r)
        # DNS rebinding: the control (another site's name reaches this machine), then the attack
        drv.get("http://page.attacker.example:%d/page.html?port=1" % srv.server_port)
        report(drv.title == "another page", "a name of another site resolves to this machine",
               "title %r" % drv.title)
        for host in ("127.0.0.1.attacker.example", "rebind.attacker.example"):
            drv.get("http://%s:%d/" % (host, port))
            time.sleep(1)
            served = drv.execute_script("return !!window.nerfc")
            report(not served and "Forbidden" in drv.page_source,
                   "the viewer refuses %s (403, no page)" % host, drv.page_source[:200])
    finally:
        srv.shutdown()
        srv.server_close()
        drv.get_log("browser")  # the refusals above are console errors of those pages
        rc = U.stop(p)
        report(rc == 0, "nerfc view stops on Ctrl-C", "rc %r" % rc)


def view_tests(drv, tmp, model):
    model_is_tiny = not os.environ.get("NRF_VIEWER_MODEL")
    port = U.free_port()
    # refined frames of 192 pixels at most: the test runs on a busy two-core machine
    p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--threads", "2",
                      "--max-res", "192"])
    try:
        t0 = time.time()
        drv.get(url)
        st = wait_for(drv, lambda s: s["frames"] > 0, 300, "first frame")
        print("first frame after %.1f s: %r" % (time.time() - t0, st["lastFrame"]))
        report(True, "the first frame arrives")
        st = wait_for(drv, lambda s: s["lastFrame"]["full"] == 1, 120, "full-size frame")
        errs = console_errors(drv)
        report(not errs, "the page loads with no console error", "%r" % errs)

        # a drag changes the camera and the picture
        from selenium.webdriver.common.action_chains import ActionChains
        from selenium.webdriver.common.by import By
        d0, c0, seq0 = drv.execute_script("return window.nerfc.digest()"), st["c2w"], \
            st["lastFrame"]["seq"]
        canvas = drv.find_element(By.ID, "view")
        ActionChains(drv).move_to_element(canvas).click_and_hold().move_by_offset(40, 10) \
            .move_by_offset(60, 15).move_by_offset(40, 5).release().perform()
        st = wait_for(drv, lambda s: s["lastFrame"]["seq"] > seq0 and s["lastFrame"]["full"] == 1,
                      120, "a frame after the drag")
        d1 = drv.execute_script("return window.nerfc.digest()")
        moved = max(abs(a - b) for a, b in zip(c0, st["c2w"]))
        report(moved > 0.05, "a drag changes the camera", "largest pose change %.3g" % moved)
        report(d1 != d0, "a drag changes the picture")

        # the lossless still of a camera matches nerfc render of it
        w, h, fov, c2w = 96, 72, st["fov"], st["c2w"]
        png = still(drv, c2w, fov, w, h)
        a = U.png_decode(png)
        cp = os.path.join(tmp, "one_camera.json")
        write_path(cp, [(c2w, fov)], w, h)
        b = U.render_camera_path(NERFC, model, cp, os.path.join(tmp, "render_one"))[0]
        q = U.psnr(a, b)
        print("still vs nerfc render: %.2f dB" % q)
        report(q >= 45, "the lossless still matches nerfc render (>= 45 dB)", "%.2f dB" % q)

        # a camera path made in the page: two training cameras as keyframes, downloaded
        drv.find_element(By.ID, "kf-w").clear()
        drv.find_element(By.ID, "kf-w").send_keys("64")
        drv.find_element(By.ID, "kf-h").clear()
        drv.find_element(By.ID, "kf-h").send_keys("48")
        drv.find_element(By.ID, "kf-sec").clear()
        drv.find_element(By.ID, "kf-sec").send_keys("1")
        drv.find_element(By.ID, "kf-fps").clear()
        drv.find_element(By.ID, "kf-fps").send_keys("5")
        hello = drv.execute_script("return window.nerfc.hello()")
        # the tiny model's 8 training views; another model (NRF_VIEWER_MODEL) at least one
        report(len(hello["cameras"]) == 8 if model_is_tiny else len(hello["cameras"]) >= 1,
               "the training cameras are sent for the frustums",
               "%d cameras" % len(hello["cameras"]))
        keys = []
        for k in (0, 2):
            drv.execute_script("window.nerfc.jumpTo(arguments[0])", k)
            time.sleep(0.3)
            drv.find_element(By.ID, "kf-add").click()
            s = state(drv)
            keys.append((s["c2w"], s["fov"]))
        # a screenshot for the README: the scene from further out, with the frustums and path
        seq = state(drv)["lastFrame"]["seq"]
        drv.execute_script("window.nerfc.setPose(window.nerfc.hello().scene.start);"
                           "window.nerfc.zoom(1.6); window.scrollTo(0, 0);"
                           "document.getElementById('panel').scrollTop = 0")
        wait_for(drv, lambda s: s["lastFrame"]["seq"] > seq and s["lastFrame"]["full"] == 1, 120,
                 "a frame for the screenshot")
        shot = os.environ.get("NRF_VIEWER_SCREENSHOT") or os.path.join(tmp, "viewer.png")
        drv.save_screenshot(shot)
        report(os.path.getsize(shot) > 10000, "a screenshot of the page is written", shot)
        dl = os.path.join(tmp, "camera_path.json")
        drv.find_element(By.ID, "kf-save").click()
        t0 = time.time()
        while not os.path.exists(dl) and time.time() - t0 < 30:
            time.sleep(0.2)
        time.sleep(0.5)
        if report(os.path.exists(dl), "the page downloads camera_path.json"):
            with open(dl) as f:
                path = json.load(f)
            report(len(path["camera_path"]) == 5 and path["render_width"] == 64,
                   "the path has seconds x fps entries at the size asked for",
                   "%d entries, %r wide" % (len(path["camera_path"]), path["render_width"]))
            frames = U.render_camera_path(NERFC, model, dl, os.path.join(tmp, "render_path"))
            report(len(frames) == 5, "nerfc render --camera-path renders the page's path",
                   "%d frames" % len(frames))
            for name, (c2w, fov), fr in (("first", keys[0], frames[0]),
                                         ("last", keys[1], frames[-1])):
                q = U.psnr(U.png_decode(still(drv, c2w, fov, 64, 48)), fr)
                report(q >= 45, "the path's %s frame is its keyframe (>= 45 dB)" % name,
                       "%.2f dB" % q)
        errs = console_errors(drv)
        report(not errs, "no console error after all of it", "%r" % errs)
    finally:
        rc = U.stop(p)
        report(rc == 0, "nerfc view stops on Ctrl-C", "rc %r" % rc)


def train_tests(drv, tmp, data):
    port = U.free_port()
    run = os.path.join(tmp, "run_viewer")
    p, url = U.start([NERFC, "train", "--data", data, "--out", run, "--time", "600", "--viewer",
                      "--port", str(port), "--viewer-share", "0.5", "--max-res", "96"] +
                     U.TINY_VIEWER)
    try:
        drv.get(url)
        st = wait_for(drv, lambda s: s["stats"] and s["stats"]["training"] and
                      s["stats"]["step"] > 0, 300, "training stats")
        s1 = st["stats"]["step"]
        st = wait_for(drv, lambda s: s["stats"]["step"] > s1 + 5, 60, "the step advancing")
        report(True, "the stats advance during train --viewer")
        report(st["stats"]["loss"] > 0 and st["history"] > 1, "loss and the chart's history",
               "%r" % st["stats"])
        st = wait_for(drv, lambda s: s["frames"] > 0, 120, "a frame while training")
        report(st["lastFrame"]["step"] > 0, "frames come from the model in training",
               "%r" % st["lastFrame"])
        from selenium.webdriver.common.by import By
        drv.find_element(By.ID, "pause").click()
        st = wait_for(drv, lambda s: s["stats"]["paused"], 30, "paused")
        time.sleep(1.5)
        a = state(drv)["stats"]["step"]
        time.sleep(2)
        b = state(drv)["stats"]["step"]
        report(a == b, "pause holds the step", "%d -> %d" % (a, b))
        drv.find_element(By.ID, "pause").click()
        wait_for(drv, lambda s: s["stats"]["step"] > b + 3, 60, "the step after resume")
        report(True, "resume lets training go on")

        # a second page: the share and pause it sets show in the first; closing it ends its pause
        # (within a second, plus a step where the machine is so busy that a step takes longer)
        t0, m0 = time.time(), state(drv)["stats"]
        time.sleep(2)
        m1 = state(drv)["stats"]
        step_s = ((m1["elapsed"] - m0["elapsed"]) / (m1["step"] - m0["step"])
                  if m1["step"] > m0["step"] else time.time() - t0)
        first = drv.current_window_handle
        drv.switch_to.new_window("tab")
        second = drv.current_window_handle
        drv.get(url)
        wait_for(drv, lambda s: s["stats"] and s["stats"]["training"], 120, "the second page")
        drv.execute_script("const e = document.getElementById('share'); e.value = 0.6;"
                           "e.dispatchEvent(new Event('input'));"
                           "e.dispatchEvent(new Event('change'));")
        drv.find_element(By.ID, "pause").click()
        wait_for(drv, lambda s: s["stats"]["paused"], 30, "paused by the second page")
        drv.switch_to.window(first)
        t0, shown = time.time(), None
        while time.time() - t0 < 30:
            shown = drv.execute_script("return ['share', 'share-v', 'pause'].map("
                                       "(id) => document.getElementById(id).value ||"
                                       " document.getElementById(id).textContent)")
            if shown[0] == "0.6" and shown[2] == "Resume training":
                break
            time.sleep(0.2)
        report(shown[:2] == ["0.6", "0.6"], "a share set in one page shows in the other",
               "%r" % shown)
        report(shown[2] == "Resume training", "a pause by one page shows in the other",
               "%r" % shown)
        t0, a, b = time.time(), state(drv)["stats"]["step"], None
        while time.time() - t0 < 30:  # the step in progress when the pause came ends first
            time.sleep(1.5)
            b = state(drv)["stats"]["step"]
            if a == b:
                break
            a = b
        report(a == b, "the second page's pause holds training", "%d -> %d" % (a, b))
        drv.switch_to.window(second)
        drv.close()
        t0 = time.time()
        drv.switch_to.window(first)
        dt, st = None, None
        while time.time() - t0 < 60:
            st = state(drv)
            if st["stats"]["step"] > b:
                dt = time.time() - t0
                break
            time.sleep(0.05)
        if dt is not None:
            print("training went on %.2f s after the pausing page closed (a step: %.3f s)"
                  % (dt, step_s))
        report(dt is not None and dt < 1.0 + step_s,
               "training goes on within a second of the pausing page closing",
               "after %s s, step %d -> %d, a step %.3f s"
               % ("%.2f" % dt if dt else "> 60", b, st["stats"]["step"], step_s))
        errs = console_errors(drv)
        report(not errs, "no console error while training", "%r" % errs)
    finally:
        rc = U.stop(p)
        report(rc == 130, "Ctrl-C stops train --viewer with 130 (model saved)", "rc %r" % rc)
        report(os.path.exists(os.path.join(run, "model.nrf")), "the model is saved")


ORBIT = """
  // holds the camera as a drag does and orbits it for the given seconds, a step on every
  // animation frame, recording what is on show after each step: {source, moving, label, w, h}
  const secs = arguments[0], done = arguments[arguments.length - 1], N = window.nerfc, seen = [];
  const t0 = performance.now();
  let last = N.state().frames;
  function step() {
    const s = N.state();
    if (s.frames !== last) {
      last = s.frames;
      // after the first half second (a frame of the still camera before may still arrive)
      if (performance.now() - t0 > 500)
        seen.push({source: s.shown.source, moving: s.moving, label: s.label, w: s.shown.w, h: s.shown.h});
    }
    if (performance.now() - t0 > 1000 * secs) {
      N.drag(false);
      return done(seen);
    }
    N.orbit(0.02);
    requestAnimationFrame(step);
  }
  N.drag(true);
  requestAnimationFrame(step);"""


# a picture of 200x150 (SwiftShader draws a page-sized one in about a second on a busy machine)
STAGE = ("const s = document.getElementById('stage'); s.style.flex = 'none';"
         "s.style.width = '200px'; s.style.height = '150px';")


def baked_tests(drv, tmp):
    cap = os.path.join(tmp, "capture")
    U.make_capture(cap)
    model, folder = U.train_tiny_baked(NERFC, tmp, cap, extra=["--bounded"], name="capture_baked")
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", model, "--baked", folder, "--port", str(port),
                      "--threads", "2", "--max-res", "96"])
    try:
        # this browser's WebGL2 is SwiftShader, on the CPU: the page leaves the copy to nerfc
        drv.get(url)
        st = wait_for(drv, lambda s: s["glState"] not in ("off", "loading") and s["frames"] > 0,
                      120, "the page hearing of the baked copy")
        report(st["glState"] == "unavailable" and "CPU" in st["glError"],
               "a page whose WebGL2 runs on the CPU leaves the baked copy to the server",
               "%s: %s" % (st["glState"], st["glError"]))
        # ?gl: the page draws it anyway
        drv.get(url + "?gl")
        drv.execute_script(STAGE)
        st = wait_for(drv, lambda s: s["glState"] not in ("off", "loading") and s["frames"] > 0,
                      120, "the page loading the baked copy")
        report(st["glState"] == "ready", "with ?gl the page draws the baked copy with WebGL2",
               "%s: %s" % (st["glState"], st["glError"]))
        hello = drv.execute_script("return window.nerfc.hello()")
        fr = hello["scene"]["frame"]
        report(abs(fr[0] - 1) > 0.1 and abs(fr[3]) + abs(fr[7]) + abs(fr[11]) > 0.1,
               "the capture's frame scales and moves it (so the test sees the page apply it)",
               "%r" % fr)
        seen = drv.execute_async_script(ORBIT, 4)
        moving = [e for e in seen if e["moving"]]
        report(len(moving) >= 3 and all(e["source"] == "gpu" and e["label"] == "baked (GPU)"
                                        for e in moving),
               "while the camera moves the page shows its own baked pictures, 'baked (GPU)'",
               "%d pictures: %r" % (len(moving), [(e["source"], e["label"]) for e in seen][:12]))
        shot = drv.execute_script("return window.nerfc.glRead()")
        st = wait_for(drv, lambda s: not s["moving"] and s["source"] == "neural", 120,
                      "the model's frame once the camera stops")
        report(st["label"] == "neural" and st["lastFrame"]["full"] and
               st["lastFrame"]["source"] == "neural",
               "when it stops the model's own frame replaces it, 'neural'", "%r" % st["shown"])
        if report(shot is not None, "the page's baked picture can be read"):
            c = shot["cam"]
            cp = os.path.join(tmp, "gl_camera.json")
            write_path(cp, [(c["c2w"], c["fov"])], c["w"], c["h"])
            out = os.path.join(tmp, "render_gl")
            subprocess.run([NERFC, "render", "--baked", folder, "--camera-path", cp, "--out", out,
                            "--threads", "2"], check=True, timeout=600, capture_output=True,
                           env=U.PASSIVE)
            ref = U.png_decode(open(os.path.join(out, sorted(os.listdir(out))[0]), "rb").read())
            page = (c["w"], c["h"], 3, base64.b64decode(shot["rgb"]))
            q = U.psnr(page, ref)
            print("the page's baked picture vs nerfc render --baked: %.2f dB" % q)
            report(q >= 30, "the page's baked picture is the copy nerfc renders of the same camera "
                            "(>= 30 dB)", "%.2f dB" % q)

        # ?nogl: the server draws the copy, at the page's size with max_res on the long side
        drv.get(url + "?nogl")
        drv.execute_script(STAGE)
        st = wait_for(drv, lambda s: s["glState"] not in ("off", "loading") and s["frames"] > 0
                      and s["w"] == 200, 120, "the ?nogl page")
        report(st["glState"] == "unavailable" and st["glError"] == "?nogl",
               "with ?nogl the page leaves the copy to the server", "%r" % st["glState"])
        w, h = st["w"], st["h"]
        sc = min(1.0, 96.0 / max(w, h))
        want = (int(w * sc + 0.5), int(h * sc + 0.5))
        seen = drv.execute_async_script(ORBIT, 4)
        moving = [e for e in seen if e["moving"]]
        report(len(moving) >= 2 and all(e["source"] == "server" and (e["w"], e["h"]) == want and
                                        e["label"] == "baked (server)" for e in moving),
               "while it moves the server's baked frames come at full size, 'baked (server)'",
               "want %r: %r" % (want, [(e["source"], e["label"], e["w"], e["h"]) for e in seen][:12]))
        st = wait_for(drv, lambda s: not s["moving"] and s["source"] == "neural", 120,
                      "the model's frame once the camera stops (?nogl)")
        report(st["label"] == "neural" and (st["shown"]["w"], st["shown"]["h"]) == want,
               "then the model's own frame, 'neural'", "%r" % st["shown"])
        errs = console_errors(drv)
        report(not errs, "no console error with the baked copy", "%r" % errs)
    finally:
        rc = U.stop(p)
        report(rc == 0, "nerfc view --baked stops on Ctrl-C", "rc %r" % rc)


def main():
    try:
        import selenium  # noqa: F401
    except ImportError:
        print("SKIPPED: python3-selenium is not installed (sh scripts/install-deps.sh)")
        return U.SKIP
    if not shutil.which("chromedriver") or not (shutil.which("chromium") or
                                               shutil.which("chromium-browser")):
        print("SKIPPED: chromium or chromedriver is not installed (sh scripts/install-deps.sh)")
        return U.SKIP
    with tempfile.TemporaryDirectory(prefix="nrf_viewer_") as tmp:
        data, model = U.train_tiny(NERFC, tmp)
        # NRF_VIEWER_MODEL=FILE.nrf: the view tests (and the screenshot) on another model
        view_model = os.environ.get("NRF_VIEWER_MODEL") or model
        drv = browser(tmp)
        try:
            for t in (view_tests, foreign_page_tests, train_tests):
                try:
                    t(drv, tmp, data if t is train_tests else view_model)
                except (TimeoutError, RuntimeError) as e:
                    report(False, t.__name__, str(e))
            try:
                baked_tests(drv, tmp)
            except (TimeoutError, RuntimeError, subprocess.CalledProcessError) as e:
                report(False, "baked_tests", str(e))
        finally:
            drv.quit()
    return 1 if summary() else 0


if __name__ == "__main__":
    sys.exit(main())
