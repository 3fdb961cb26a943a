#!/usr/bin/env python3
"""The viewer's server against hostile clients, over raw sockets (no browser):
- only the embedded assets are served: unknown paths, `..` (raw and percent-encoded) are 404,
  other methods 405;
- only the viewer's own page: the page carries a per-process token, and a WebSocket without it
  (loopback too), or with an Origin other than the page's, is 403; a Host that is not exactly
  localhost, 127.0.0.1, [::1] (or --host) with the server's port is 403, the page and the socket
  (DNS rebinding: 127.0.0.1.attacker.example, 127.x.attacker.example, no Host);
- garbage instead of HTTP, an oversized header block, a huge request line: refused or closed;
- bad WebSocket frames (unknown opcode, fragmented, a length of 2^62, an oversized
  message, invalid JSON, a camera with NaN or a non-rigid pose) close that connection only;
- at most 8 viewers at once (the 9th is refused), each with its own camera;
- 100 connections opened and dropped;
- after all of it the server still serves the page and frames, and its memory stays flat;
- a host that is not loopback needs the printed token: 403 without it, for the page and the
  WebSocket; the token's cookie lets the page's scripts and socket through; the page carries
  the printed token, and each process has its own;
- train --viewer: max_res is per page; share and pause reach every page; a pause ends when the
  page that paused drops its socket, and training goes on within a second;
- a port in use is one line of error;
- the baked copy (view --model M --baked DIR): GET /baked.nrf is 403 without the page's token
  (none, empty, guessed, half of it, in another cookie) and from another origin's page or a
  rebound Host even with it, 405 for POST; with the token it is the asset's bytes (HEAD: none);
  the hello names the copy and the frame the page draws it in; a moving camera gets baked frames
  at full size (max_res on the long side) and a still one the model's own frame after one baked
  frame; a page that draws the copy itself (renderer gpu) gets no frame while moving, only the
  model's own one when the camera stops, but baked frames in depth mode; a renderer value that
  is neither gpu nor server closes the connection;
- view --model M bakes in the background: the hello says baking (or ready), a message says
  ready, then GET /baked.nrf serves it and moving cameras get baked frames; a forward-facing
  (NDC) model bakes too; a bake that fails (no TMPDIR for the copy) leaves one log line, a
  failed state with its reason, and neural frames;
  view --baked DIR alone draws every frame, moving and still, from the asset;
- nerfc view's --baked errors: a file that is no baked asset, a missing one, --no-bake beside
  it, a baked --model beside it, a --bake-res that is no multiple of 8: one line each.
Usage: test_viewer_protocol.py PATH_TO_NERFC (standard library only)."""
import json
import os
import socket
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check import report, summary  # noqa: E402
import viewer_util as U  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"


CAM = {"type": "camera", "c2w": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4], "fov": 40, "w": 64, "h": 48,
       "mode": "rgb", "bg": [1, 1, 1], "moving": False}


def viewer_works(port, name, token):
    """The page is served and a new viewer gets its hello and a full frame."""
    r = U.get(port, "/")
    ok = U.status_of(r) == 200 and b"viewer.js" in r
    detail = "" if ok else "GET / -> %r" % r[:200]
    if ok:
        ws = U.WS(port, token=token)
        try:
            ok = ws.status == 101
            _, hello = ws.recv_until(lambda op, p: op == 1 and b'"hello"' in p, 30)
            ws.send_json(CAM)
            _, fr = ws.recv_until(lambda op, p: op == 2 and U.frame_header(p)[0]["full"], 120)
            h, img = U.frame_header(fr)
            ok = ok and (h["w"], h["h"]) == (64, 48) and img[:2] == b"\xff\xd8"
            detail = "" if ok else "frame %r" % h
        except (EOFError, TimeoutError, OSError) as e:
            ok, detail = False, "websocket: %s" % e
        ws.close()
    report(ok, "still serving after " + name, detail)


def main():
    with tempfile.TemporaryDirectory(prefix="nrf_viewer_proto_") as tmp:
        data, model = U.train_tiny(NERFC, tmp)
        port = U.free_port()
        # a small background bake, done before the hostile part (its memory is measured)
        p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--threads", "2",
                          "--bake-res", "64", "--bake-fit", "0"])
        token = None
        try:
            report(url == "http://127.0.0.1:%d/" % port, "prints the address", url)
            token = U.page_token(port)
            report(token is not None and len(token) == 32 and
                   all(c in "0123456789abcdef" for c in token),
                   "the page carries a 32-hex-digit session token", "%r" % token)
            ws = U.WS(port, token=token, timeout=300)
            try:
                first, b = baked_state(ws, 300)
                report(b.get("state") == "ready", "the background bake of the model ends",
                       "%r, then %r" % (first, b))
            except (EOFError, TimeoutError, OSError) as e:
                report(False, "the background bake of the model ends", str(e))
            ws.close()
            own_page_only(port, token or "")
            body(port, p, token or "")
        finally:
            rc = U.stop(p)
            report(rc == 0, "Ctrl-C stops nerfc view with status 0", "rc %r" % rc)
        token_tests(model, token)
        train_tests(data, tmp)
        port_in_use(model)
        baked_tests(data, tmp, model)
    return 1 if summary() else 0


