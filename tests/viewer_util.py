"""Helpers of the viewer tests (test_viewer.py, test_viewer_protocol.py): a small trained model,
a nerfc view process, a raw WebSocket client, PNG decoding and PSNR. Standard library only."""
import base64
import json
import math
import os
import re
import socket
import struct
import subprocess
import sys
import time
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_cli_errors as T  # noqa: E402  (the PNG writer)

SKIP = 77
# a model that trains in seconds and renders fast: 4 hash levels of 2^12 entries, a 16^3 grid
TINY = ["--levels", "4", "--log2-table", "12", "--grid-res", "16", "--batch-samples", "8192",
        "--threads", "2", "--quiet"]
# train --viewer in the tests: one thread, so a step stays a few milliseconds on a busy machine
# (two OpenMP threads on two loaded cores took up to a second a step), and the checks
# that time the trainer (a released pause goes on within a second) time the viewer
TINY_VIEWER = TINY[:TINY.index("--threads")] + ["--threads", "1", "--quiet"]
# OpenMP threads that sleep when they wait: spinning ones on a busy two-core machine made a
# five-frame render --camera-path take minutes (ten times the passive one)
PASSIVE = dict(os.environ, OMP_WAIT_POLICY="passive")


def look_at(eye, target=(0, 0, 0), up=(0, 0, 1)):
    """4x4 camera-to-world rows (OpenGL: looks down -z)."""
    z = [eye[i] - target[i] for i in range(3)]
    n = math.sqrt(sum(v * v for v in z))
    z = [v / n for v in z]
    x = [up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2], up[0] * z[1] - up[1] * z[0]]
    n = math.sqrt(sum(v * v for v in x))
    x = [v / n for v in x]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    return [[x[0], y[0], z[0], eye[0]], [x[1], y[1], z[1], eye[1]], [x[2], y[2], z[2], eye[2]],
            [0, 0, 0, 1]]


def orbit_pose(centre, up, radius, elev, az):
    """Camera-to-world [3][4], row-major, on a circle around centre, looking at it."""
    e = [centre[0] + radius * math.cos(elev) * math.cos(az),
         centre[1] + radius * math.cos(elev) * math.sin(az), centre[2] + radius * math.sin(elev)]
    m = look_at(e, centre, up)
    return [v for row in m[:3] for v in row]


def make_dataset(d, side=32, n_train=8):
    """A Blender-format dataset: a colour-graded disk seen from a ring of cameras."""
    for split, n, off in (("train", n_train, 0.0), ("test", 2, 0.3)):
        os.makedirs(os.path.join(d, split), exist_ok=True)
        frames = []
        for k in range(n):
            a, el = 2 * math.pi * k / n + off, 0.5
            eye = [4 * math.cos(a) * math.cos(el), 4 * math.sin(a) * math.cos(el),
                   4 * math.sin(el)]
            rows = []
            for y in range(side):
                row = []
                for x in range(side):
                    r2 = (x - side / 2 + 0.5) ** 2 + (y - side / 2 + 0.5) ** 2
                    row.append((int(100 + 150 * x / side), int(60 + 150 * y / side), 120, 255)
                               if r2 < (side / 3) ** 2 else (0, 0, 0, 0))
                rows.append(row)
            T.png_rgba(os.path.join(d, split, "r_%d.png" % k), side, side, rows)
            frames.append({"file_path": "./%s/r_%d" % (split, k), "transform_matrix": look_at(eye)})
        with open(os.path.join(d, "transforms_%s.json" % split), "w") as f:
            json.dump({"camera_angle_x": 0.6911112070083618, "frames": frames}, f)


def train_tiny(nerfc, tmp, steps=60):
    data, run = os.path.join(tmp, "data"), os.path.join(tmp, "run")
    make_dataset(data)
    subprocess.run([nerfc, "train", "--data", data, "--out", run, "--steps", str(steps)] + TINY,
                   check=True, timeout=1200, env=PASSIVE)
    return data, os.path.join(run, "model.nrf")


def make_capture(d, side=32, n=8):
    """make_dataset's disk as a real capture (one instant-ngp transforms.json; every 8th view
    held out), its rig turned (-y up) and moved off the origin, so that the scene frame nerfc
    normalises it with rotates, scales and moves."""
    make_dataset(d, side, n)
    with open(os.path.join(d, "transforms_train.json")) as f:
        t = json.load(f)
    # x' = x + 1, y' = -z + 2, z' = y - 0.5: the disk's +z axis (its up) becomes -y
    turn = [[1, 0, 0, 1], [0, 0, -1, 2], [0, 1, 0, -0.5], [0, 0, 0, 1]]
    for fr in t["frames"]:
        m = fr["transform_matrix"]
        fr["transform_matrix"] = [[sum(turn[i][k] * m[k][j] for k in range(4)) for j in range(4)]
                                  for i in range(4)]
        fr["file_path"] += ".png"
    t.update(w=side, h=side)
    for name in ("transforms_train.json", "transforms_test.json"):
        os.remove(os.path.join(d, name))
    with open(os.path.join(d, "transforms.json"), "w") as f:
        json.dump(t, f)


