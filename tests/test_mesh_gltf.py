#!/usr/bin/env python3
"""export mesh end to end on a tiny model (tests/viewer_util.py's disk scene): the .glb and the
.gltf (+ .bin + .png) pass the Khronos glTF validator (npm gltf-validator) with no errors and no
warnings; three.js's GLTFLoader loads both in headless Chromium (SwiftShader), they render the
same pixels, and the render of a camera matches `nerfc render` of it (silhouette and PSNR); the
.ply and .obj (+ .mtl + .png) of the same export carry the same vertices (glTF's turned to +y
up), uvs and texture; bad requests fail with one line and exit 2.
Skipped (exit 77) without node, the npm tools (sh scripts/install-deps.sh), chromium,
chromedriver or python3-selenium. Usage: test_mesh_gltf.py PATH_TO_NERFC"""
import json
import math
import os
import struct
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mesh_browser as MB  # noqa: E402
import viewer_util as U  # noqa: E402

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
SMALL = ["--resolution", "64", "--faces", "4000", "--texture-size", "256", "--threads", "2"]


def export(model, out, *extra):
    r = subprocess.run([NERFC, "export", "mesh", "--model", model, "--out", out] + list(extra),
                       capture_output=True, text=True, timeout=600, env=U.PASSIVE)
    assert r.returncode == 0, r.stderr
    return r.stderr


def glb_arrays(path):
    """POSITION, TEXCOORD_0 and the indices of a .glb's one primitive."""
    with open(path, "rb") as f:
        data = f.read()
    doc = MB.glb_json(path)
    jlen = struct.unpack_from("<I", data, 12)[0]
    bin_ = data[28 + jlen:]
    prim = doc["meshes"][0]["primitives"][0]

    def acc(i, dt, k):
        a = doc["accessors"][i]
        v = doc["bufferViews"][a["bufferView"]]
        return np.frombuffer(bin_, dtype=dt, count=a["count"] * k,
                             offset=v.get("byteOffset", 0)).reshape(-1, k)
    at = prim["attributes"]
    return acc(at["POSITION"], "<f4", 3), acc(at["TEXCOORD_0"], "<f4", 2), acc(
        prim["indices"], "<u4", 1).reshape(-1, 3)