def forbidden_ws(ws):
    """The upgrade was refused: no 101, and not one frame comes."""
    if ws.status == 101:
        return False
    try:
        ws.s.settimeout(2)
        ws.recv()
        return False
    except (EOFError, OSError):
        return True


def own_page_only(port, token):
    """Only the viewer's own page: the socket needs the page's token and the page's Origin, and
    the Host must name the server exactly (with its port)."""
    own = "http://127.0.0.1:%d" % port
    for name, kw in (("without the token", {}),
                     ("with an empty token", dict(token="")),
                     ("with a guessed token", dict(token="0" * 32)),
                     ("with the token's first half", dict(token=token[:16])),
                     ("with the page's Origin but no token", dict(origin=own)),
                     ("from another port's page",
                      dict(token=token, origin="http://127.0.0.1:%d" % (port + 1))),
                     ("from another site's page",
                      dict(token=token, origin="http://attacker.example")),
                     ("from a sandboxed page (Origin null)", dict(token=token, origin="null")),
                     ("from an https page",
                      dict(token=token, origin="https://127.0.0.1:%d" % port)),
                     ("from a rebound name's page",
                      dict(token=token, origin="http://127.0.0.1.attacker.example:%d" % port))):
        ws = U.WS(port, **kw)
        report(forbidden_ws(ws), "a WebSocket %s is 403 on loopback" % name,
               "status %r" % ws.status)
        ws.close()
    for name, kw in (("with the token", dict(token=token)),
                     ("with the token and the page's Origin", dict(token=token, origin=own)),
                     ("to localhost with its Origin", dict(token=token, host="localhost:%d" % port,
                                                           origin="http://localhost:%d" % port))):
        ws = U.WS(port, **kw)
        ok = ws.status == 101
        try:
            ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
        except (EOFError, TimeoutError, OSError):
            ok = False
        report(ok, "a WebSocket %s connects" % name, "status %r" % ws.status)
        ws.close()
    # names that begin like loopback, another port, no port (80), none at all
    forged = ["127.0.0.1.attacker.example:%d" % port, "127.x.attacker.example:%d" % port,
              "127.0.0.1.attacker.example", "127.1.2.3:%d" % port,
              "localhost.attacker.example:%d" % port, "attacker.example:%d" % port,
              "[::1].attacker.example:%d" % port, "127.0.0.1:%d" % (port + 1),
              "127.0.0.1:%dx" % port, "127.0.0.1:", "127.0.0.1", None]
    for host in forged:
        h = "" if host is None else "Host: %s\r\n" % host
        what = "no Host" if host is None else "Host %s" % host
        st = U.status_of(U.http(port, ("GET / HTTP/1.1\r\n%sConnection: close\r\n\r\n" % h)
                                .encode()))
        report(st == 403, "GET / with %s is 403" % what, "status %r" % st)
        ws = U.WS(port, token=token, host="" if host is None else host)
        report(forbidden_ws(ws), "a WebSocket with %s is 403" % what, "status %r" % ws.status)
        ws.close()
    st = U.status_of(U.http(port, b"GET / HTTP/1.0\r\n\r\n"))
    report(st == 403, "HTTP/1.0 without a Host is 403", "status %r" % st)
    for host in ("localhost:%d" % port, "127.0.0.1:%d" % port, "[::1]:%d" % port):
        st = U.status_of(U.http(port, ("GET / HTTP/1.1\r\nHost: %s\r\nConnection: close\r\n"
                                       "\r\n" % host).encode()))
        report(st == 200, "GET / with Host %s is 200" % host, "status %r" % st)