def train_tiny_baked(nerfc, tmp, data, steps=80, res=64, extra=(), name="baked"):
    """A tiny model with the bake-friendly head and its export baked folder (a small lattice,
    no fit): (model, folder)."""
    run, folder = os.path.join(tmp, "run_" + name), os.path.join(tmp, name)
    subprocess.run([nerfc, "train", "--data", data, "--out", run, "--steps", str(steps),
                    "--bakeable"] + list(extra) + TINY, check=True, timeout=1200, env=PASSIVE)
    model = os.path.join(run, "model.nrf")
    subprocess.run([nerfc, "export", "baked", "--model", model, "--out", folder, "--res",
                    str(res), "--fit", "0", "--threads", "2"], check=True, timeout=600,
                   capture_output=True, env=PASSIVE)
    return model, folder


def make_llff(d, side=32, n=8):
    """A forward-facing capture in LLFF's layout (images/ and poses_bounds.npy: poses as
    [down, right, back | centre | h w focal] columns, then the near and far bounds), which
    nerfc trains with NDC rays: a disk before a row of cameras looking down -z."""
    os.makedirs(os.path.join(d, "images"), exist_ok=True)
    rows = []
    for k in range(n):
        img = []
        for y in range(side):
            row = []
            for x in range(side):
                r2 = (x - side / 2 + 0.5 - (k - n / 2)) ** 2 + (y - side / 2 + 0.5) ** 2
                row.append((200, 80 + 4 * y, 60, 255) if r2 < (side / 4) ** 2 else
                           (30, 30 + 3 * x, 90, 255))
            img.append(row)
        T.png_rgba(os.path.join(d, "images", "img_%03d.png" % k), side, side, img)
        tx = 0.1 * (k - n / 2)
        pose = [[0, 1, 0, tx, side], [-1, 0, 0, 0, side], [0, 0, 1, 0, 0.8 * side]]
        rows.append([v for r in pose for v in r] + [1.0, 8.0])
    head = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d, 17), }" % n
    head += " " * (63 - (10 + len(head)) % 64) + "\n"
    with open(os.path.join(d, "poses_bounds.npy"), "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(head)) + head.encode())
        f.write(b"".join(struct.pack("<d", float(v)) for r in rows for v in r))


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def start(args, prefix="http://", timeout=60, env=None):
    """Starts nerfc with args (environment env, else PASSIVE); returns (process, url) once it
    printed its address."""
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env or PASSIVE)
    t0 = time.time()
    while time.time() - t0 < timeout:
        line = p.stdout.readline()
        if not line:
            break
        i = line.find(prefix)
        if i >= 0:
            return p, line[i:].strip()
    p.kill()
    raise RuntimeError("nerfc printed no address: %s" % p.stderr.read()[-2000:])


def stop(p):
    if p.poll() is None:
        p.send_signal(2)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return p.returncode


