#!/usr/bin/env python3
"""Measures the viewer against issue 13's bar: frames per second that reach a client while its
camera moves (an orbit sent at 30 Hz), and the time from a still camera to its complete
512x512 frame. One JSON line on stdout.
Usage: python3 scripts/viewer_bench.py build/nerfc MODEL.nrf [--seconds 10] [--side 512]"""
import argparse
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import viewer_util as U  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("nerfc")
    ap.add_argument("model")
    ap.add_argument("--seconds", type=float, default=10)
    ap.add_argument("--side", type=int, default=512)
    a = ap.parse_args()
    port = U.free_port()
    p, url = U.start([a.nerfc, "view", "--model", a.model, "--port", str(port)])
    try:
        ws = U.WS(port)
        _, hello = ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
        sc = json.loads(hello)["scene"]
        centre, up, radius, fov = sc["centre"], sc["up"], sc["radius"], sc["fov"]
        elev = 0.5
        cam = {"type": "camera", "fov": fov, "w": a.side, "h": a.side, "mode": "rgb",
               "bg": [1, 1, 1], "moving": True}
        got = []  # (time, w, h, full) of every frame, from a reader thread

        def reader():
            try:
                while True:
                    op, pl = ws.recv()
                    if op == 2:
                        h = U.frame_header(pl)[0]
                        got.append((time.time(), h["w"], h["h"], h["full"]))
            except (EOFError, OSError):
                pass

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        t0, az = time.time(), 0.0
        while time.time() - t0 < a.seconds:
            az += 0.03
            ws.send_json(dict(cam, c2w=U.orbit_pose(centre, up, radius, elev, az)))
            time.sleep(1 / 30)
        moving = [g for g in got if t0 + 1 <= g[0] <= t0 + a.seconds]  # after the first second
        frames = len(moving)
        sizes = [(g[1], g[2]) for g in moving]
        a.seconds -= 1
        moving_fps = frames / a.seconds
        # the camera stops: time until its complete full-size frame
        time.sleep(2)
        n0 = len(got)
        az += 0.5
        t1 = time.time()
        ws.send_json(dict(cam, c2w=U.orbit_pose(centre, up, radius, elev, az), moving=False))
        still_s = None
        while time.time() - t1 < 300 and still_s is None:
            for g in got[n0:]:
                if g[3] and g[1] == a.side:
                    still_s = g[0] - t1
            time.sleep(0.01)
        ws.close()
        sizes.sort()
        print(json.dumps({"bench": "viewer", "model": a.model, "moving_fps": round(moving_fps, 2),
                          "moving_frame_median": sizes[len(sizes) // 2] if sizes else None,
                          "still_side": a.side,
                          "still_seconds": round(still_s, 3) if still_s else None,
                          "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M")}))
    finally:
        U.stop(p)


if __name__ == "__main__":
    main()