def read_ply(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode()
    tex = [l.split(" ", 2)[2] for l in head.splitlines() if l.startswith("comment TextureFile ")]
    props, nv, in_v = [], 0, False
    for line in head.splitlines():
        w = line.split()
        if w[:2] == ["element", "vertex"]:
            nv, in_v = int(w[2]), True
        elif w[:2] == ["element", "face"]:
            in_v = False
        elif w and w[0] == "property" and in_v:
            props.append((w[2], {"float": "<f4", "uchar": "u1"}[w[1]]))
    v = np.frombuffer(data, dtype=np.dtype(props), count=nv, offset=end)
    return v, tex


def main():
    why = MB.missing_tools()
    if why:
        print("SKIPPED: %s" % why)
        return MB.SKIP
    with tempfile.TemporaryDirectory(prefix="nrf_mesh_gltf_") as tmp:
        data, model = U.train_tiny(NERFC, tmp, steps=150)
        glb, gltf = os.path.join(tmp, "m.glb"), os.path.join(tmp, "g", "m2.gltf")
        log = export(model, glb, *SMALL)
        assert "wrote" in log and "texture" in log, log
        export(model, gltf, *SMALL)
        for f in ("m2.gltf", "m2.bin", "m2.png"):
            assert os.path.exists(os.path.join(tmp, "g", f)), f
        # the validator: no errors, no warnings
        for path in (glb, gltf):
            v = MB.validate(path)
            print("validator %s: %d errors, %d warnings, %d infos" %
                  (os.path.basename(path), v["numErrors"], v["numWarnings"], v["numInfos"]))
            assert v["numErrors"] == 0 and v["numWarnings"] == 0, v["messages"]
        pos, uv, tri = glb_arrays(glb)
        print("glb: %d vertices, %d triangles, %d bytes" % (len(pos), len(tri),
                                                            os.path.getsize(glb)))
        assert 0 < len(tri) <= 4000
        # PLY and OBJ of the same export: the same vertices before glTF's turn to +y up
        ply, obj = os.path.join(tmp, "m.ply"), os.path.join(tmp, "m.obj")
        export(model, ply, *SMALL)
        export(model, obj, *SMALL)
        v, tex = read_ply(ply)
        assert tex == ["m.png"] and os.path.exists(os.path.join(tmp, "m.png")), tex
        assert len(v) == len(pos)
        p = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
        turned = p @ MB.gltf_axes((0, 0, 1)).T  # Blender data: +z up
        assert np.abs(turned - pos).max() < 1e-5, np.abs(turned - pos).max()
        assert np.abs(v["s"] - uv[:, 0]).max() < 1e-6 and np.abs(v["t"] - (1 - uv[:, 1])).max() < 1e-6
        with open(obj) as f:
            lines = f.read().splitlines()
        assert "mtllib m.mtl" in lines and "usemtl nerfc_texture" in lines
        assert sum(l.startswith("v ") for l in lines) == len(pos)
        assert sum(l.startswith("vt ") for l in lines) == len(pos)
        assert sum(l.startswith("f ") for l in lines) == len(tri)
        with open(os.path.join(tmp, "m.mtl")) as f:
            assert "map_Kd m.png" in f.read()
        w, h, _, _ = U.png_decode(open(os.path.join(tmp, "m.png"), "rb").read())
        assert (w, h) == (256, 256)
        # three.js: a camera of the scene, against nerfc's render of it
        side, fov = 96, 30.0
        c2w = U.orbit_pose((0, 0, 0), (0, 0, 1), 4.0, 0.5, 0.3)
        path = os.path.join(tmp, "cam.json")
        with open(path, "w") as f:
            json.dump({"camera_type": "perspective", "render_width": side, "render_height": side,
                       "fps": 1, "seconds": 1,
                       "camera_path": [{"camera_to_world": list(c2w) + [0, 0, 0, 1], "fov": fov,
                                        "aspect": 1.0}]}, f)
        ref = U.render_camera_path(NERFC, model, path, os.path.join(tmp, "ref"))[0]
        want = np.frombuffer(ref[3], dtype=np.uint8).reshape(side, side, ref[2])[..., :3] / 255.0
        R = np.eye(4)
        R[:3, :3] = MB.gltf_axes((0, 0, 1))
        cam = R @ np.vstack([np.asarray(c2w).reshape(3, 4), [0, 0, 0, 1]])
        renders = []
        for f in (glb, gltf):
            with MB.Browser(f) as b:
                assert b.info["meshes"] == 1 and b.info["unlit"] == 1, b.info
                renders.append(b.render(cam, fov, side, side))
                errs = [e for e in b.errors() if "favicon" not in e["message"]]
                assert not errs, errs
        same = np.abs(renders[0] - renders[1]).max()
        print("glb and gltf renders differ by at most %.4f" % same)
        assert same < 1.5 / 255
        img = renders[0]
        a = img[..., 3]
        got = img[..., :3] + (1 - a)[..., None]
        mse = float(np.mean((got - want) ** 2))
        p = 10 * math.log10(1 / mse)
        ink_ref = want.min(2) < 0.94
        ink = a > 0.5
        iou = (ink & ink_ref).sum() / max(1, (ink | ink_ref).sum())
        print("three.js vs nerfc render: PSNR %.2f dB, silhouette IoU %.3f (%d pixels of the "
              "object)" % (p, iou, ink_ref.sum()))
        assert ink_ref.sum() > 500, "the camera does not see the object"
        assert p >= MESH_VS_RENDER_DB, p
        assert iou >= MESH_VS_RENDER_IOU, iou
        # bad requests: one line, exit 2
        for args, word in ((["--out", os.path.join(tmp, "x.stl")], ".stl"),
                           (["--out", glb, "--texture-size", "8"], "--texture-size"),
                           (["--out", glb, "--method", "marching"], "--method")):
            r = subprocess.run([NERFC, "export", "mesh", "--model", model] + args,
                               capture_output=True, text=True, timeout=60)
            lines = r.stderr.strip().splitlines()
            assert r.returncode == 2 and len(lines) == 1 and word in lines[0], (args, r.stderr)
        r = subprocess.run([NERFC, "export", "mesh", "--model", os.path.join(tmp, "none.nrf"),
                            "--out", glb], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and "none.nrf" in r.stderr, r.stderr
    print("passed")
    return 0


# floors just under the figures of 2026-12-24: 23.46 dB and IoU 0.843 (the tiny model's faint
# haze counts as object in its render: the mesh leaves it out)
MESH_VS_RENDER_DB = 22.5
MESH_VS_RENDER_IOU = 0.8

if __name__ == "__main__":
    sys.exit(main())