def rss_kb(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def http(port, raw, timeout=10):
    """Sends raw bytes, returns what came back before the server closed (or timeout)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    try:
        s.sendall(raw)
        out = b""
        while True:
            try:
                b = s.recv(65536)
            except (socket.timeout, ConnectionResetError):
                break
            if not b:
                break
            out += b
        return out
    finally:
        s.close()


def status_of(resp):
    try:
        return int(resp.split(b" ", 2)[1])
    except (IndexError, ValueError):
        return None


def get(port, path, headers=""):
    return http(port, ("GET %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n%sConnection: close\r\n\r\n"
                       % (path, port, headers)).encode())


def page_token(port, path="/", headers=""):
    """The session token the viewer's page carries (its meta nerfc-token), or None."""
    m = re.search(rb'<meta name="nerfc-token" content="([^"]*)">', get(port, path, headers))
    return m.group(1).decode() if m else None


class WS:
    """A minimal WebSocket client over a raw socket (frames built by hand, so tests can break
    them)."""

    def __init__(self, port, path="/ws", headers="", timeout=20, token=None, origin=None,
                 host=None):
        """token: presented in the URL as the page does; origin: an Origin header; host: the
        Host header (default 127.0.0.1:port, "" for none)."""
        self.s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        if token is not None:
            path += ("&" if "?" in path else "?") + "token=" + token
        host = "127.0.0.1:%d" % port if host is None else host
        if host:
            headers = "Host: %s\r\n" % host + headers
        if origin is not None:
            headers += "Origin: %s\r\n" % origin
        self.s.sendall(("GET %s HTTP/1.1\r\nUpgrade: websocket\r\n"
                        "Connection: Upgrade\r\nSec-WebSocket-Key: %s\r\n"
                        "Sec-WebSocket-Version: 13\r\n%s\r\n" % (path, key, headers)).encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            b = self.s.recv(4096)
            if not b:
                break
            self.buf += b
        head, _, self.buf = self.buf.partition(b"\r\n\r\n")
        self.status = status_of(head)

    def send_frame(self, payload, opcode=1, fin=True, mask=True, length=None):
        n = len(payload) if length is None else length
        b0 = (0x80 if fin else 0) | opcode
        m = 0x80 if mask else 0
        if n < 126:
            head = struct.pack("!BB", b0, m | n)
        elif n < 65536:
            head = struct.pack("!BBH", b0, m | 126, n)
        else:
            head = struct.pack("!BBQ", b0, m | 127, n)
        if mask:
            k = os.urandom(4)
            head += k
            payload = bytes(c ^ k[i % 4] for i, c in enumerate(payload))
        self.s.sendall(head + payload)

    def send_json(self, o):
        self.send_frame(json.dumps(o).encode())

    def _need(self, n):
        while len(self.buf) < n:
            b = self.s.recv(65536)
            if not b:
                raise EOFError("closed")
            self.buf += b

    def recv(self):
        """(opcode, payload) of the next frame; EOFError when the server closed."""
        self._need(2)
        b0, b1 = self.buf[0], self.buf[1]
        n, off = b1 & 0x7F, 2
        if n == 126:
            self._need(4)
            n, off = struct.unpack("!H", self.buf[2:4])[0], 4
        elif n == 127:
            self._need(10)
            n, off = struct.unpack("!Q", self.buf[2:10])[0], 10
        self._need(off + n)
        payload, self.buf = self.buf[off:off + n], self.buf[off + n:]
        return b0 & 0x0F, payload

    def recv_until(self, want, timeout=60):
        """The next message for which want(opcode, payload) holds (pings answered)."""
        t0 = time.time()
        while time.time() - t0 < timeout:
            op, p = self.recv()
            if op == 9:
                self.send_frame(p, opcode=10)
                continue
            if op == 8:
                raise EOFError("closed by the server")
            if want(op, p):
                return op, p
        raise TimeoutError("no such message in %d s" % timeout)

    def closed_soon(self, timeout=10):
        """True when the server closes the connection within timeout."""
        self.s.settimeout(timeout)
        try:
            while True:
                op, _ = self.recv()
                if op == 8:
                    return True
        except (EOFError, ConnectionResetError, BrokenPipeError):
            return True
        except socket.timeout:
            return False

    def close(self):
        try:
            self.s.close()
        except OSError:
            pass


def frame_header(payload):
    hl = struct.unpack("<I", payload[:4])[0]
    return json.loads(payload[4:4 + hl]), payload[4 + hl:]


def png_decode(data):
    """8-bit RGB or RGBA PNG (non-interlaced) -> (w, h, channels, bytes)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        n, tag = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if tag == b"IHDR":
            w, h, depth, ctype, _, _, inter = struct.unpack(">IIBBBBB", body)
            assert depth == 8 and ctype in (2, 6) and inter == 0, "unsupported PNG"
            c = 3 if ctype == 2 else 4
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    raw, stride = zlib.decompress(idat), w * c
    out, prev = bytearray(), bytearray(stride)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - c] if i >= c else 0
            b, cc = prev[i], prev[i - c] if i >= c else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - cc
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - cc)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else cc)) & 255
        out += line
        prev = line
    return w, h, c, bytes(out)


def psnr(a, b):
    """PSNR in dB of two decoded PNGs of the same size (RGB only)."""
    (wa, ha, ca, pa), (wb, hb, cb, pb) = a, b
    assert (wa, ha) == (wb, hb), "sizes %dx%d and %dx%d" % (wa, ha, wb, hb)
    se, n = 0, 0
    for i in range(wa * ha):
        for k in range(3):
            d = pa[i * ca + k] - pb[i * cb + k]
            se += d * d
            n += 1
    mse = se / n / (255.0 * 255.0)
    return float("inf") if mse == 0 else -10 * math.log10(mse)


def render_camera_path(nerfc, model, path_json, out):
    """nerfc render --camera-path; returns the decoded frames."""
    subprocess.run([nerfc, "render", "--model", model, "--camera-path", path_json, "--out", out,
                    "--threads", "2"], check=True, timeout=600, capture_output=True, env=PASSIVE)
    names = sorted(n for n in os.listdir(out) if n.endswith(".png"))
    frames = []
    for n in names:
        with open(os.path.join(out, n), "rb") as f:
            frames.append(png_decode(f.read()))
    return frames
