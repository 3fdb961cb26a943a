#!/usr/bin/env python3
"""The viewer's server against hostile clients, over raw sockets (no browser):
- only the embedded assets are served: unknown paths, `..` (raw and percent-encoded) are 404,
  other methods 405, a Host header that is not loopback 403 (DNS rebinding);
- garbage instead of HTTP, an oversized header block, a huge request line: refused or closed;
- bad WebSocket frames (unknown opcode, fragmented, a length of 2^62, an oversized
  message, invalid JSON, a camera with NaN or a non-rigid pose) close that connection only;
- at most 8 viewers at once (the 9th is refused), each with its own camera;
- 100 connections opened and dropped;
- after all of it the server still serves the page and frames, and its memory stays flat;
- a host that is not loopback needs the printed token: 403 without it, for the page and the
  WebSocket; the token's cookie lets the page's scripts and socket through;
- a port in use is one line of error.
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


def viewer_works(port, name):
    """The page is served and a new viewer gets its hello and a full frame."""
    r = U.get(port, "/")
    ok = U.status_of(r) == 200 and b"viewer.js" in r
    detail = "" if ok else "GET / -> %r" % r[:200]
    if ok:
        ws = U.WS(port)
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
        _, model = U.train_tiny(NERFC, tmp)
        port = U.free_port()
        p, url = U.start([NERFC, "view", "--model", model, "--port", str(port), "--threads", "2"])
        try:
            report(url == "http://127.0.0.1:%d/" % port, "prints the address", url)
            body(port, p)
        finally:
            rc = U.stop(p)
            report(rc == 0, "Ctrl-C stops nerfc view with status 0", "rc %r" % rc)
        token_tests(model)
        port_in_use(model)
    return 1 if summary() else 0


def body(port, p):
    viewer_works(port, "start")
    for path in ("/", "/index.html", "/viewer.js", "/viewer.css"):
        report(U.status_of(U.get(port, path)) == 200, "GET %s is 200" % path)
    for path in ("/nope", "/../../../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2f..%2fetc%2fpasswd", "//etc/passwd", "/ws/../index"):
        st = U.status_of(U.get(port, path))
        report(st in (404, 400), "GET %s is 404" % path, "status %r" % st)
    st = U.status_of(U.http(port, b"POST / HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 3\r\n"
                                  b"Connection: close\r\n\r\nabc"))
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
        ("oversized headers", b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + b"a" * 200000 +
         b"\r\n\r\n"),
        ("many headers", b"GET / HTTP/1.1\r\n" + b"".join(b"X-%d: y\r\n" % i for i in range(2000)) +
         b"\r\n"),
        ("huge request line", b"GET /" + b"a" * 100000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"),
        ("bad version", b"GET / HTTP/9.9\r\nHost: 127.0.0.1\r\n\r\n"),
        ("half a request", b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n"),
    ]
    for i, (name, raw) in enumerate(hostile):
        try:
            r = U.http(port, raw, timeout=15)
        except OSError as e:
            r = ("%s" % e).encode()
        st = U.status_of(r)
        report(st is None or st >= 400, name + " is refused", "status %r: %r" % (st, r[:120]))
        if i == 0:
            viewer_works(port, "garbage")
            rss0 = U.rss_kb(p.pid)
    viewer_works(port, "malformed HTTP")

    # bad WebSocket frames: each closes its own connection, and a second viewer is untouched
    bystander = U.WS(port)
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
        ws = U.WS(port)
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
    viewer_works(port, "bad WebSocket frames")

    # eight viewers at once, each with its own camera; the ninth is refused
    time.sleep(0.5)
    socks = [U.WS(port) for _ in range(8)]
    ninth = U.WS(port)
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
                c.sendall(b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n")
            c.close()
        except OSError as e:
            report(False, "connection %d" % i, str(e))
            break
    time.sleep(1)
    viewer_works(port, "100 dropped connections")
    for _ in range(3):  # a second round: memory must not grow with repetition
        for raw in (b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX: " + b"a" * 50000 + b"\r\n\r\n",
                    os.urandom(2048)):
            try:
                U.http(port, raw, timeout=10)
            except OSError:
                pass
        for _ in range(30):
            c = socket.create_connection(("127.0.0.1", port), timeout=5)
            c.close()
    time.sleep(1)
    viewer_works(port, "the second round")
    rss1 = U.rss_kb(p.pid)
    print("memory: %d kB after the first hostile request, %d kB at the end" % (rss0, rss1))
    # one viewer's frame buffers and civetweb's per-connection buffers are a few MB
    report(rss1 - rss0 < 40000, "memory stays flat", "%d kB -> %d kB" % (rss0, rss1))


def token_tests(model):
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


if __name__ == "__main__":
    sys.exit(main())
