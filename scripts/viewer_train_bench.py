#!/usr/bin/env python3
"""Issue 13's training bar: `nerfc train ... --viewer` with one page connected whose camera orbits
(sent at 30 Hz) for the whole run, then `nerfc eval` of the model; prints one JSON line with the
test PSNR, the frames the page received and the run's steps. Compare with the same train command
without --viewer (bench/e2e.sh lego300).
Usage: python3 scripts/viewer_train_bench.py build/nerfc DATA OUT [--time 300] [--share 0.25]"""
import argparse
import json
import os
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import viewer_util as U  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("nerfc")
    ap.add_argument("data")
    ap.add_argument("out")
    ap.add_argument("--time", type=float, default=300)
    ap.add_argument("--share", type=float, default=0.25)
    a = ap.parse_args()
    port = U.free_port()
    p, url = U.start([a.nerfc, "train", "--data", a.data, "--time", str(a.time), "--out", a.out,
                      "--force", "--viewer", "--viewer-share", str(a.share), "--port", str(port)])
    frames = [0]
    try:
        ws = U.WS(port, token=U.page_token(port))
        _, hello = ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
        sc = json.loads(hello)["scene"]
        cam = {"type": "camera", "fov": sc["fov"], "w": 512, "h": 512, "mode": "rgb",
               "bg": [1, 1, 1], "moving": True}

        def reader():
            try:
                while True:
                    op, _ = ws.recv()
                    if op == 2:
                        frames[0] += 1
            except (EOFError, OSError):
                pass

        threading.Thread(target=reader, daemon=True).start()
        az = 0.0
        while p.poll() is None:
            az += 0.03
            try:
                ws.send_json(dict(cam, c2w=U.orbit_pose(sc["centre"], sc["up"], sc["radius"], 0.5,
                                                      az)))
            except OSError:
                break
            time.sleep(1 / 30)
    finally:
        p.wait()
    ev = subprocess.run([a.nerfc, "eval", "--model", os.path.join(a.out, "model.nrf"), "--data",
                         a.data, "--json"], capture_output=True, text=True, check=True)
    o = json.loads(ev.stdout)
    end = None
    with open(os.path.join(a.out, "metrics.jsonl")) as f:
        for line in f:
            r = json.loads(line)
            if r.get("event") == "end":
                end = r
    print(json.dumps({"bench": "viewer_train", "time": a.time, "share": a.share,
                      "test_psnr": round(o["psnr"], 3), "test_ssim": round(o["ssim"], 4),
                      "steps": end["step"] if end else None, "frames_received": frames[0],
                      "date": time.strftime("%Y-%m-%d %H:%M")}))


if __name__ == "__main__":
    main()