def body(port, p, token):
    viewer_works(port, "start", token)
    for path in ("/", "/index.html", "/viewer.js", "/viewer.css"):
        report(U.status_of(U.get(port, path)) == 200, "GET %s is 200" % path)
    for path in ("/nope", "/../../../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2f..%2fetc%2fpasswd", "//etc/passwd", "/ws/../index"):
        st = U.status_of(U.get(port, path))
        report(st in (404, 400), "GET %s is 404" % path, "status %r" % st)
    st = U.status_of(U.http(port, b"POST / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: 3\r\n"
                                  b"Connection: close\r\n\r\nabc" % port))
    report(st == 405, "POST is 405", "status %r" % st)
    st = U.status_of(U.http(port, b"GET / HTTP/1.1\r\nHost: attacker.example:%d\r\n"
                                  b"Connection: close\r\n\r\n" % port))
    report(st == 403, "a Host that is not loopback is 403 (DNS rebinding)", "status %r" % st)
    rss0 = None
    # garbage, oversized headers, a huge request line
    hostile = [
        ("garbage", b"\x00\xff\xfe GARBAGE \r\n\r\n"),
        ("binary noise", os.urandom(4096)),
        ("no request line", b"\r\n\r\n\r\n"),
        ("oversized headers", b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nX-Big: " % port +
         b"a" * 200000 + b"\r\n\r\n"),
        ("many headers", b"GET / HTTP/1.1\r\n" + b"".join(b"X-%d: y\r\n" % i for i in range(2000)) +
         b"\r\n"),
        ("huge request line", b"GET /" + b"a" * 100000 +
         b" HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % port),
        ("bad version", b"GET / HTTP/9.9\r\nHost: 127.0.0.1:%d\r\n\r\n" % port),
        ("half a request", b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n" % port),
    ]
    for i, (name, raw) in enumerate(hostile):
        try:
            r = U.http(port, raw, timeout=15)
        except OSError as e:
            r = ("%s" % e).encode()
        st = U.status_of(r)
        report(st is None or st >= 400, name + " is refused", "status %r: %r" % (st, r[:120]))
        if i == 0:
            viewer_works(port, "garbage", token)
            rss0 = U.rss_kb(p.pid)
    viewer_works(port, "malformed HTTP", token)

    # bad WebSocket frames: each closes its own connection, and a second viewer is untouched
    bystander = U.WS(port, token=token)
    bystander.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
    bad = [
        ("unknown opcode", dict(payload=b"{}", opcode=3)),
        ("fragmented message", dict(payload=b'{"type":', fin=False)),
        ("binary message", dict(payload=b"\x00\x01", opcode=2)),
        ("length 2^62", dict(payload=b"xxxx", length=1 << 62)),
        ("oversized message", dict(payload=b" " * 20000 + b"{}")),
        ("invalid JSON", dict(payload=b"{not json")),
        ("JSON that is not an object", dict(payload=b"[1,2,3]")),
        ("camera with NaN", dict(payload=json.dumps(CAM).replace("40", "NaN").encode())),
        ("non-rigid pose", dict(payload=json.dumps(dict(CAM, c2w=[2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1,
                                                                   4])).encode())),
        ("frame too large", dict(payload=json.dumps(dict(CAM, w=100000)).encode())),
        ("zero bytes", dict(payload=b'{"type":"camera"\x00}')),
    ]
    for name, kw in bad:
        ws = U.WS(port, token=token)
        try:
            ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
            ws.send_frame(**kw)
            report(ws.closed_soon(15), name + " closes the connection")
        except (EOFError, OSError):
            report(True, name + " closes the connection")
        ws.close()
    try:
        bystander.send_json(CAM)
        _, fr = bystander.recv_until(lambda op, pl: op == 2 and U.frame_header(pl)[0]["full"], 120)
        report(True, "a viewer beside the bad ones keeps its frames")
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "a viewer beside the bad ones keeps its frames", str(e))
    bystander.close()
    viewer_works(port, "bad WebSocket frames", token)

    # eight viewers at once, each with its own camera; the ninth is refused
    time.sleep(0.5)
    socks = [U.WS(port, token=token) for _ in range(8)]
    ninth = U.WS(port, token=token)
    report(all(s.status == 101 for s in socks), "8 viewers connect",
           "%r" % [s.status for s in socks])
    report(ninth.status not in (101, None) or ninth.closed_soon(5), "a 9th viewer is refused",
           "status %r" % ninth.status)
    ninth.close()
    sizes = {}
    try:
        for i, s in enumerate(socks):
            s.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl)
            s.send_json(dict(CAM, w=16 + 8 * i, h=16 + 4 * i))
        for i, s in enumerate(socks):
            _, fr = s.recv_until(lambda op, pl: op == 2 and U.frame_header(pl)[0]["full"], 180)
            h = U.frame_header(fr)[0]
            sizes[i] = (h["w"], h["h"])
        report(all(sizes[i] == (16 + 8 * i, 16 + 4 * i) for i in range(8)),
               "each viewer gets frames of its own camera", "%r" % sizes)
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "each viewer gets frames of its own camera", str(e))
    for s in socks:
        s.close()
    time.sleep(1)

    # 100 connections opened and dropped (some mid-request, some mid-handshake)
    for i in range(100):
        try:
            c = socket.create_connection(("127.0.0.1", port), timeout=5)
            if i % 3 == 1:
                c.sendall(b"GET / HTTP/1.1\r\nHo")
            elif i % 3 == 2:
                c.sendall(b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\n"
                          % port)
            c.close()
        except OSError as e:
            report(False, "connection %d" % i, str(e))
            break
    time.sleep(1)
    viewer_works(port, "100 dropped connections", token)
    for _ in range(3):  # a second round: memory must not grow with repetition
        for raw in (b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nX: " % port + b"a" * 50000 +
                    b"\r\n\r\n",
                    os.urandom(2048)):
            try:
                U.http(port, raw, timeout=10)
            except OSError:
                pass
        for _ in range(30):
            c = socket.create_connection(("127.0.0.1", port), timeout=5)
            c.close()
    time.sleep(1)
    viewer_works(port, "the second round", token)
    rss1 = U.rss_kb(p.pid)
    print("memory: %d kB after the first hostile request, %d kB at the end" % (rss0, rss1))
    # one viewer's frame buffers and civetweb's per-connection buffers are a few MB
    report(rss1 - rss0 < 40000, "memory stays flat", "%d kB -> %d kB" % (rss0, rss1))


