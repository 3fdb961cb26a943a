"use strict";
/* The WebGL2 renderer of a nerfc baked asset (docs/baked.md, "The page"), shared by the page
 * `nerfc export baked` writes (baked.html, which inlines this file) and the live viewer (served
 * at /baked_gl.js):
 *
 *   NrfBaked.load(arrayBuffer) -> Promise<asset>  parse baked.nrf, inflate and unpack the atlas
 *   NrfBaked.create(canvas, asset) -> renderer    WebGL2 on the canvas (throws an Error without)
 *   renderer.draw(cam)   cam = {c2w: 12 numbers (camera-to-world 3x4 row-major, the model's
 *                        frame, OpenGL convention: looks down -z, +y up), fx, fy, cx, cy, w, h,
 *                        bg: [r, g, b] in 0..1 (default white)}; sizes the canvas to w x h
 *   renderer.read()      -> Uint8Array of w*h*3 RGB of the last draw, rows from the top
 *
 * The .nrf container is parsed here, the block index, the 8-bit lattice and the acceleration
 * structures go into 3D textures, and a fragment shader marches each pixel's ray exactly as
 * src/render/baked.c does (nerfc render's camera convention: pixel centres at i + 0.5). */
(function () {
  const BLOCK = 8, BP = 9, EMPTY = 0xffffffff;

  function parseNrf(buf) {
    const dv = new DataView(buf), u8 = new Uint8Array(buf);
    const magic = [0x4e, 0x52, 0x46, 0x43, 0x0d, 0x0a, 0x1a, 0x0a];
    if (buf.byteLength < 64) throw new Error("not a .nrf file");
    for (let i = 0; i < 8; i++) if (u8[i] !== magic[i]) throw new Error("not a .nrf file");
    if (dv.getUint16(8, true) !== 1) throw new Error("unsupported .nrf major version");
    const num = (o) => Number(dv.getBigUint64(o, true));
    if (num(16) !== buf.byteLength) throw new Error("truncated .nrf file");
    const nKeys = dv.getUint32(40, true), nTensors = dv.getUint32(44, true);
    const pad8 = (n) => (n + 7) & ~7, dec = new TextDecoder();
    let p = 64;
    const meta = {}, tensors = {};
    for (let i = 0; i < nKeys; i++) {
      const kl = dv.getUint16(p, true), type = dv.getUint16(p + 2, true), vl = dv.getUint32(p + 4, true);
      const key = dec.decode(u8.subarray(p + 8, p + 8 + kl - 1));
      const v = p + 8 + pad8(kl);
      if (type === 1) meta[key] = Number(dv.getBigInt64(v, true));
      else if (type === 2) meta[key] = dv.getFloat64(v, true);
      else if (type === 3) meta[key] = dec.decode(u8.subarray(v, v + vl - 1));
      else if (type === 4) {
        const a = [];
        for (let k = 0; k < vl / 8; k++) a.push(dv.getFloat64(v + 8 * k, true));
        meta[key] = a;
      }
      p = v + pad8(vl);
    }
    for (let i = 0; i < nTensors; i++) {
      const nl = dv.getUint16(p, true), dt = dv.getUint8(p + 2), nd = dv.getUint8(p + 3);
      const shape = [];
      for (let k = 0; k < nd; k++) shape.push(num(p + 8 + 8 * k));
      const off = num(p + 40), nb = num(p + 48);
      const name = dec.decode(u8.subarray(p + 64, p + 64 + nl - 1));
      if (off + nb > buf.byteLength) throw new Error("tensor " + name + " past the end");
      const data = dt === 0 ? new Float32Array(buf, off, nb / 4)
                 : dt === 2 ? new Uint32Array(buf, off, nb / 4) : new Uint8Array(buf, off, nb);
      tensors[name] = { shape, data };
      p += 64 + pad8(nl);
    }
    return { meta, tensors };
  }

  /* The stored atlas of version 2 (docs/baked.md): planar, deflated, each block's +x/+y/+z face
   * left out where the block beside it is in the atlas. Back to [nb][9^3][8] as in memory. */
  async function inflate(bytes) {
    const s = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Uint8Array(await new Response(s).arrayBuffer());
  }
  function unpackAtlas(index, nb, res, pl) {
    const rb = res / BLOCK, P = BP, N = BP * BP * BP, flags = new Uint8Array(nb);
    for (let c = 0; c < index.length; c++) {
      const a = index[c];
      if (a >= nb) continue;
      const x = c % rb, y = Math.floor(c / rb) % rb, z = Math.floor(c / (rb * rb));
      let f = 0;
      if (x + 1 < rb && index[c + 1] < nb) f |= 1;
      if (y + 1 < rb && index[c + rb] < nb) f |= 2;
      if (z + 1 < rb && index[c + rb * rb] < nb) f |= 4;
      flags[a] = f;
    }
    const stored = (q, f) => !((q % P === BLOCK && (f & 1)) || (Math.floor(q / P) % P === BLOCK && (f & 2)) ||
                               (Math.floor(q / (P * P)) === BLOCK && (f & 4)));
    let ns = 0;
    for (let i = 0; i < nb; i++) for (let q = 0; q < N; q++) ns += stored(q, flags[i]) ? 1 : 0;
    if (pl.length !== 8 * ns) throw new Error("the atlas inflates to " + pl.length + " bytes, not " + 8 * ns);
    const at = new Uint8Array(nb * N * 8);
    for (let c = 0; c < 8; c++) {
      let s = c * ns;
      for (let i = 0; i < nb; i++)
        for (let q = 0; q < N; q++) if (stored(q, flags[i])) at[(i * N + q) * 8 + c] = pl[s++];
    }
    const step = [1, rb, rb * rb];
    for (let c = index.length - 1; c >= 0; c--) {
      const a = index[c];
      if (a >= nb || !flags[a]) continue;
      for (let q = 0; q < N; q++) {
        const f = flags[a];
        if (stored(q, f)) continue;
        const l = [q % P, Math.floor(q / P) % P, Math.floor(q / (P * P))];
        let k = 0;
        while (!(l[k] === BLOCK && ((f >> k) & 1))) k++;
        l[k] = 0;
        const src = (index[c + step[k]] * N + (l[2] * P + l[1]) * P + l[0]) * 8, dst = (a * N + q) * 8;
        at.copyWithin(dst, src, src + 8);
      }
    }
    return at;
  }

  /* parse, inflate, unpack: {meta, tensors, cfg, res, nb, contract, ndc, index, atlas, mlp} */
  async function load(arrayBuffer) {
    const { meta: m, tensors: t } = parseNrf(arrayBuffer);
    const need = (name) => {
      if (!t[name]) throw new Error("baked asset without " + name);
      return t[name];
    };
    let nb, atlas;
    const index = new Uint32Array(need("bake.index").data), res = m["bake.res"];
    if (!(res >= BLOCK && res % BLOCK === 0) || index.length !== (res / BLOCK) ** 3)
      throw new Error("bake.index does not fit bake.res " + res);
    if (m["bake.version"] === 1) {
      nb = need("bake.atlas").shape[0];
      atlas = need("bake.atlas").data;
    } else if (m["bake.version"] === 2) {
      nb = m["bake.blocks"];
      atlas = unpackAtlas(index, nb, res, await inflate(need("bake.atlas_z").data));
    } else {
      throw new Error("baked asset version " + m["bake.version"] + " (this page reads 1 and 2)");
    }
    const cfg = JSON.parse(m["config.json"] || "{}");
    const ndc = cfg.ndc && !cfg.contract ? 1 : 0;
    if (ndc && !(cfg.ndc_w >= 1 && cfg.ndc_h >= 1 && cfg.ndc_f > 0))
      throw new Error("an NDC asset without its image size and focal");
    return { meta: m, tensors: t, cfg, res, nb, contract: cfg.contract ? 1 : 0, ndc, index, atlas,
             mlp: need("bake.mlp").data };
  }

  const VS = `#version 300 es
void main() {
  vec2 p = vec2(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0);
  gl_Position = vec4(p, 0.0, 1.0);
}`;

  function fragmentShader(contract, ndc) {
    return `#version 300 es
precision highp float;
precision highp int;
precision highp usampler3D;
precision highp usampler2D;
uniform highp usampler3D uInfo, uAtlas0, uAtlas1;
uniform highp usampler2D uOcc;
uniform int uRes, uAtlasBlocks, uOccW; /* lattice cells per side; blocks per atlas row; occ row */
uniform vec3 uMin, uMax, uOccLo, uOccHi;
uniform float uNear, uFar, uStep, uLogLo, uLogHi;
uniform mat3 uRot; uniform vec3 uEye; uniform vec4 uIntr; /* fx fy cx cy */
uniform vec2 uSize; uniform vec3 uBg;
uniform vec3 uNdc; /* NDC assets: the image width, height and focal of nrf_ndc_ray */
uniform vec4 W[181];
out vec4 outColor;
const float T_FLOOR = 1e-2; /* NRF_BAKED_T_FLOOR (render/baked.h): a ray stops below it, its opacity then 1 */
const float INF = 1e30;     /* INFINITY of render/baked.c */

float lut(uint q) {
  return q == 0u ? 0.0 : exp(uLogLo + float(q - 1u) * (uLogHi - uLogLo) / 254.0);
}
ivec3 blockBase(uint blk) {
  int b = int(blk), a = uAtlasBlocks;
  return ivec3(b % a, (b / a) % a, b / (a * a)) * ${BP};
}
/* the cell of lattice position g (clamped into the lattice) and its fractions */
ivec3 cellAt(vec3 g, out vec3 f) {
  g = clamp(g, vec3(0.0), vec3(float(uRes)));
  ivec3 c = min(ivec3(g), ivec3(uRes - 1));
  f = g - vec3(c);
  return c;
}
/* empty_box of render/baked.c: the side of the largest empty box of cells around cell c (corner
 * lo), or 0 when the cell's group of 2^3 cells holds density (blk: its atlas block) */
int emptyBox(ivec3 c, out ivec3 lo, out uint blk) {
  uint inf = texelFetch(uInfo, c >> 3, 0).r;
  lo = ivec3(0); blk = 0u;
  if ((inf & 0x80000000u) != 0u) {
    int dd = int(inf & 255u);
    lo = ((c >> 3) - (dd - 1)) * ${BLOCK};
    return (2 * dd - 1) * ${BLOCK};
  }
  blk = inf;
  uvec2 m = texelFetch(uOcc, ivec2(int(blk) % uOccW, int(blk) / uOccW), 0).rg;
  ivec3 g = (c >> 1) & 3;
  int bit = g.x + 4 * g.y + 16 * g.z;
  if ((((bit >= 32 ? m.y : m.x) >> uint(bit & 31)) & 1u) != 0u) return 0;
  int sh = (g.x >> 1) * 2 + (g.y >> 1) * 8 + (g.z >> 1) * 32;
  uint qw = sh >= 32 ? m.y : m.x, qm = 0x330033u << uint(sh & 31);
  int size = (m.x | m.y) == 0u ? 8 : (qw & qm) == 0u ? 4 : 2;
  lo = c & ~(size - 1);
  return size;
}
/* trilinear lookup in cell c of atlas block blk at fractions f: sigma, and rgb + features in c0
 * (rgb f0) c1 (f1..f3) */
float lookup(uint blk, ivec3 c, vec3 f, out vec4 c0, out vec4 c1) {
  ivec3 base = blockBase(blk) + (c & 7);
  c0 = vec4(0.0); c1 = vec4(0.0);
  uvec4 a[8];
  for (int j = 0; j < 8; j++) a[j] = texelFetch(uAtlas0, base + ivec3(j & 1, (j >> 1) & 1, j >> 2), 0);
  bool any = false;
  for (int j = 0; j < 8; j++) any = any || a[j].r != 0u;
  if (!any) return 0.0;
  float s = 0.0;
  for (int j = 0; j < 8; j++) {
    ivec3 o = ivec3(j & 1, (j >> 1) & 1, j >> 2);
    vec3 wv = mix(vec3(1.0) - f, f, vec3(o));
    float w = wv.x * wv.y * wv.z;
    s += w * lut(a[j].r);
    uvec4 b = texelFetch(uAtlas1, base + o, 0);
    c0 += w * vec4(a[j].gba, b.r);
    c1 += w * vec4(b.gba, 0.0);
  }
  c0 *= 1.0 / 255.0; c1 *= 1.0 / 255.0;
  return s;
}
/* a sample into the ray; false once its transmittance has fallen below the floor */
bool composite(float s, float dt, vec4 c0, vec4 c1, inout float T, inout vec4 a0, inout vec4 a1) {
  if (!(s > 0.0)) return true;
  float alpha = 1.0 - exp(-s * dt), w = T * alpha;
  a0 += w * c0; a1 += w * c1;
  T *= 1.0 - alpha;
  if (T < T_FLOOR) { T = 0.0; return false; }
  return true;
}

/* bounded (bray_begin, bray_step): sample j at ts + j dt, empty boxes skipped to the first step
 * past them */
void marchBounded(vec3 o, vec3 d, out float T, out vec4 a0, out vec4 a1) {
  float R = float(uRes);
  T = 1.0; a0 = vec4(0.0); a1 = vec4(0.0);
  vec3 sc = R / (uMax - uMin), g0 = (o - uMin) * sc, gd = d * sc, inv = vec3(0.0);
  float t0 = uNear, t1 = uFar, u0 = uNear, u1 = uFar, gl = 0.0;
  for (int k = 0; k < 3; k++) {
    gl += gd[k] * gd[k];
    if (gd[k] == 0.0) {
      if (g0[k] < 0.0 || g0[k] > R || g0[k] < uOccLo[k] || g0[k] > uOccHi[k]) return;
      continue;
    }
    inv[k] = 1.0 / gd[k];
    float ta = -g0[k] * inv[k], tb = (R - g0[k]) * inv[k];
    float ua = (uOccLo[k] - g0[k]) * inv[k], ub = (uOccHi[k] - g0[k]) * inv[k];
    if (inv[k] < 0.0) { float x = ta; ta = tb; tb = x; x = ua; ua = ub; ub = x; }
    t0 = max(t0, ta); t1 = min(t1, tb); u0 = max(u0, ua); u1 = min(u1, ub);
  }
  if (!(t0 < t1) || !(u0 < u1)) return;
  float len = sqrt(gl), dt = uStep / len, idt = len / uStep, ts = t0 + 0.5 * dt;
  float tend = min(u1, t1);
  int j = u0 > ts ? int(ceil((u0 - ts) * idt)) : 0, j1 = tend > ts ? int(ceil((tend - ts) * idt)) : 0;
  for (int it = 0; it < 65536 && j < j1; it++) {
    float t = ts + float(j) * dt;
    vec3 f;
    ivec3 c = cellAt(g0 + t * gd, f), lo;
    uint blk;
    int size = emptyBox(c, lo, blk);
    if (size == 0) {
      vec4 c0, c1;
      float s = lookup(blk, c, f, c0, c1);
      if (!composite(s, dt, c0, c1, T, a0, a1)) return;
      j++;
      continue;
    }
    float te = tend;
    for (int k = 0; k < 3; k++) {
      if (gd[k] == 0.0) continue;
      te = min(te, (float(gd[k] > 0.0 ? lo[k] + size : lo[k]) - g0[k]) * inv[k]);
    }
    if (!(te < tend)) return;
    j = max(int(ceil((te - ts) * idt)), j + 1);
  }
}

/* contracted (cray_begin, cray_step of render/baked.c): samples where k(t) = j + 1/2 on the
 * pieces of rho(t) = max(1, |y(t)|_inf), empty boxes left where the ray exits them exactly */
vec3 Y0, E, IE;
float DT0, T1, TP, TE, RP, AL, KP;
int PF;
float cline(int f, float t) {
  if (f == 6) return 1.0;
  float v = Y0[f >> 1] + t * E[f >> 1];
  return (f & 1) != 0 ? -v : v;
}
float cslope(int f) {
  if (f == 6) return 0.0;
  return (f & 1) != 0 ? -E[f >> 1] : E[f >> 1];
}
void cpiece(float t, float s0, bool first) {
  int best = -1;
  float bv = 0.0, bs = 0.0;
  for (int f = 0; f < 7; f++) {
    float s = cslope(f), v = cline(f, t);
    if (!first && !(s > s0)) continue;
    float tol = 1e-6 * max(abs(v), 1.0);
    if (best < 0 || v > bv + tol || (v >= bv - tol && s > bs)) { best = f; bv = v; bs = s; }
  }
  float te = INF;
  if (best < 0) {
    best = PF; bs = cslope(best); bv = cline(best, t);
  } else {
    for (int f = 0; f < 7; f++) {
      float s = cslope(f);
      if (!(s > bs)) continue;
      te = min(te, t + max(bv - cline(f, t), 0.0) / (s - bs));
    }
  }
  PF = best; TP = t; TE = te; RP = max(bv, 1.0); AL = bs;
}
void cadvance() {
  float dtp = TE - TP, rho = RP + AL * dtp;
  KP += dtp / (DT0 * RP * rho);
  cpiece(TE, AL, false);
}
float ctOf(float k) {
  for (int i = 0; i < 9; i++) {
    float dk = k - KP, den = 1.0 - DT0 * AL * RP * dk;
    if (den > 0.0) {
      float t = TP + DT0 * RP * RP * dk / den;
      if (t <= TE) return t;
    }
    if (!(TE < T1)) return INF;
    cadvance();
  }
  return INF;
}
float firstRoot(float A, float B, float C) {
  if (!(C < 0.0)) return 0.0;
  float disc = B * B - 4.0 * A * C;
  if (B > 0.0) return disc < 0.0 ? INF : -2.0 * C / (B + sqrt(disc));
  return A > 0.0 ? (sqrt(disc) - B) / (2.0 * A) : INF;
}
float cpieceExit(float t, vec3 lo, vec3 hi) {
  vec3 y = Y0 + t * E;
  float x = INF;
  if (PF == 6) {
    for (int k = 0; k < 3; k++) {
      float e = E[k];
      if (e > 0.0) x = min(x, (hi[k] - y[k]) * IE[k]);
      else if (e < 0.0) x = min(x, (lo[k] - y[k]) * IE[k]);
    }
    return t + max(x, 0.0);
  }
  int a = PF >> 1;
  float sg = (PF & 1) != 0 ? -1.0 : 1.0, w = max(sg * y[a], 1.0), al = sg * E[a], ial = sg * IE[a];
  float pl = sg > 0.0 ? lo[a] : -hi[a], ph = sg > 0.0 ? hi[a] : -lo[a];
  if (al > 0.0 && ph < 2.0) x = (1.0 / (2.0 - ph) - w) * ial;
  if (al < 0.0 && pl > 1.0) x = (1.0 / (2.0 - pl) - w) * ial;
  float w1 = 2.0 * w - 1.0;
  for (int b = 0; b < 3; b++) {
    if (b == a) continue;
    float yb = y[b], eb = E[b];
    if (hi[b] < 2.0) {
      float H = hi[b];
      x = min(x, firstRoot(2.0 * al * eb - H * al * al, w1 * eb + 2.0 * al * yb - 2.0 * H * w * al, w1 * yb - H * w * w));
    }
    if (lo[b] > -2.0) {
      float L = lo[b];
      x = min(x, firstRoot(L * al * al - 2.0 * al * eb, 2.0 * L * w * al - w1 * eb - 2.0 * al * yb, L * w * w - w1 * yb));
    }
  }
  return t + max(x, 0.0);
}
float cexit(float t, ivec3 lo, int size) {
  float R = float(uRes), s = 4.0 / R;
  vec3 L, H;
  for (int k = 0; k < 3; k++) {
    int a = max(lo[k], 0), z = min(lo[k] + size, uRes);
    L[k] = a == 0 ? -2.0 : float(a) * s - 2.0;
    H[k] = z == uRes ? 2.0 : float(z) * s - 2.0;
  }
  for (int i = 0; i < 9; i++) {
    float x = cpieceExit(t, L, H);
    if (x <= TE) return t + (x - t) * (1.0 - 1e-4);
    if (!(TE < T1)) return INF;
    t = TE;
    cadvance();
  }
  return INF;
}
void marchContracted(vec3 o, vec3 d, out float T, out vec4 a0, out vec4 a1) {
  float R = float(uRes), hmin = 1e30;
  T = 1.0; a0 = vec4(0.0); a1 = vec4(0.0);
  vec3 h = 0.5 * (uMax - uMin);
  Y0 = (o - (uMin + h)) / h; E = d / h; IE = h / d;
  hmin = min(h.x, min(h.y, h.z));
  DT0 = uStep * 4.0 * hmin / R; T1 = uFar;
  KP = 0.0; PF = 6;
  cpiece(uNear, 0.0, true);
  int j = 0;
  float t = ctOf(0.5);
  for (int it = 0; it < 65536 && t < T1; it++) {
    vec3 y = Y0 + t * E;
    float m = max(abs(y.x), max(abs(y.y), abs(y.z)));
    float s = m > 1.0 ? (2.0 * m - 1.0) / (m * m) : 1.0;
    vec3 f;
    ivec3 c = cellAt((y * s + 2.0) * (0.25 * R), f), lo;
    uint blk;
    int size = emptyBox(c, lo, blk);
    if (size == 0) {
      float rho = RP + AL * (t - TP);
      vec4 c0, c1;
      float sg = lookup(blk, c, f, c0, c1);
      if (!composite(sg, DT0 * rho * rho, c0, c1, T, a0, a1)) return;
      j++;
    } else {
      float x = cexit(t, lo, size);
      if (!(x < T1)) return;
      float k = KP + (x - TP) / (DT0 * RP * (RP + AL * (x - TP)));
      j = max(int(ceil(k - 0.5)), j + 1);
    }
    t = ctOf(float(j) + 0.5);
  }
}
float relu(float x) { return max(x, 0.0); }
vec3 shade(vec3 dif, vec4 ft, vec3 dir) {
  float x[23];
  vec3 a;
  for (int c = 0; c < 3; c++) {
    float v = clamp(dif[c], 1.0 / 512.0, 511.0 / 512.0);
    x[c] = v; a[c] = log(v / (1.0 - v));
  }
  x[3] = ft.x; x[4] = ft.y; x[5] = ft.z; x[6] = ft.w;
  float X = dir.x, Y = dir.y, Z = dir.z, x2 = X * X, y2 = Y * Y, z2 = Z * Z;
  x[7] = 0.28209479177387814; x[8] = -0.48860251190291987 * Y; x[9] = 0.48860251190291987 * Z;
  x[10] = -0.48860251190291987 * X; x[11] = 1.0925484305920792 * X * Y;
  x[12] = -1.0925484305920792 * Y * Z; x[13] = 0.94617469575755997 * z2 - 0.31539156525251999;
  x[14] = -1.0925484305920792 * X * Z; x[15] = 0.54627421529603959 * (x2 - y2);
  x[16] = 0.59004358992664352 * Y * (-3.0 * x2 + y2); x[17] = 2.8906114426405538 * X * Y * Z;
  x[18] = 0.45704579946446572 * Y * (1.0 - 5.0 * z2); x[19] = 0.3731763325901154 * Z * (5.0 * z2 - 3.0);
  x[20] = 0.45704579946446572 * X * (1.0 - 5.0 * z2); x[21] = 1.4453057213202769 * Z * (x2 - y2);
  x[22] = 0.59004358992664352 * X * (-x2 + 3.0 * y2);
  /* W: w0 [23][4 vec4], w1 [16][4 vec4], w2 [16] (xyz), b0 [4], b1 [4], b2 */
  vec4 h0[4], h1[4];
  for (int q = 0; q < 4; q++) { h0[q] = W[172 + q]; h1[q] = W[176 + q]; }
  for (int k = 0; k < 23; k++)
    for (int q = 0; q < 4; q++) h0[q] += x[k] * W[k * 4 + q];
  for (int k = 0; k < 16; k++) {
    float hk = relu(h0[k >> 2][k & 3]);
    for (int q = 0; q < 4; q++) h1[q] += hk * W[92 + k * 4 + q];
  }
  vec3 r = W[180].xyz;
  for (int k = 0; k < 16; k++) r += relu(h1[k >> 2][k & 3]) * W[156 + k].xyz;
  return 1.0 / (1.0 + exp(-(a + r)));
}
/* nrf_ndc_ray (scene/space.h) with the near plane at 1: the ray from the near plane on, in
 * NDC, its direction unit */
void toNdc(inout vec3 o, inout vec3 d) {
  float dz = min(d.z, -1e-6);
  float t = -(1.0 + o.z) / dz;
  vec3 p = vec3(o.x + t * d.x, o.y + t * d.y, o.z + t * dz);
  float ax = -2.0 * uNdc.z / uNdc.x, ay = -2.0 * uNdc.z / uNdc.y;
  vec3 o2 = vec3(ax * p.x / p.z, ay * p.y / p.z, 1.0 + 2.0 / p.z);
  vec3 d2 = vec3(ax * (d.x / dz - p.x / p.z), ay * (d.y / dz - p.y / p.z), -2.0 / p.z);
  o = o2;
  d = d2 / sqrt(dot(d2, d2));
}
void main() {
  vec2 px = vec2(gl_FragCoord.x, uSize.y - gl_FragCoord.y); /* image rows from the top */
  vec3 dc = vec3((px.x - uIntr.z) / uIntr.x, -(px.y - uIntr.w) / uIntr.y, -1.0);
  vec3 d = normalize(uRot * dc), o = uEye;
  ${ndc ? "toNdc(o, d);" : ""}
  float T; vec4 a0, a1;
  ${contract ? "marchContracted" : "marchBounded"}(o, d, T, a0, a1);
  float op = 1.0 - T;
  vec3 col = uBg;
  if (op >= 1e-4) {
    vec3 s = shade(a0.rgb / op, vec4(a0.a, a1.rgb) / op, d);
    col = op * s + (1.0 - op) * uBg;
  }
  outColor = vec4(col, 1.0);
}`;
  }

  /* The acceleration structures of nrf_baked_prepare (render/baked.c), built here from the
   * index and the atlas: per block of the index the Chebyshev distance in blocks to the nearest
   * occupied one (capped at DIST_MAX), merged with the index into one word per block (the atlas
   * block, or 0x80000000 | distance); per atlas block a 64-bit mask of its groups of 2^3 cells
   * whose corners hold density; the box of the occupied blocks in cells. */
  const DIST_MAX = 16; /* NRF_BAKED_DIST_MAX */
  function blockInfo(index, rb) {
    const n = rb * rb * rb, dist = new Uint8Array(n), t1 = new Uint8Array(n), t2 = new Uint8Array(n);
    for (let i = 0; i < n; i++) dist[i] = index[i] === EMPTY ? DIST_MAX : 0;
    const min3 = (src, dst, stride) => {
      for (let i = 0; i < n; i++) {
        const c = Math.floor(i / stride) % rb;
        let m = src[i];
        if (c > 0 && src[i - stride] < m) m = src[i - stride];
        if (c < rb - 1 && src[i + stride] < m) m = src[i + stride];
        dst[i] = m;
      }
    };
    for (let r = 1; r < DIST_MAX; r++) {
      min3(dist, t1, 1);
      min3(t1, t2, rb);
      min3(t2, t1, rb * rb);
      let changed = false;
      for (let i = 0; i < n; i++)
        if (t1[i] + 1 < dist[i]) { dist[i] = t1[i] + 1; changed = true; }
      if (!changed) break;
    }
    const info = new Uint32Array(n), lo = [rb, rb, rb], hi = [-1, -1, -1];
    for (let i = 0; i < n; i++) {
      info[i] = dist[i] ? (0x80000000 | dist[i]) >>> 0 : index[i];
      if (dist[i]) continue;
      const c = [i % rb, Math.floor(i / rb) % rb, Math.floor(i / (rb * rb))];
      for (let k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], c[k]); hi[k] = Math.max(hi[k], c[k]); }
    }
    const box = [0, 1, 2].map((k) => hi[k] < 0 ? [0, 0] : [lo[k] * BLOCK, (hi[k] + 1) * BLOCK]);
    return { info, lo: box.map((b) => b[0]), hi: box.map((b) => b[1]) };
  }
  function blockOccupancy(atlas, nb) {
    const occ = new Uint32Array(2 * Math.max(nb, 1)), P = BP, N = BP * BP * BP;
    for (let b = 0; b < nb; b++) {
      const base = b * N * 8;
      for (let g = 0; g < 64; g++) {
        const gx = 2 * (g & 3), gy = 2 * ((g >> 2) & 3), gz = 2 * (g >> 4);
        let any = 0;
        for (let z = gz; z <= gz + 2 && !any; z++)
          for (let y = gy; y <= gy + 2 && !any; y++)
            for (let x = gx; x <= gx + 2; x++) any |= atlas[base + ((z * P + y) * P + x) * 8];
        if (any) occ[2 * b + (g >> 5)] |= (1 << (g & 31)) >>> 0;
      }
    }
    return occ;
  }

  function compile(gl, type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }

  function create(canvas, asset) {
    const m = asset.meta, res = asset.res, nb = asset.nb, rb = res / BLOCK;
    const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error("this browser has no WebGL2");
    const max3d = gl.getParameter(gl.MAX_3D_TEXTURE_SIZE);
    const ab = Math.ceil(Math.cbrt(Math.max(nb, 1)));
    if (ab * BP > max3d || rb > max3d) throw new Error("too many blocks for this GPU's 3D textures");
    /* atlas: blocks laid out ab x ab x ab, each 9^3 texels; two RGBA8UI textures */
    const side = ab * BP, n = side * side * side;
    const A0 = new Uint8Array(4 * n), A1 = new Uint8Array(4 * n), src = asset.atlas;
    for (let b = 0; b < nb; b++) {
      const bx = (b % ab) * BP, by = (Math.floor(b / ab) % ab) * BP, bz = Math.floor(b / (ab * ab)) * BP;
      for (let p = 0; p < BP * BP * BP; p++) {
        const x = bx + p % BP, y = by + Math.floor(p / BP) % BP, z = bz + Math.floor(p / (BP * BP));
        const o = 4 * ((z * side + y) * side + x), s = (b * BP * BP * BP + p) * 8;
        for (let c = 0; c < 4; c++) { A0[o + c] = src[s + c]; A1[o + c] = src[s + 4 + c]; }
      }
    }
    const texs = [];
    const tex3d = (unit, ifmt, fmt, type, w, data) => {
      const tx = gl.createTexture();
      texs.push(tx);
      gl.activeTexture(gl.TEXTURE0 + unit);
      gl.bindTexture(gl.TEXTURE_3D, tx);
      gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
      gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
      gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
      gl.texImage3D(gl.TEXTURE_3D, 0, ifmt, w, w, w, 0, fmt, type, data);
    };
    const bi = blockInfo(asset.index, rb), occ = blockOccupancy(src, nb);
    tex3d(0, gl.R32UI, gl.RED_INTEGER, gl.UNSIGNED_INT, rb, bi.info);
    tex3d(1, gl.RGBA8UI, gl.RGBA_INTEGER, gl.UNSIGNED_BYTE, side, A0);
    tex3d(2, gl.RGBA8UI, gl.RGBA_INTEGER, gl.UNSIGNED_BYTE, side, A1);
    /* the occupancy masks: (lo, hi) 32-bit words per atlas block, rows of occW blocks */
    const max2d = gl.getParameter(gl.MAX_TEXTURE_SIZE), occW = Math.min(Math.max(nb, 1), max2d);
    const occH = Math.ceil(Math.max(nb, 1) / occW), occData = new Uint32Array(2 * occW * occH);
    if (occH > max2d) throw new Error("too many blocks for this GPU's 2D textures");
    occData.set(occ);
    const ot = gl.createTexture();
    texs.push(ot);
    gl.activeTexture(gl.TEXTURE0 + 3);
    gl.bindTexture(gl.TEXTURE_2D, ot);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RG32UI, occW, occH, 0, gl.RG_INTEGER, gl.UNSIGNED_INT, occData);
    const prog = gl.createProgram();
    gl.attachShader(prog, compile(gl, gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, compile(gl, gl.FRAGMENT_SHADER, fragmentShader(asset.contract, asset.ndc)));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    gl.useProgram(prog);
    const U = (name) => gl.getUniformLocation(prog, name);
    gl.uniform1i(U("uInfo"), 0); gl.uniform1i(U("uAtlas0"), 1); gl.uniform1i(U("uAtlas1"), 2);
    gl.uniform1i(U("uOcc"), 3);
    gl.uniform1i(U("uRes"), res); gl.uniform1i(U("uAtlasBlocks"), ab); gl.uniform1i(U("uOccW"), occW);
    gl.uniform3f(U("uOccLo"), bi.lo[0], bi.lo[1], bi.lo[2]); gl.uniform3f(U("uOccHi"), bi.hi[0], bi.hi[1], bi.hi[2]);
    const box = m["scene.aabb"];
    gl.uniform3f(U("uMin"), box[0], box[1], box[2]); gl.uniform3f(U("uMax"), box[3], box[4], box[5]);
    gl.uniform1f(U("uNear"), m["scene.near"]); gl.uniform1f(U("uFar"), m["scene.far"]);
    gl.uniform1f(U("uStep"), m["bake.step"]);
    if (asset.ndc) gl.uniform3f(U("uNdc"), asset.cfg.ndc_w, asset.cfg.ndc_h, asset.cfg.ndc_f);
    gl.uniform1f(U("uLogLo"), m["bake.log_range"][0]); gl.uniform1f(U("uLogHi"), m["bake.log_range"][1]);
    /* the view MLP (nrf_view_mlp: w0 [23][16], b0, w1 [16][16], b1, w2 [16][3], b2) as vec4s */
    const mlp = asset.mlp, Wv = new Float32Array(181 * 4);
    const w0 = 0, b0 = 23 * 16, w1 = b0 + 16, b1 = w1 + 256, w2 = b1 + 16, b2 = w2 + 48;
    for (let k = 0; k < 23; k++) for (let j = 0; j < 16; j++) Wv[k * 16 + j] = mlp[w0 + k * 16 + j];
    for (let k = 0; k < 16; k++) for (let j = 0; j < 16; j++) Wv[92 * 4 + k * 16 + j] = mlp[w1 + k * 16 + j];
    for (let k = 0; k < 16; k++) for (let c = 0; c < 3; c++) Wv[(156 + k) * 4 + c] = mlp[w2 + k * 3 + c];
    for (let j = 0; j < 16; j++) { Wv[172 * 4 + j] = mlp[b0 + j]; Wv[176 * 4 + j] = mlp[b1 + j]; }
    for (let c = 0; c < 3; c++) Wv[180 * 4 + c] = mlp[b2 + c];
    gl.uniform4fv(U("W"), Wv);
    let last = null;
    return {
      gl,
      asset,
      draw(cam) {
        const w = cam.w, h = cam.h, c = cam.c2w, bg = cam.bg || [1, 1, 1];
        if (canvas.width !== w) canvas.width = w;
        if (canvas.height !== h) canvas.height = h;
        gl.useProgram(prog);
        /* the context may be shared (create called again on the canvas): bind ours */
        texs.forEach((tx, i) => {
          gl.activeTexture(gl.TEXTURE0 + i);
          gl.bindTexture(i === 3 ? gl.TEXTURE_2D : gl.TEXTURE_3D, tx);
        });
        gl.viewport(0, 0, w, h);
        gl.uniformMatrix3fv(U("uRot"), false, [c[0], c[4], c[8], c[1], c[5], c[9], c[2], c[6], c[10]]);
        gl.uniform3f(U("uEye"), c[3], c[7], c[11]);
        gl.uniform4f(U("uIntr"), cam.fx, cam.fy, cam.cx, cam.cy);
        gl.uniform2f(U("uSize"), w, h);
        gl.uniform3f(U("uBg"), bg[0], bg[1], bg[2]);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        last = { w, h };
      },
      read() {
        if (!last) throw new Error("read() before draw()");
        const { w, h } = last, px = new Uint8Array(4 * w * h), rgb = new Uint8Array(3 * w * h);
        gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
        for (let y = 0; y < h; y++)
          for (let x = 0; x < w; x++)
            for (let c = 0; c < 3; c++) rgb[3 * (y * w + x) + c] = px[4 * ((h - 1 - y) * w + x) + c];
        return rgb;
      },
    };
  }

  window.NrfBaked = { load, create };
})();
