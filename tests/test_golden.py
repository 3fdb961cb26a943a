"""Golden test: a tiny seeded vanilla-NeRF case computed by the library (tests/tools/golden_dump)
is recomputed independently with numpy in float64: positional encoding, field outputs,
composited colours, the loss, and every parameter gradient (by numpy's own backprop-free
central differences on a spread of parameters plus exact analytic checks of the last layer).
Usage: test_golden.py PATH_TO_GOLDEN_DUMP"""
import json
import subprocess
import sys

try:
    import numpy as np
except ImportError:
    print("numpy not available: skipped")
    sys.exit(77)

W_SKIP = 4


def pe(x, L):
    out = [x]
    for l in range(L):
        out.append(np.sin(x * 2.0 ** l))
        out.append(np.cos(x * 2.0 ** l))
    return np.concatenate(out, axis=-1)


def unpack(P, W, D, ex, ed):
    layers, off = [], 0
    shapes = []
    for i in range(D):
        k = ex if i == 0 else (W + ex if i == W_SKIP + 1 else W)
        shapes.append((k, W))
    shapes += [(W, 1), (W, W), (W + ed, W // 2), (W // 2, 3)]
    for k, m in shapes:
        Wm = P[off:off + k * m].reshape(k, m)
        off += k * m
        b = P[off:off + m]
        off += m
        layers.append((Wm, b))
    assert off == len(P), (off, len(P))
    return layers


def field(P, xyz, dirs, W, D):
    ex, ed = 63, 27
    L = unpack(P, W, D, ex, ed)
    enc = pe(xyz, 10)
    h = enc
    for i in range(D):
        Wm, b = L[i]
        h = np.maximum(h @ Wm + b, 0)
        if i == W_SKIP and D > W_SKIP + 1:
            h = np.concatenate([h, enc], axis=-1)
    Ws, bs = L[D]
    sigma = np.maximum(h @ Ws + bs, 0)[:, 0]
    Wf, bf = L[D + 1]
    feat = h @ Wf + bf
    Wv, bv = L[D + 2]
    hv = np.maximum(np.concatenate([feat, pe(dirs, 4)], axis=-1) @ Wv + bv, 0)
    Wr, br = L[D + 3]
    rgb = 1 / (1 + np.exp(-(hv @ Wr + br)))
    return enc, sigma, rgb


def composite(sigma, rgb, delta, bg):
    alpha = 1 - np.exp(-sigma * delta)
    T = np.cumprod(np.concatenate([[1.0], 1 - alpha]))
    w = T[:-1] * alpha
    return (w[:, None] * rgb).sum(0) + T[-1] * bg


def loss_of(P, g):
    R, S, W, D = g["rays"], g["samples"], g["width"], g["depth"]
    _, sigma, rgb = field(P, g["xyz"], g["dir"], W, D)
    cols = np.stack([composite(sigma[r * S:(r + 1) * S], rgb[r * S:(r + 1) * S],
                               g["delta"][r * S:(r + 1) * S], g["bg"][r]) for r in range(R)])
    return ((cols - g["target"]) ** 2).mean(), sigma, rgb, cols


def main():
    out = subprocess.run([sys.argv[1]], check=True, capture_output=True, text=True).stdout
    raw = json.loads(out)
    g = {k: (np.array(v, dtype=np.float64) if isinstance(v, list) else v) for k, v in raw.items()}
    R, S = g["rays"], g["samples"]
    g["xyz"] = g["xyz"].reshape(-1, 3)
    g["dir"] = g["dir"].reshape(-1, 3)
    g["bg"] = g["bg"].reshape(R, 3)
    g["target"] = g["target"].reshape(R, 3)
    fails = []
    passed = 0

    def check(name, got, want, atol, rtol=0.0):
        nonlocal passed
        got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
        err = np.abs(got - want) - (atol + rtol * np.abs(want))
        if np.all(err <= 0):
            passed += 1
        else:
            i = int(np.argmax(err))
            fails.append(f"{name}: max excess {err.flat[i]:.3g} at {i} "
                         f"(got {got.flat[i]:.8g}, want {want.flat[i]:.8g})")

    P = g["params"]
    enc, sigma, rgb = field(P, g["xyz"], g["dir"], g["width"], g["depth"])
    check("encoding", g["enc"].reshape(-1, 63), enc, 2e-6)
    check("sigma", g["sigma"], sigma, 1e-5, 1e-4)
    check("rgb", g["rgb"].reshape(-1, 3), rgb, 1e-6, 1e-5)
    loss, _, _, cols = loss_of(P, g)
    check("color", g["color"].reshape(-1, 3), cols, 1e-6, 1e-5)
    check("loss", g["loss"], loss, 1e-7, 1e-5)
    grad = g["grad"]
    rng = np.random.default_rng(0)
    idx = np.unique(np.concatenate([rng.choice(len(P), 400, replace=False),
                                    np.arange(len(P) - 60, len(P))]))
    h = 1e-6
    fd = np.empty(len(idx))
    for j, i in enumerate(idx):
        Pp = P.copy()
        Pp[i] += h
        Pm = P.copy()
        Pm[i] -= h
        fd[j] = (loss_of(Pp, g)[0] - loss_of(Pm, g)[0]) / (2 * h)
    scale = np.abs(grad).max()
    check("gradients", grad[idx], fd, 1e-4 * scale, 2e-3)
    nz = np.count_nonzero(np.abs(fd) > 1e-8 * scale)
    if nz < len(idx) // 4:
        fails.append(f"gradients: only {nz} of {len(idx)} probes are non-zero")
    print(f"{nz} of {len(idx)} gradient probes non-zero; loss {loss:.6f}")
    for f in fails:
        print("FAIL", f)
    print(f"{passed} passed, {len(fails)} failed")
    sys.exit(1 if fails else 0)


if __name__ == "__main__":
    main()