def token_tests(model, loopback_token):
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--host", "0.0.0.0",
                      "--threads", "2"])
    try:
        token = url.split("token=", 1)[1] if "token=" in url else ""
        report(len(token) == 32, "a non-loopback host prints a 32-hex-digit token", url)
        for path in ("/", "/viewer.js", "/?token=" + "0" * 32, "/?token="):
            st = U.status_of(U.get(port, path))
            report(st == 403, "GET %s without the token is 403" % path, "status %r" % st)
        r = U.get(port, "/?token=" + token)
        report(U.status_of(r) == 200 and b"nerfc_token=" + token.encode() in r,
               "GET /?token=TOKEN is 200 and sets the cookie", "%r" % r[:300])
        st = U.status_of(U.get(port, "/viewer.js", "Cookie: nerfc_token=%s\r\n" % token))
        report(st == 200, "the cookie lets the scripts through", "status %r" % st)
        report(U.page_token(port, "/?token=" + token) == token,
               "the page carries the printed token")
        report(token != loopback_token, "each process has its own token")
        ws = U.WS(port, token=token, origin="http://127.0.0.1:%d" % (port + 1))
        report(forbidden_ws(ws), "a WebSocket with the token from another port's page is 403",
               "status %r" % ws.status)
        ws.close()
        ws = U.WS(port)
        report(ws.status == 403, "a WebSocket without the token is 403", "status %r" % ws.status)
        ws.close()
        ws = U.WS(port, headers="Cookie: nerfc_token=%s\r\n" % token)
        ok = ws.status == 101
        try:
            ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
        except (EOFError, TimeoutError, OSError):
            ok = False
        report(ok, "a WebSocket with the token's cookie connects", "status %r" % ws.status)
        ws.close()
    finally:
        U.stop(p)


def stats_of(op, pl):
    return json.loads(pl) if op == 1 and b'"stats"' in pl else None


def next_stats(ws, cond, timeout):
    """The first stats message for which cond holds."""
    _, pl = ws.recv_until(lambda op, pl: stats_of(op, pl) is not None and
                          cond(stats_of(op, pl)), timeout)
    return json.loads(pl)


def latest_stats(ws, secs):
    """The last stats message that came in the next secs seconds."""
    t0, last = time.time(), None
    while time.time() - t0 < secs or last is None:
        op, pl = ws.recv_until(lambda op, pl: op in (1, 2), 10)
        last = stats_of(op, pl) or last
    return last


def seconds_per_step(ws):
    """Seconds a training step takes now. A machine so busy that one step takes longer than the
    second the viewer has to let training go on gets that step on top of the second."""
    t0, m0 = time.time(), latest_stats(ws, 0.6)
    m1 = latest_stats(ws, 2.0)
    if m1["step"] > m0["step"]:
        return (m1["elapsed"] - m0["elapsed"]) / (m1["step"] - m0["step"])
    return time.time() - t0


