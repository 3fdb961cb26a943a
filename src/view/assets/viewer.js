// The nerfc viewer page: sends its camera over a WebSocket, shows the frames nerfc renders for
// it (JPEG; PNG for lossless stills), draws the training cameras, the stats of a training run
// and a camera path, which it exports as nerfstudio's camera_path.json. Poses are camera-to-world
// in the dataset's own coordinates, OpenGL convention (the camera looks down its -z, +y up).
// Once nerfc has a baked copy of the model, the page fetches it (GET /baked.nrf, with the
// session token) and draws a moving camera from it with WebGL2 (NrfBaked, baked_gl.js) at the
// canvas's size, in the model's frame (hello.scene.frame takes the dataset's coordinates there); the
// model's own frame replaces it when the camera stops. Without WebGL2, with a WebGL2 that runs
// on the CPU (unless ?gl is in the address), or with ?nogl, nerfc sends the baked frames itself.
'use strict';
(function () {
  const $ = (id) => document.getElementById(id);

  // ---- small vector and rotation helpers ----
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const len = (a) => Math.sqrt(dot(a, a));
  const unit = (a) => { const l = len(a) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  const col = (m, j) => [m[j], m[4 + j], m[8 + j]];

  function quatFromMatrix(m) { // rows of a 3x4 -> (w, x, y, z)
    const r00 = m[0], r01 = m[1], r02 = m[2], r10 = m[4], r11 = m[5], r12 = m[6], r20 = m[8], r21 = m[9], r22 = m[10];
    const tr = r00 + r11 + r22;
    let q;
    if (tr > 0) { const s = Math.sqrt(tr + 1) * 2; q = [0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s]; }
    else if (r00 > r11 && r00 > r22) { const s = Math.sqrt(1 + r00 - r11 - r22) * 2; q = [(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s]; }
    else if (r11 > r22) { const s = Math.sqrt(1 + r11 - r00 - r22) * 2; q = [(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s]; }
    else { const s = Math.sqrt(1 + r22 - r00 - r11) * 2; q = [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s]; }
    const l = Math.hypot(q[0], q[1], q[2], q[3]);
    return q.map((x) => x / l);
  }
  function quatToRows(q) {
    const [w, x, y, z] = q;
    return [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
  }
  function slerp(a, b, t) {
    let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    if (d < 0) { b = b.map((x) => -x); d = -d; }
    if (d > 0.9995) { const q = a.map((x, i) => x + t * (b[i] - x)); const l = Math.hypot(...q); return q.map((x) => x / l); }
    const th = Math.acos(d), s = Math.sin(th), wa = Math.sin((1 - t) * th) / s, wb = Math.sin(t * th) / s;
    return a.map((x, i) => wa * x + wb * b[i]);
  }
  function poseFrom(rows, eye) { // 3x3 rows + centre -> 3x4 row-major
    return [rows[0], rows[1], rows[2], eye[0], rows[3], rows[4], rows[5], eye[1], rows[6], rows[7], rows[8], eye[2]];
  }

  // ---- state ----
  const S = {
    hello: null, ws: null, connected: false, frames: 0, lastFrame: null, stats: null, history: [],
    mode: 'rgb', bg: [1, 1, 1], fov: 40, maxRes: 512, showCams: true,
    // orbit camera around target: eye = target + dist * (cos p (cos y e1 + sin y e2) + sin p up)
    target: [0, 0, 0], dist: 4, yaw: 0, pitch: 0.5, up: [0, 0, 1], e1: [1, 0, 0], e2: [0, 1, 0],
    moving: false, interactUntil: 0, dirty: true, keys: {}, stillId: 1, stills: {},
    keyframes: [], frameTimes: [], playing: false, errors: [],
    // the baked copy: its state on the server, this page's renderer of it (NrfBaked) and what
    // the picture on show is ('neural', 'gpu': drawn here, 'server': a baked frame from nerfc)
    noGL: new URLSearchParams(location.search).has('nogl'), forceGL: new URLSearchParams(location.search).has('gl'), baked: { state: 'none' }, gl: null,
    glState: 'off', glError: '', source: '', counts: { neural: 0, gpu: 0, server: 0 },
    camSeq: 0, shown: null,
  };
  const view = $('view'), glview = $('glview'), overlay = $('overlay'), status = $('status');
  const vctx = view.getContext('2d'), octx = overlay.getContext('2d');

  function setBasis(up) {
    S.up = unit(up);
    const a = Math.abs(S.up[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
    S.e1 = unit(sub(a, mul(S.up, dot(a, S.up))));
    S.e2 = cross(S.up, S.e1);
  }
  function eye() {
    const cp = Math.cos(S.pitch), d = add(add(mul(S.e1, cp * Math.cos(S.yaw)), mul(S.e2, cp * Math.sin(S.yaw))), mul(S.up, Math.sin(S.pitch)));
    return add(S.target, mul(d, S.dist));
  }
  function c2w() {
    const e = eye(), z = unit(sub(e, S.target));
    let x = cross(S.up, z);
    x = len(x) < 1e-6 ? S.e1 : unit(x);
    const y = cross(z, x);
    return [x[0], y[0], z[0], e[0], x[1], y[1], z[1], e[1], x[2], y[2], z[2], e[2]];
  }
  // Takes a pose: the orbit target goes along its view axis at the distance of the scene centre.
  function setPose(m, fov) {
    const e = col(m, 3), back = unit(col(m, 2)), centre = S.hello ? S.hello.scene.centre : [0, 0, 0];
    let d = dot(sub(e, centre), back);
    if (!(d > 1e-3)) d = Math.max(len(sub(e, centre)), 1e-2);
    S.dist = d;
    S.target = sub(e, mul(back, d));
    S.pitch = Math.asin(Math.max(-1, Math.min(1, dot(back, S.up))));
    S.yaw = Math.atan2(dot(back, S.e2), dot(back, S.e1));
    if (fov) { S.fov = fov; $('fov').value = Math.round(fov); $('fov-v').textContent = Math.round(fov); }
    S.dirty = true;
  }

  // ---- connection ----
  // The server puts its session token in the page it serves (no other page can read it) and
  // opens the socket only to a request that presents it.
  const token = (document.querySelector('meta[name="nerfc-token"]') || {}).content || '';
  function connect() {
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    const ws = new WebSocket(proto + '//' + location.host + '/ws?token=' + encodeURIComponent(token));
    ws.binaryType = 'arraybuffer';
    S.ws = ws;
    ws.onopen = () => { S.connected = true; status.textContent = 'connected'; };
    ws.onclose = () => {
      S.connected = false;
      status.textContent = 'disconnected: reload the page when nerfc runs again';
    };
    ws.onmessage = (ev) => (typeof ev.data === 'string' ? onText(JSON.parse(ev.data)) : onBinary(ev.data));
  }
  function send(o) {
    if (!S.ws || S.ws.readyState !== 1) return false;
    S.ws.send(JSON.stringify(o));
    return true;
  }

  function onText(m) {
    if (m.type === 'hello') {
      S.hello = m;
      $('arch').textContent = m.arch + (m.training ? ' · training' : '');
      setBasis(m.scene.up);
      S.maxRes = m.max_res;
      $('maxres').value = m.max_res;
      $('maxres-v').textContent = m.max_res;
      $('kf-w').value = m.scene.width;
      $('kf-h').value = m.scene.height;
      setPose(m.scene.start, m.scene.fov);
      S.history = m.history || [];
      if (m.training) {
        $('train-controls').classList.remove('hidden');
        $('share').value = m.share;
        $('share-v').textContent = m.share;
      }
      onStats(m.stats);
      onBaked(m.baked || { state: 'none' });
      S.dirty = true;
    } else if (m.type === 'baked') {
      onBaked(m);
    } else if (m.type === 'stats') {
      if (m.training && (!S.history.length || S.history[S.history.length - 1][0] !== m.step))
        S.history.push([m.step, m.loss, m.psnr, m.elapsed]);
      if (S.history.length > 4000) S.history = S.history.filter((_, i) => i % 2 === 0);
      onStats(m);
    }
  }
  function onStats(m) {
    if (!m) return;
    S.stats = m;
    if (!m.training) {
      $('s-step').textContent = S.hello ? 'model' : '–';
      drawChart();
      return;
    }
    $('s-step').textContent = m.step;
    $('s-loss').textContent = m.loss.toFixed(5);
    $('s-psnr').textContent = m.psnr.toFixed(2) + ' dB';
    $('s-rps').textContent = Math.round(m.rays_per_sec);
    $('s-time').textContent = m.elapsed.toFixed(0) + ' s' + (m.eta > 0 ? ' (eta ' + m.eta.toFixed(0) + ' s)' : '');
    $('pause').textContent = m.done ? 'Training finished' : m.paused ? 'Resume training' : 'Pause training';
    $('pause').disabled = !!m.done;
    if (!S.shareEditing && typeof m.share === 'number') { // set by any page: every page shows it
      $('share').value = m.share;
      $('share-v').textContent = +m.share.toFixed(2);
    }
    drawChart();
  }
  // The page draws this camera from the baked copy itself (RGB only: the copy has no depth map).
  const glActive = () => !!S.gl && S.mode === 'rgb';
  function onBinary(buf) {
    const dv = new DataView(buf), hl = dv.getUint32(0, true);
    const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, hl)));
    const blob = new Blob([new Uint8Array(buf, 4 + hl)], { type: head.format === 'png' ? 'image/png' : 'image/jpeg' });
    if (head.type === 'still') {
      const p = S.stills[head.id];
      delete S.stills[head.id];
      if (p) p(blob, head);
      return;
    }
    // while this page draws the baked copy, only the model's own frame of the camera on show
    // replaces it (an older camera's frame would put the picture back in time)
    const stale = () => glActive() && !(head.full && head.seq === S.camSeq);
    if (stale()) return;
    createImageBitmap(blob).then((bmp) => {
      if (stale()) { bmp.close(); return; }
      vctx.imageSmoothingEnabled = true;
      vctx.drawImage(bmp, 0, 0, view.width, view.height);
      bmp.close();
      glview.classList.add('hidden');
      S.lastFrame = head;
      shown(head.source === 'baked' ? 'server' : 'neural', head.w, head.h, head.seq);
      $('s-frame').textContent = head.w + '×' + head.h + (head.full ? '' : ' (moving)') + ', ' + head.ms.toFixed(0) + ' ms';
      if (S.stats && S.stats.training) $('s-frame').textContent += ', step ' + head.step;
    });
  }
  // A picture reached the screen: source 'neural', 'gpu' or 'server', of w x h.
  const SOURCE = { neural: 'neural', gpu: 'baked (GPU)', server: 'baked (server)' };
  function shown(source, w, h, seq) {
    S.frames++;
    S.counts[source]++;
    S.source = source;
    S.shown = { source: source, w: w, h: h, seq: seq, moving: S.moving };
    const now = performance.now();
    S.frameTimes.push(now);
    while (S.frameTimes.length && now - S.frameTimes[0] > 2000) S.frameTimes.shift();
    $('source').textContent = SOURCE[source];
    $('s-source').textContent = SOURCE[source] + ' ' + w + '×' + h;
  }

  // ---- the baked copy ----
  function onBaked(b) {
    S.baked = b;
    if (b.state === 'ready' && S.glState === 'off') loadGL();
    showBaked();
  }
  function showBaked() {
    const b = S.baked, mb = b.bytes ? ', ' + (b.bytes / 1e6).toFixed(1) + ' MB' : '';
    const how = S.glState === 'ready' ? 'drawn here (GPU)' : S.glState === 'loading' ? 'loading…'
      : 'drawn by nerfc (server)' + (S.glError ? ': ' + S.glError : '');
    const text = b.state === 'ready' ? 'ready' + mb + ', ' + how
      : b.state === 'baking' ? 'baking…' : b.state === 'failed' ? 'none: ' + b.reason : 'none';
    $('s-baked').textContent = text;
    $('s-baked').title = text;
  }
  // Fetches the copy and makes its WebGL2 renderer; where that cannot be, nerfc draws it.
  async function loadGL() {
    const server = (why) => {
      S.gl = null;
      S.glState = 'unavailable';
      S.glError = why;
      send({ type: 'renderer', value: 'server' });
      showBaked();
    };
    if (S.noGL) return server('?nogl');
    let probe = null;
    try { probe = document.createElement('canvas').getContext('webgl2'); } catch (e) { probe = null; }
    if (!probe) return server('this browser has no WebGL2');
    if (!window.NrfBaked) return server('no baked_gl.js');
    // a WebGL2 on the CPU (SwiftShader, llvmpipe) drew a 512x512 lego frame in seconds where
    // nerfc takes about 0.1 s: there nerfc draws, unless ?gl asks for this page's renderer
    const info = probe.getExtension('WEBGL_debug_renderer_info');
    const name = String(probe.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : probe.RENDERER));
    const lose = probe.getExtension('WEBGL_lose_context');
    if (lose) lose.loseContext();
    if (!S.forceGL && /swiftshader|llvmpipe|softpipe|software/i.test(name))
      return server('this browser\'s WebGL2 runs on the CPU (?gl draws here anyway)');
    S.glState = 'loading';
    showBaked();
    try {
      const r = await fetch('baked.nrf?token=' + encodeURIComponent(token), { cache: 'no-store' });
      if (!r.ok) throw new Error('baked.nrf: HTTP ' + r.status);
      const asset = await window.NrfBaked.load(await r.arrayBuffer());
      S.gl = window.NrfBaked.create(glview, asset);
      S.glState = 'ready';
      send({ type: 'renderer', value: 'gpu' });
      showBaked();
    } catch (e) {
      server(String(e && e.message || e));
    }
  }
  // The page's camera in the model's frame (the similarity hello.scene.frame = [s R | t] from the
  // dataset's coordinates, as nerfc applies it: axes rotated, centre mapped).
  function toModel(m) {
    const F = S.hello.scene.frame || [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], s = Math.hypot(F[0], F[4], F[8]) || 1, o = [];
    for (let r = 0; r < 3; r++) {
      for (let c = 0; c < 3; c++) o[4 * r + c] = (F[4 * r] * m[c] + F[4 * r + 1] * m[4 + c] + F[4 * r + 2] * m[8 + c]) / s;
      o[4 * r + 3] = F[4 * r] * m[3] + F[4 * r + 1] * m[7] + F[4 * r + 2] * m[11] + F[4 * r + 3];
    }
    return o;
  }
  // The camera's pinhole as nerfc makes it (fx = fy = h / 2 / tan(fov / 2), centred).
  function glCamera(m, fov, w, h) {
    const f = 0.5 * h / Math.tan(fov * Math.PI / 360);
    return { c2w: toModel(m), fx: f, fy: f, cx: 0.5 * w, cy: 0.5 * h, w: w, h: h, bg: S.bg };
  }
  function drawGL() {
    const w = view.width, h = view.height;
    S.glCam = { c2w: c2w(), fov: S.fov, w: w, h: h };
    try {
      S.gl.draw(glCamera(S.glCam.c2w, S.fov, w, h));
    } catch (e) { // the renderer broke (a lost context): nerfc draws the copy from now on
      S.gl = null;
      S.glState = 'unavailable';
      S.glError = String(e && e.message || e);
      send({ type: 'renderer', value: 'server' });
      showBaked();
      return;
    }
    glview.classList.remove('hidden');
    shown('gpu', w, h, S.camSeq);
  }

  // ---- drawing ----
  function resize() {
    const r = view.getBoundingClientRect(), w = Math.max(1, Math.round(r.width)), h = Math.max(1, Math.round(r.height));
    if (view.width !== w || view.height !== h) {
      view.width = overlay.width = w;
      view.height = overlay.height = h;
      S.dirty = true;
    }
  }
  function project(p, m, f, w, h) { // world point -> pixel of the current camera, or null behind it
    const d = sub(p, col(m, 3)), x = dot(d, col(m, 0)), y = dot(d, col(m, 1)), z = dot(d, col(m, 2));
    if (z > -1e-3) return null;
    return [0.5 * w + f * x / -z, 0.5 * h - f * y / -z];
  }
  function frustumPoints(m, fov, aspect, s) {
    const e = col(m, 3), x = col(m, 0), y = col(m, 1), z = col(m, 2);
    const ty = Math.tan(fov * Math.PI / 360) * s, tx = ty * aspect, c = sub(e, mul(z, s));
    return [e, add(add(c, mul(x, tx)), mul(y, ty)), add(sub(c, mul(x, tx)), mul(y, ty)),
      sub(sub(c, mul(x, tx)), mul(y, ty)), sub(add(c, mul(x, tx)), mul(y, ty)), add(c, mul(y, ty * 1.4))];
  }
  function drawOverlay() {
    const w = overlay.width, h = overlay.height, m = c2w(), f = 0.5 * h / Math.tan(S.fov * Math.PI / 360);
    octx.clearRect(0, 0, w, h);
    if (!S.hello) return;
    const s = S.hello.scene.radius * 0.08;
    const poly = (pts, colour) => {
      const q = pts.map((p) => project(p, m, f, w, h));
      if (q.some((p) => !p)) return;
      octx.strokeStyle = colour;
      octx.beginPath();
      for (const i of [1, 2, 3, 4]) { octx.moveTo(q[0][0], q[0][1]); octx.lineTo(q[i][0], q[i][1]); }
      octx.moveTo(q[1][0], q[1][1]);
      for (const i of [2, 3, 4, 1]) octx.lineTo(q[i][0], q[i][1]);
      octx.moveTo(q[1][0], q[1][1]); octx.lineTo(q[5][0], q[5][1]); octx.lineTo(q[2][0], q[2][1]);
      octx.stroke();
    };
    octx.lineWidth = 1;
    if (S.showCams) for (const c of S.hello.cameras) poly(frustumPoints(c.c2w, c.fov, c.aspect, s), 'rgba(255,160,40,0.8)');
    S.keyframes.forEach((k) => poly(frustumPoints(k.c2w, k.fov, k.aspect, s * 1.2), 'rgba(80,220,255,0.95)'));
    if (S.keyframes.length > 1) {
      const path = cameraPath(), pts = path.camera_path.map((e) => project([e.camera_to_world[3], e.camera_to_world[7], e.camera_to_world[11]], m, f, w, h));
      octx.strokeStyle = 'rgba(80,220,255,0.7)';
      octx.beginPath();
      let on = false;
      for (const p of pts) { if (!p) { on = false; continue; } if (on) octx.lineTo(p[0], p[1]); else octx.moveTo(p[0], p[1]); on = true; }
      octx.stroke();
    }
  }
  function drawChart() {
    const c = $('chart'), g = c.getContext('2d'), w = c.width, h = c.height, hs = S.history;
    g.clearRect(0, 0, w, h);
    g.fillStyle = '#888';
    g.font = '10px sans-serif';
    if (hs.length < 2) { g.fillText(S.stats && S.stats.training ? 'waiting for training…' : 'no training in this session', 6, 14); return; }
    const s0 = hs[0][0], s1 = hs[hs.length - 1][0] || 1;
    const ps = hs.map((e) => e[2]), ls = hs.map((e) => Math.log10(Math.max(e[1], 1e-8)));
    const pmin = Math.min(...ps), pmax = Math.max(...ps) + 1e-6, lmin = Math.min(...ls), lmax = Math.max(...ls) + 1e-6;
    const line = (vals, lo, hi, colour) => {
      g.strokeStyle = colour;
      g.beginPath();
      hs.forEach((e, i) => {
        const x = 4 + (w - 8) * (e[0] - s0) / Math.max(1, s1 - s0), y = h - 14 - (h - 24) * (vals[i] - lo) / (hi - lo);
        if (i) g.lineTo(x, y); else g.moveTo(x, y);
      });
      g.stroke();
    };
    line(ls, lmin, lmax, '#f08050');
    line(ps, pmin, pmax, '#60d0ff');
    g.fillStyle = '#60d0ff';
    g.fillText('PSNR ' + pmin.toFixed(1) + '–' + pmax.toFixed(1) + ' dB', 6, 10);
    g.fillStyle = '#f08050';
    g.fillText('loss (log) ' + Math.pow(10, lmax).toExponential(1) + '–' + Math.pow(10, lmin).toExponential(1), 150, 10);
    g.fillStyle = '#888';
    g.fillText('step ' + s0 + '–' + s1, 6, h - 2);
  }

  // ---- camera messages ----
  function cameraMsg(type) {
    return { type: type, c2w: c2w(), fov: S.fov, w: view.width, h: view.height, mode: S.mode, bg: S.bg, moving: S.moving };
  }
  function tick() {
    resize();
    const now = performance.now();
    const k = S.keys, sp = (S.hello ? S.hello.scene.radius : 4) * 0.015;
    if (!S.playing && (k.w || k.a || k.s || k.d || k.q || k.e)) {
      const m = c2w(), fwd = mul(col(m, 2), -1), right = col(m, 0);
      let mv = [0, 0, 0];
      if (k.w) mv = add(mv, fwd); if (k.s) mv = sub(mv, fwd);
      if (k.d) mv = add(mv, right); if (k.a) mv = sub(mv, right);
      if (k.e) mv = add(mv, S.up); if (k.q) mv = sub(mv, S.up);
      S.target = add(S.target, mul(mv, sp));
      S.interactUntil = now + 200;
      S.dirty = true;
    }
    const moving = S.dragging || now < S.interactUntil || S.playing;
    if (moving !== S.moving) { S.moving = moving; S.dirty = true; }
    if (S.dirty && S.hello) {
      S.dirty = false;
      if (send(cameraMsg('camera'))) S.camSeq++; // the server numbers a page's cameras 1, 2, ...
      if (glActive()) drawGL();
      else glview.classList.add('hidden');
      drawOverlay();
    }
    $('s-fps').textContent = S.frameTimes.length > 1 ? ((S.frameTimes.length - 1) * 1000 / (S.frameTimes[S.frameTimes.length - 1] - S.frameTimes[0])).toFixed(1) : '–';
    requestAnimationFrame(tick);
  }

  // ---- mouse, touch, keys ----
  let drag = null;
  const pointers = new Map();
  view.addEventListener('contextmenu', (e) => e.preventDefault());
  view.addEventListener('pointerdown', (e) => {
    view.setPointerCapture(e.pointerId);
    view.focus();
    pointers.set(e.pointerId, [e.clientX, e.clientY]);
    drag = { x: e.clientX, y: e.clientY, x0: e.clientX, y0: e.clientY, pan: e.button === 2 || e.shiftKey, pinch: null };
    S.dragging = true;
  });
  view.addEventListener('pointermove', (e) => {
    if (!drag || !pointers.has(e.pointerId)) return;
    pointers.set(e.pointerId, [e.clientX, e.clientY]);
    if (pointers.size === 2) { // pinch: zoom by the change of spread, pan by the move of the centre
      const [a, b] = [...pointers.values()], spread = Math.hypot(a[0] - b[0], a[1] - b[1]), cx = (a[0] + b[0]) / 2, cy = (a[1] + b[1]) / 2;
      if (drag.pinch) {
        S.dist *= drag.pinch.spread / Math.max(spread, 1);
        pan(cx - drag.pinch.cx, cy - drag.pinch.cy);
      }
      drag.pinch = { spread: spread, cx: cx, cy: cy };
      S.dirty = true;
      return;
    }
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) pan(dx, dy);
    else {
      S.yaw -= dx * 0.006;
      S.pitch = Math.max(-1.55, Math.min(1.55, S.pitch + dy * 0.006));
    }
    S.dirty = true;
  });
  const endDrag = (e) => {
    pointers.delete(e.pointerId);
    if (pointers.size) return;
    if (drag && Math.hypot(e.clientX - drag.x0, e.clientY - drag.y0) < 3) pick(e);
    drag = null;
    S.dragging = false;
    S.dirty = true;
  };
  view.addEventListener('pointerup', endDrag);
  view.addEventListener('pointercancel', endDrag);
  function pan(dx, dy) {
    const m = c2w(), s = S.dist * 2 * Math.tan(S.fov * Math.PI / 360) / view.height;
    S.target = add(S.target, add(mul(col(m, 0), -dx * s), mul(col(m, 1), dy * s)));
  }
  view.addEventListener('wheel', (e) => {
    e.preventDefault();
    S.dist *= Math.exp(e.deltaY * 0.001);
    S.dist = Math.max(1e-3, S.dist);
    S.interactUntil = performance.now() + 200;
    S.dirty = true;
  }, { passive: false });
  function pick(e) { // click near a training camera's frustum: jump to it
    if (!S.hello || !S.showCams) return;
    const r = view.getBoundingClientRect(), px = e.clientX - r.left, py = e.clientY - r.top;
    const m = c2w(), f = 0.5 * view.height / Math.tan(S.fov * Math.PI / 360), s = S.hello.scene.radius * 0.08;
    let best = -1, bd = 14;
    S.hello.cameras.forEach((c, i) => {
      const pts = frustumPoints(c.c2w, c.fov, c.aspect, s).map((p) => project(p, m, f, view.width, view.height));
      if (pts.some((p) => !p)) return;
      const cx = pts.reduce((a, p) => a + p[0], 0) / pts.length, cy = pts.reduce((a, p) => a + p[1], 0) / pts.length;
      const d = Math.hypot(cx - px, cy - py);
      if (d < bd) { bd = d; best = i; }
    });
    if (best >= 0) jumpTo(best);
  }
  function jumpTo(i) {
    const c = S.hello.cameras[i];
    setPose(c.c2w, c.fov);
  }
  const keyOf = (e) => e.key.toLowerCase();
  window.addEventListener('keydown', (e) => {
    if (e.target.tagName === 'INPUT') return;
    if ('wasdqe'.includes(keyOf(e)) && keyOf(e).length === 1) S.keys[keyOf(e)] = true;
  });
  window.addEventListener('keyup', (e) => { S.keys[keyOf(e)] = false; });
  window.addEventListener('blur', () => { S.keys = {}; });

  // ---- controls ----
  document.querySelectorAll('input[name=mode]').forEach((r) => r.addEventListener('change', () => { S.mode = r.value; S.dirty = true; }));
  $('fov').addEventListener('input', () => { S.fov = +$('fov').value; $('fov-v').textContent = S.fov; S.dirty = true; });
  $('maxres').addEventListener('input', () => { S.maxRes = +$('maxres').value; $('maxres-v').textContent = S.maxRes; });
  $('maxres').addEventListener('change', () => { send({ type: 'max_res', value: S.maxRes }); S.dirty = true; });
  $('bg').addEventListener('input', () => {
    const v = $('bg').value;
    S.bg = [1, 3, 5].map((i) => parseInt(v.substr(i, 2), 16) / 255);
    S.dirty = true;
  });
  $('frustums').addEventListener('change', () => { S.showCams = $('frustums').checked; drawOverlay(); });
  $('reset').addEventListener('click', () => { if (S.hello) setPose(S.hello.scene.start, S.hello.scene.fov); });
  $('pause').addEventListener('click', () => { if (S.stats) send({ type: 'pause', value: !S.stats.paused }); });
  $('share').addEventListener('input', () => { S.shareEditing = true; $('share-v').textContent = $('share').value; });
  $('share').addEventListener('change', () => { S.shareEditing = false; send({ type: 'share', value: +$('share').value }); });
  $('save').addEventListener('click', () => {
    const long = Math.max(view.width, view.height), s = Math.min(1, S.maxRes / long);
    still({ c2w: c2w(), fov: S.fov, w: Math.round(view.width * s), h: Math.round(view.height * s), format: 'png' })
      .then((blob) => download(blob, 'nerfc_still.png'));
  });

  function still(o) { // a full-size frame for a camera, as a Blob (PNG or JPEG)
    return new Promise((resolve) => {
      const id = S.stillId++;
      S.stills[id] = resolve;
      send({ type: 'still', id: id, c2w: o.c2w, fov: o.fov, w: o.w, h: o.h, mode: o.mode || S.mode, bg: o.bg || S.bg, format: o.format || 'png' });
    });
  }
  function download(blob, name) {
    const a = document.createElement('a');
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
  }

  // ---- camera path ----
  function addKeyframe() {
    S.keyframes.push({ c2w: c2w(), fov: S.fov, aspect: (+$('kf-w').value) / (+$('kf-h').value) });
    $('kf-n').textContent = S.keyframes.length + ' keyframe' + (S.keyframes.length === 1 ? '' : 's');
    drawOverlay();
  }
  function poseAt(t) { // t in [0, 1] along the keyframes: Catmull-Rom positions, slerped rotations
    const K = S.keyframes, n = K.length;
    if (n === 1) return { c2w: K[0].c2w.slice(), fov: K[0].fov };
    const u = Math.max(0, Math.min(1, t)) * (n - 1), j = Math.min(n - 2, Math.floor(u)), f = u - j;
    const P = (i) => {
      if (i < 0) return sub(mul(col(K[0].c2w, 3), 2), col(K[1].c2w, 3));
      if (i >= n) return sub(mul(col(K[n - 1].c2w, 3), 2), col(K[n - 2].c2w, 3));
      return col(K[i].c2w, 3);
    };
    const p0 = P(j - 1), p1 = P(j), p2 = P(j + 1), p3 = P(j + 2), f2 = f * f, f3 = f2 * f;
    const pos = [0, 1, 2].map((a) => 0.5 * ((2 * p1[a]) + (-p0[a] + p2[a]) * f + (2 * p0[a] - 5 * p1[a] + 4 * p2[a] - p3[a]) * f2 + (-p0[a] + 3 * p1[a] - 3 * p2[a] + p3[a]) * f3));
    const q = slerp(quatFromMatrix(K[j].c2w), quatFromMatrix(K[j + 1].c2w), f);
    return { c2w: poseFrom(quatToRows(q), pos), fov: K[j].fov + f * (K[j + 1].fov - K[j].fov) };
  }
  function cameraPath() { // nerfstudio's camera_path.json (poses row-major, in the dataset's coordinates)
    const sec = Math.max(0.1, +$('kf-sec').value || 4), fps = Math.max(1, +$('kf-fps').value || 30);
    const W = Math.max(16, Math.round(+$('kf-w').value || 800)), H = Math.max(16, Math.round(+$('kf-h').value || 800));
    const n = Math.max(1, Math.round(sec * fps)), path = [];
    const full = (m) => m.concat([0, 0, 0, 1]);
    for (let i = 0; i < n && S.keyframes.length; i++) {
      const p = poseAt(n === 1 ? 0 : i / (n - 1));
      path.push({ camera_to_world: full(p.c2w), fov: p.fov, aspect: W / H });
    }
    const colMajor = (m) => { const r = full(m), o = []; for (let j = 0; j < 4; j++) for (let i = 0; i < 4; i++) o.push(r[4 * i + j]); return o; };
    return {
      camera_type: 'perspective', render_height: H, render_width: W, fps: fps, seconds: sec,
      smoothness_value: 0.5, is_cycle: false, crop: null,
      keyframes: S.keyframes.map((k) => ({ matrix: JSON.stringify(colMajor(k.c2w)), fov: k.fov, aspect: W / H, override_transition_enabled: false, override_transition_sec: null })),
      camera_path: path,
    };
  }
  function showPathAt(t) {
    if (!S.keyframes.length) return;
    const p = poseAt(t);
    setPose(p.c2w, p.fov);
  }
  $('kf-add').addEventListener('click', addKeyframe);
  $('kf-del').addEventListener('click', () => { S.keyframes.pop(); $('kf-n').textContent = S.keyframes.length + ' keyframes'; drawOverlay(); });
  $('kf-clear').addEventListener('click', () => { S.keyframes = []; $('kf-n').textContent = '0 keyframes'; drawOverlay(); });
  $('kf-t').addEventListener('input', () => showPathAt(+$('kf-t').value));
  $('kf-play').addEventListener('click', () => {
    if (S.keyframes.length < 2 || S.playing) return;
    const sec = Math.max(0.1, +$('kf-sec').value || 4), t0 = performance.now();
    S.playing = true;
    const step = () => {
      const t = (performance.now() - t0) / (1000 * sec);
      $('kf-t').value = Math.min(1, t);
      showPathAt(Math.min(1, t));
      if (t < 1) requestAnimationFrame(step); else { S.playing = false; S.dirty = true; }
    };
    requestAnimationFrame(step);
  });
  $('kf-save').addEventListener('click', () => {
    if (!S.keyframes.length) return;
    download(new Blob([JSON.stringify(cameraPath(), null, 1)], { type: 'application/json' }), 'camera_path.json');
  });

  // ---- for tests and scripts ----
  window.nerfc = {
    state: () => ({ connected: S.connected, frames: S.frames, lastFrame: S.lastFrame, stats: S.stats, hello: !!S.hello, c2w: c2w(), fov: S.fov, w: view.width, h: view.height, keyframes: S.keyframes.length, history: S.history.length,
      moving: S.moving, camSeq: S.camSeq, source: S.source, shown: S.shown, counts: Object.assign({}, S.counts), baked: S.baked, glState: S.glState, glError: S.glError,
      label: $('source').textContent }),
    // the baked copy as this page drew it last: its camera (the dataset's coordinates) and RGB, base64
    glRead: () => {
      if (!S.gl || !S.glCam) return null;
      const px = S.gl.read();
      let str = '';
      for (let i = 0; i < px.length; i += 8192) str += String.fromCharCode.apply(null, px.subarray(i, i + 8192));
      return { cam: S.glCam, rgb: btoa(str) };
    },
    // for tests and benchmarks: hold the camera as a drag does (on) or let it go, and turn it
    // by da radians about the orbit's axis
    drag: (on) => { S.dragging = !!on; S.dirty = true; },
    orbit: (da) => { S.yaw += da; S.dirty = true; },
    hello: () => S.hello,
    setPose: (m, fov) => setPose(m, fov),
    still: (o) => still(o).then((blob) => new Promise((res) => { const r = new FileReader(); r.onload = () => res(r.result.split(',')[1]); r.readAsDataURL(blob); })),
    digest: () => { // a checksum of the picture on show
      const d = vctx.getImageData(0, 0, view.width, view.height).data;
      let h = 2166136261;
      for (let i = 0; i < d.length; i += 7) h = Math.imul(h ^ d[i], 16777619) >>> 0;
      return h;
    },
    addKeyframe: addKeyframe,
    cameraPath: cameraPath,
    jumpTo: jumpTo,
    zoom: (f) => { S.dist *= f; S.dirty = true; },
  };

  $('fov-v').textContent = S.fov;
  $('maxres-v').textContent = S.maxRes;
  resize();
  connect();
  requestAnimationFrame(tick);
})();