def train_tests(data, tmp):
    """Two pages of one train --viewer: max_res is per page, share and pause reach both, and a
    pause ends when the page that paused goes."""
    port = U.free_port()
    run = os.path.join(tmp, "run_proto")
    p, url = U.start([NERFC, "train", "--data", data, "--out", run, "--time", "600", "--viewer",
                      "--port", str(port), "--viewer-share", "0.5", "--max-res", "96"] +
                     U.TINY_VIEWER)
    a = b = None
    try:
        token = U.page_token(port)
        a, b = U.WS(port, token=token), U.WS(port, token=token)
        for ws in (a, b):
            ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
        next_stats(b, lambda m: m["step"] > 0, 300)

        # max_res of one page leaves the other's frames alone
        a.send_json({"type": "max_res", "value": 32})
        for ws in (a, b):
            ws.send_json(dict(CAM, w=128, h=64))
        sizes = []
        for ws in (a, b):
            _, fr = ws.recv_until(lambda op, pl: op == 2 and U.frame_header(pl)[0]["full"], 180)
            h = U.frame_header(fr)[0]
            sizes.append((h["w"], h["h"]))
        report(sizes == [(32, 16), (96, 48)], "max_res is per page",
               "sizes %r (the page that set 32, the other at --max-res 96)" % sizes)

        # share and pause set by one page reach the other
        a.send_json({"type": "share", "value": 0.6})
        try:
            next_stats(b, lambda m: abs(m["share"] - 0.6) < 1e-6, 30)
            report(True, "a share set by one page is reported to the other")
        except (EOFError, TimeoutError, OSError) as e:
            report(False, "a share set by one page is reported to the other", str(e))
        step_s = seconds_per_step(b)
        a.send_json({"type": "pause", "value": True})
        m = next_stats(b, lambda m: m["paused"], 10)
        report(True, "a pause by one page is reported to the other")
        t0, s0, s1 = time.time(), latest_stats(b, 0.6)["step"], None
        while time.time() - t0 < 30:  # the step in progress when the pause came ends first
            s1 = latest_stats(b, 1.5)["step"]
            if s0 == s1:
                break
            s0 = s1
        report(s0 == s1 and m["paused"], "the pause holds training", "step %d -> %d" % (s0, s1))

        # the page that paused drops its socket (no close frame): training goes on within 1 s
        a.s.close()
        a = None
        t0 = time.time()
        try:
            m = next_stats(b, lambda m: m["step"] > s1, 60)
            dt = time.time() - t0
            print("training went on %.2f s after the pausing page dropped (a step: %.3f s)"
                  % (dt, step_s))
            report(dt < 1.0 + step_s and not m["paused"],
                   "training goes on within a second of the pausing page dropping",
                   "step %d after %.2f s (paused %r, a step %.3f s)"
                   % (m["step"], dt, m["paused"], step_s))
        except (EOFError, TimeoutError, OSError) as e:
            report(False, "training goes on within a second of the pausing page dropping",
                   str(e))

        # a page that paused and closes properly releases it too; one still holding it keeps it
        c = U.WS(port, token=token)
        c.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
        c.send_json({"type": "pause", "value": True})
        b.send_json({"type": "pause", "value": True})
        next_stats(b, lambda m: m["paused"], 10)
        c.send_frame(b"\x03\xe8", opcode=8)
        c.close()
        m = latest_stats(b, 1.5)
        report(m["paused"], "a pause held by another open page stays", "%r" % m)
        b.send_json({"type": "pause", "value": False})
        m = next_stats(b, lambda m: not m["paused"], 10)
        m = next_stats(b, lambda m2: m2["step"] > m["step"], 10)
        report(True, "its resume lets training go on")
    except (EOFError, TimeoutError, OSError, RuntimeError) as e:
        report(False, "train --viewer with two pages", str(e))
    finally:
        for ws in (a, b):
            if ws:
                ws.close()
        rc = U.stop(p)
        report(rc == 130, "Ctrl-C stops train --viewer with 130", "rc %r" % rc)


def port_in_use(model):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    port = s.getsockname()[1]
    import subprocess
    r = subprocess.run([NERFC, "view", "--model", model, "--port", str(port)], capture_output=True,
                       text=True, timeout=60)
    s.close()
    lines = r.stderr.strip().splitlines()
    report(r.returncode == 1 and len(lines) == 1 and str(port) in lines[0],
           "a port in use is one line of error", "rc %d, %r" % (r.returncode, r.stderr[-400:]))



def split_response(r):
    head, _, body = r.partition(b"\r\n\r\n")
    return U.status_of(head), head, body


def frames_until(ws, cond, timeout=120):
    """The frame headers received until (and with) the first for which cond holds."""
    out = []
    while True:
        _, fr = ws.recv_until(lambda op, pl: op == 2, timeout)
        out.append(U.frame_header(fr)[0])
        if cond(out[-1]):
            return out


def baked_asset_requests(port, token, want):
    """GET /baked.nrf needs the page's token, and its Origin when the browser names one."""
    own = "http://127.0.0.1:%d" % port
    for name, path, headers in (
            ("without the token", "/baked.nrf", ""),
            ("with an empty token", "/baked.nrf?token=", ""),
            ("with a guessed token", "/baked.nrf?token=" + "0" * 32, ""),
            ("with half of the token", "/baked.nrf?token=" + token[:16], ""),
            ("with the token in another cookie", "/baked.nrf", "Cookie: other=%s\r\n" % token),
            ("with the token from another port's page", "/baked.nrf?token=" + token,
             "Origin: http://127.0.0.1:%d\r\n" % (port + 1)),
            ("with the token from another site's page", "/baked.nrf?token=" + token,
             "Origin: http://attacker.example\r\n")):
        st, _, body = split_response(U.get(port, path, headers))
        report(st == 403 and b"NRFC" not in body, "GET /baked.nrf %s is 403" % name,
               "status %r, %d bytes" % (st, len(body)))
    for host in ("127.0.0.1.attacker.example:%d" % port, "attacker.example:%d" % port):
        st, _, _ = split_response(U.http(port, (
            "GET /baked.nrf?token=%s HTTP/1.1\r\nHost: %s\r\nConnection: close\r\n\r\n"
            % (token, host)).encode()))
        report(st == 403, "GET /baked.nrf with the token and Host %s is 403" % host,
               "status %r" % st)
    st, _, _ = split_response(U.http(port, (
        "POST /baked.nrf?token=%s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: 0\r\n"
        "Connection: close\r\n\r\n" % (token, port)).encode()))
    report(st == 405, "POST /baked.nrf is 405", "status %r" % st)
    st, head, body = split_response(U.get(port, "/baked.nrf?token=" + token))
    report(st == 200 and body == want, "GET /baked.nrf with the token is the asset's bytes",
           "status %r, %d bytes of %d" % (st, len(body), len(want)))
    report(b"Cache-Control: no-store" in head and b"same-origin" in head,
           "the asset is not cached and no other origin may embed it", "%r" % head[:400])
    st, _, body = split_response(U.get(port, "/baked.nrf?token=" + token, "Origin: %s\r\n" % own))
    report(st == 200 and body == want, "GET /baked.nrf with the token from the page's Origin",
           "status %r" % st)
    st, head, body = split_response(U.http(port, (
        "HEAD /baked.nrf?token=%s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nConnection: close\r\n\r\n"
        % (token, port)).encode()))
    report(st == 200 and not body and b"Content-Length: %d" % len(want) in head,
           "HEAD /baked.nrf is its headers only", "status %r, %d bytes" % (st, len(body)))


def baked_frames(port, token, want_n):
    """The frames a page gets with a baked copy, drawn by the server and by the page."""
    ws = U.WS(port, token=token)
    try:
        _, hello = ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
        hello = json.loads(hello)
        b, fr = hello.get("baked", {}), hello["scene"].get("frame", [])
        report(b.get("state") == "ready" and b.get("bytes") == want_n and b.get("res") == 64 and
               b.get("url") == "/baked.nrf", "the hello names the ready baked copy", "%r" % b)
        report(len(fr) == 12 and all(isinstance(x, (int, float)) for x in fr),
               "the hello carries the frame the copy is drawn in", "%r" % fr)
        # moving: the copy's frames at full size (--max-res 96 on the long side of 160x120)
        hs = []
        for i in range(3):
            ws.send_json(dict(CAM, w=160, h=120, moving=True,
                              c2w=U.orbit_pose([0, 0, 0], [0, 0, 1], 4, 0.5, 0.2 * i)))
            hs += frames_until(ws, lambda h: True)
        report(all(h["source"] == "baked" and not h["full"] and (h["w"], h["h"]) == (96, 72)
                   for h in hs), "a moving camera gets the baked copy's frames at full size",
               "%r" % [(h["source"], h["full"], h["w"], h["h"]) for h in hs])
        # still: one baked frame at once, then the model's own
        ws.send_json(dict(CAM, w=160, h=120, moving=False))
        hs = frames_until(ws, lambda h: h["full"])
        report(hs[-1]["source"] == "neural" and (hs[-1]["w"], hs[-1]["h"]) == (96, 72) and
               all(h["source"] == "baked" for h in hs[:-1]) and len(hs) == 2,
               "a still camera gets a baked frame, then the model's own at full size",
               "%r" % [(h["source"], h["full"], h["w"], h["h"]) for h in hs])
        # the page draws the copy itself: nothing while moving, the model's frame when still
        ws.send_json({"type": "renderer", "value": "gpu"})
        for i in range(3):
            ws.send_json(dict(CAM, moving=True, c2w=U.orbit_pose([0, 0, 0], [0, 0, 1], 4, 0.5,
                                                                  1 + 0.2 * i)))
        time.sleep(1)
        ws.send_json(dict(CAM, moving=False, c2w=U.orbit_pose([0, 0, 0], [0, 0, 1], 4, 0.5, 2)))
        hs = frames_until(ws, lambda h: h["full"])
        report(len(hs) == 1 and hs[0]["source"] == "neural" and hs[0]["seq"] == 8,
               "a page that draws the copy gets only the model's frame of its still camera",
               "%r" % [(h["source"], h["full"], h["seq"]) for h in hs])
        ws.send_json(dict(CAM, moving=True, mode="depth"))
        hs = frames_until(ws, lambda h: True)
        report(hs[0]["source"] == "baked" and hs[0]["mode"] == 1,
               "its depth map while moving comes from the server's copy", "%r" % hs[0])
        ws.send_json({"type": "renderer", "value": "webgl"})
        report(ws.closed_soon(15), "a renderer that is neither gpu nor server closes the "
                                   "connection")
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "frames with a baked copy", str(e))
    finally:
        ws.close()


def baked_state(ws, timeout):
    """The baked copy's final state: the hello's, or the baked message after it."""
    _, hello = ws.recv_until(lambda op, pl: op == 1 and b'"hello"' in pl, 30)
    b = json.loads(hello).get("baked", {})
    first = b.get("state")
    # a page may also hear the bake's start (state baking) after its hello
    while b.get("state") == "baking":
        _, pl = ws.recv_until(lambda op, pl: op == 1 and b'"type":"baked"' in pl, timeout)
        b = json.loads(pl)
    return first, b


def background_bake(model, ndc_model):
    """view --model M bakes it in the background (a forward-facing NDC model too); where the
    bake fails (here: TMPDIR, where the copy is written, does not exist) the frames stay
    neural."""
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--threads", "2",
                      "--bake-res", "64", "--bake-fit", "0", "--max-res", "64"])
    try:
        token = U.page_token(port)
        ws = U.WS(port, token=token, timeout=300)
        first, b = baked_state(ws, 300)
        report(first in ("baking", "ready") and b.get("state") == "ready" and b.get("res") == 64,
               "view --model bakes in the background: the page hears baking, then ready",
               "%r, then %r" % (first, b))
        st, _, body = split_response(U.get(port, "/baked.nrf?token=" + token))
        report(st == 200 and body[:8] == b"NRFC\r\n\x1a\n" and len(body) == b.get("bytes"),
               "then GET /baked.nrf serves the copy", "status %r, %d bytes" % (st, len(body)))
        ws.send_json(dict(CAM, moving=True))
        hs = frames_until(ws, lambda h: True)
        report(hs[0]["source"] == "baked" and (hs[0]["w"], hs[0]["h"]) == (64, 48),
               "and a moving camera gets its frames", "%r" % hs[0])
        ws.close()
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "the background bake", str(e))
    finally:
        rc = U.stop(p)
        err = p.stderr.read()
    report(rc == 0 and "the baked copy is ready" in err, "nerfc view logs the copy and stops",
           "rc %r: %r" % (rc, err[-600:]))

    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", ndc_model, "--port", str(port), "--threads", "2",
                      "--bake-res", "64", "--bake-fit", "0", "--max-res", "64"])
    try:
        ws = U.WS(port, token=U.page_token(port), timeout=300)
        first, b = baked_state(ws, 300)
        report(b.get("state") == "ready" and b.get("res") == 64,
               "a forward-facing (NDC) model bakes in the background too", "%r, then %r" % (first, b))
        ws.close()
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "the background bake of an NDC model", str(e))
    finally:
        U.stop(p)

    # a bake that fails: the copy is written to TMPDIR and read back, and there is none
    port = U.free_port()
    nowhere = os.path.join(os.path.dirname(ndc_model), "no_such_tmpdir")
    p, url = U.start([NERFC, "view", "--model", ndc_model, "--port", str(port), "--threads", "2",
                      "--bake-res", "64", "--bake-fit", "0", "--max-res", "64"],
                     env=dict(U.PASSIVE, TMPDIR=nowhere))
    try:
        token = U.page_token(port)
        ws = U.WS(port, token=token, timeout=300)
        first, b = baked_state(ws, 300)
        report(b.get("state") == "failed" and "no_such_tmpdir" in b.get("reason", ""),
               "a bake that fails: the page hears why", "%r, then %r" % (first, b))
        st = U.status_of(U.get(port, "/baked.nrf?token=" + token))
        report(st == 404, "and GET /baked.nrf is 404", "status %r" % st)
        ws.send_json(dict(CAM, moving=True))
        hs = frames_until(ws, lambda h: True)
        report(hs[0]["source"] == "neural", "and its frames stay the model's own", "%r" % hs[0])
        ws.close()
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "a bake that fails", str(e))
    finally:
        rc = U.stop(p)
        err = p.stderr.read()
    lines = [ln for ln in err.splitlines() if "baked copy" in ln]
    report(rc == 0 and len(lines) == 1 and "no_such_tmpdir" in lines[0],
           "one log line says why there is no baked copy", "rc %r: %r" % (rc, lines))


def view_errors(model, folder):
    """nerfc view's --baked errors: one line each, nothing served."""
    import subprocess
    asset = os.path.join(folder, "baked.nrf")
    for name, args, rc_want, needle in (
            ("a --baked file that is no baked asset", ["--model", model, "--baked", model], 1,
             "not a baked asset"),
            ("a missing --baked folder", ["--model", model, "--baked", folder + ".missing"], 1,
             ".missing"),
            ("--baked with --no-bake", ["--model", model, "--baked", folder, "--no-bake"], 2,
             "--no-bake"),
            ("a baked --model with --baked", ["--model", asset, "--baked", folder], 2,
             "baked asset already"),
            ("--bake-res 100", ["--model", model, "--bake-res", "100"], 2, "--bake-res")):
        r = subprocess.run([NERFC, "view", "--port", str(U.free_port())] + args,
                           capture_output=True, text=True, timeout=120, env=U.PASSIVE)
        lines = r.stderr.strip().splitlines()
        report(r.returncode == rc_want and len(lines) == 1 and needle in lines[0] and
               "http://" not in r.stdout, "nerfc view: %s is one line of error" % name,
               "rc %d, %r" % (r.returncode, r.stderr[-400:]))


def baked_tests(data, tmp, neural_model):
    try:
        model, folder = U.train_tiny_baked(NERFC, tmp, data)
        llff = os.path.join(tmp, "llff")
        U.make_llff(llff)
        import subprocess
        subprocess.run([NERFC, "train", "--data", llff, "--out", os.path.join(tmp, "run_ndc"),
                        "--steps", "10"] + U.TINY, check=True, timeout=600, env=U.PASSIVE)
    except Exception as e:  # noqa: BLE001 (a failed setup is a failed test, not a crash)
        report(False, "the baked copy's models", str(e))
        return
    with open(os.path.join(folder, "baked.nrf"), "rb") as f:
        want = f.read()
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--model", model, "--baked", folder, "--port", str(port),
                      "--threads", "2", "--max-res", "96"])
    try:
        token = U.page_token(port)
        baked_asset_requests(port, token, want)
        baked_frames(port, token, len(want))
        viewer_works(port, "the baked copy's requests", token)
    finally:
        rc = U.stop(p)
        report(rc == 0, "view --baked stops on Ctrl-C", "rc %r" % rc)
    # the asset alone: every frame from it, moving and still
    port = U.free_port()
    p, url = U.start([NERFC, "view", "--baked", folder, "--port", str(port), "--threads", "2",
                      "--max-res", "96"])
    try:
        ws = U.WS(port, token=U.page_token(port))
        first, b = baked_state(ws, 30)
        ws.send_json(dict(CAM, w=160, h=120, moving=True))
        hs = frames_until(ws, lambda h: True)
        ws.send_json(dict(CAM, w=160, h=120, moving=False))
        hs += frames_until(ws, lambda h: h["full"])
        report(first == "ready" and all(h["source"] == "baked" and (h["w"], h["h"]) == (96, 72)
                                        for h in hs) and hs[-1]["full"],
               "view --baked DIR alone: every frame from the asset, at full size",
               "%r: %r" % (first, [(h["source"], h["full"], h["w"], h["h"]) for h in hs]))
        ws.close()
    except (EOFError, TimeoutError, OSError) as e:
        report(False, "view --baked DIR alone", str(e))
    finally:
        U.stop(p)
    background_bake(model, os.path.join(tmp, "run_ndc", "model.nrf"))
    view_errors(neural_model, folder)


if __name__ == "__main__":
    sys.exit(main())
