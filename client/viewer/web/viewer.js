// The DNMap viewer page: region meshes (binary, client/viewer/mesh_codec.hpp) and the map's state (JSON)
// from dnmap-viewer's WebSocket; three.js r111 from Debian's libjs-three.
'use strict';

const params = new URLSearchParams(location.search);
const view = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.setClearColor(0x10141a);
view.appendChild(renderer.domElement);

const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.5, 5000);
camera.up.set(0, 0, 1);  // the map's z is up
camera.position.set(-60, -60, 80);
const controls = new THREE.OrbitControls(camera, renderer.domElement);
controls.target.set(0, 0, 0);
controls.screenSpacePanning = true;
controls.update();
let userMoved = false;
controls.addEventListener('start', () => { userMoved = true; });
// Frames are drawn on demand: when the camera moves, a region mesh or the state changes. A page that
// redraws 60 times a second keeps a software renderer (and the main thread that reads the WebSocket)
// busy for nothing.
let needsRender = true;
const redraw = () => { needsRender = true; };
controls.addEventListener('change', redraw);

// ?view=cx,cy,cz,tx,ty,tz fixes the camera (a test's screenshots are then comparable); otherwise the
// camera frames the map as it grows, until the user moves it.
const fixedView = params.get('view');
if (fixedView) {
  const v = fixedView.split(',').map(Number);
  if (v.length === 6 && v.every(Number.isFinite)) {
    camera.position.set(v[0], v[1], v[2]);
    controls.target.set(v[3], v[4], v[5]);
    controls.update();
    userMoved = true;
  }
}

// Colour by height: a perceptual ramp over the map's height range, shaded by the normal.
const heightRange = { min: 0, max: 10 };
const material = new THREE.ShaderMaterial({
  uniforms: { zmin: { value: 0 }, zmax: { value: 10 }, light: { value: new THREE.Vector3(0.4, 0.3, 0.85).normalize() } },
  vertexShader: `
    varying float vZ; varying vec3 vN;
    void main() {
      vZ = position.z; vN = normal;
      gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0);
    }`,
  fragmentShader: `
    uniform float zmin, zmax; uniform vec3 light; varying float vZ; varying vec3 vN;
    vec3 ramp(float t) {
      t = clamp(t, 0.0, 1.0);
      vec3 a = vec3(0.36, 0.42, 0.85), b = vec3(0.20, 0.72, 0.78), c = vec3(0.55, 0.82, 0.30), d = vec3(0.98, 0.80, 0.25), e = vec3(0.90, 0.30, 0.20);
      if (t < 0.25) return mix(a, b, t / 0.25);
      if (t < 0.5) return mix(b, c, (t - 0.25) / 0.25);
      if (t < 0.75) return mix(c, d, (t - 0.5) / 0.25);
      return mix(d, e, (t - 0.75) / 0.25);
    }
    void main() {
      vec3 n = normalize(vN);
      if (!gl_FrontFacing) n = -n;
      float shade = 0.45 + 0.55 * max(dot(n, light), 0.0);
      gl_FragColor = vec4(ramp((vZ - zmin) / max(zmax - zmin, 0.1)) * shade, 1.0);
    }`,
  side: THREE.DoubleSide,
});

const regions = new Map();   // "x,y" -> { mesh, border, version, bounds }
const mapGroup = new THREE.Group();
const borderGroup = new THREE.Group();
const robotGroup = new THREE.Group();
scene.add(mapGroup, borderGroup, robotGroup);
let regionSize = 50;
let lastState = null;
const stats = { messages: 0, bytes: 0, regions: 0, triangles: 0, frames: 0, fps: 0, updates: 0, frame_ms: 0 };
window.dnmapStats = stats;  // read by the browser test

function decodeRegion(buffer) {
  const dv = new DataView(buffer);
  const kind = dv.getUint8(0), wide = (dv.getUint8(1) & 1) !== 0;
  const rx = dv.getInt32(4, true), ry = dv.getInt32(8, true);
  const version = Number(dv.getBigUint64(12, true));
  if (kind === 2) return { rx, ry, version, removed: true };
  if (kind !== 1) throw new Error('unknown message kind ' + kind);
  const nv = dv.getUint32(20, true), nt = dv.getUint32(24, true);
  const origin = [0, 1, 2].map(k => dv.getFloat32(28 + 4 * k, true));
  const step = [0, 1, 2].map(k => dv.getFloat32(40 + 4 * k, true));
  const pad4 = n => (n + 3) & ~3;
  const normalsAt = pad4(52 + 6 * nv), indicesAt = pad4(normalsAt + 3 * nv);
  const q = new Uint16Array(buffer, 52, 3 * nv);
  const positions = new Float32Array(3 * nv);
  for (let i = 0; i < nv; ++i)
    for (let k = 0; k < 3; ++k) positions[3 * i + k] = origin[k] + q[3 * i + k] * step[k];
  const n8 = new Int8Array(buffer, normalsAt, 3 * nv);
  const normals = new Float32Array(3 * nv);
  for (let i = 0; i < 3 * nv; ++i) normals[i] = n8[i] / 127;
  const indices = wide ? new Uint32Array(buffer, indicesAt, 3 * nt) : new Uint16Array(buffer, indicesAt, 3 * nt);
  return { rx, ry, version, nv, nt, positions, normals, indices: indices.slice(), origin, step };
}

function regionBorder(rx, ry, z) {
  const s = regionSize, x0 = rx * s, y0 = ry * s;
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute(
    [x0, y0, z, x0 + s, y0, z, x0 + s, y0, z, x0 + s, y0 + s, z, x0 + s, y0 + s, z, x0, y0 + s, z, x0, y0 + s, z, x0, y0, z], 3));
  return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0xffd27a, transparent: true, opacity: 0.55 }));
}

function updateHeightRange() {
  let lo = Infinity, hi = -Infinity;
  for (const r of regions.values()) if (r.bounds) { lo = Math.min(lo, r.bounds.min.z); hi = Math.max(hi, r.bounds.max.z); }
  if (lo < hi) {
    heightRange.min = lo; heightRange.max = Math.min(hi, lo + 30);
    material.uniforms.zmin.value = heightRange.min;
    material.uniforms.zmax.value = heightRange.max;
  }
}

function frameMap() {
  if (userMoved) return;
  const box = new THREE.Box3();
  for (const r of regions.values()) if (r.bounds) box.union(r.bounds);
  if (lastState) for (const rb of lastState.robots) box.expandByPoint(new THREE.Vector3(...rb.position));
  if (box.isEmpty()) return;
  const c = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const d = Math.max(size.x, size.y, 20) * 0.95;
  controls.target.copy(c);
  camera.position.set(c.x - 0.55 * d, c.y - 0.75 * d, c.z + 0.85 * d);
  controls.update();
}

function applyRegion(m) {
  const key = m.rx + ',' + m.ry;
  let r = regions.get(key);
  const replacing = r !== undefined && r.mesh !== null;
  if (m.removed) {
    if (r) { if (r.mesh) { mapGroup.remove(r.mesh); r.mesh.geometry.dispose(); } borderGroup.remove(r.border); regions.delete(key); }
    return;
  }
  if (!r) { r = { mesh: null, border: null, version: 0, bounds: null, triangles: 0 }; regions.set(key, r); }
  if (r.mesh) { mapGroup.remove(r.mesh); r.mesh.geometry.dispose(); }
  r.mesh = null;
  r.version = m.version;
  r.triangles = m.nt;
  if (m.nt > 0) {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(m.positions, 3));
    g.setAttribute('normal', new THREE.BufferAttribute(m.normals, 3));
    g.setIndex(new THREE.BufferAttribute(m.indices, 1));
    g.computeBoundingBox();
    g.computeBoundingSphere();
    r.mesh = new THREE.Mesh(g, material);
    r.bounds = g.boundingBox.clone();
    mapGroup.add(r.mesh);
  }
  if (r.border) borderGroup.remove(r.border);
  r.border = regionBorder(m.rx, m.ry, r.bounds ? r.bounds.min.z : 0);
  borderGroup.add(r.border);
  stats.regions = regions.size;
  stats.triangles = [...regions.values()].reduce((s, x) => s + x.triangles, 0);
  updateHeightRange();
  frameMap();
  redraw();
  // An update in place (not the initial map): tell the viewer, which times tile-to-browser latency.
  if (replacing) { stats.updates++; send({ type: 'ack', region: [m.rx, m.ry], version: m.version }); }
}

// Robots: a cone at the latest pose and the recent trajectory.
const robotColours = [0xff5fa2, 0x5fd3ff, 0xfff05f, 0xa2ff5f, 0xc49bff, 0xff9b5f];
const robotObjects = new Map();
function updateRobots(robots) {
  robots.forEach((rb, i) => {
    let o = robotObjects.get(rb.id);
    const colour = robotColours[i % robotColours.length];
    if (!o) {
      const cone = new THREE.Mesh(new THREE.ConeBufferGeometry(1.2, 3.5, 12), new THREE.MeshBasicMaterial({ color: colour }));
      const line = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: colour }));
      robotGroup.add(cone, line);
      o = { cone, line };
      robotObjects.set(rb.id, o);
    }
    o.cone.position.set(...rb.position);
    o.cone.rotation.set(0, 0, rb.yaw - Math.PI / 2);  // the cone's tip (+y) along the heading
    const pts = rb.path.flat();
    o.line.geometry.dispose();
    o.line.geometry = new THREE.BufferGeometry();
    o.line.geometry.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
  });
}

const fmtBytes = b => b > 1e6 ? (b / 1e6).toFixed(2) + ' MB' : (b / 1e3).toFixed(1) + ' kB';
function updateStatus(s) {
  lastState = s;
  window.dnmapState = s;  // read by the browser test
  regionSize = s.region_size;
  const sv = s.server;
  const rows = [];
  if (sv) {
    rows.push(['server', sv.id + (sv.age_s > 5 ? ` (silent ${sv.age_s.toFixed(0)} s)` : '')]);
    rows.push(['submaps', sv.submaps + ' (' + (sv.points / 1e6).toFixed(1) + ' M points)']);
    rows.push(['training', sv.training_rate.toFixed(0) + ' it/s, ' + sv.queue_depth + ' regions queued'
      + (sv.oldest_unpublished_s > 0 ? `, oldest scan ${sv.oldest_unpublished_s.toFixed(1)} s` : '')]);
    rows.push(['refining', sv.work_regions === 0 ? 'idle'
      : `${sv.work_regions} regions, ${sv.refine_iterations_left} iterations left`]);
    rows.push(['model', 'v' + sv.model_version]);
  } else rows.push(['server', 'no status yet']);
  rows.push(['tiles', s.tiles.length + ', ' + fmtBytes(s.tiles.reduce((a, t) => a + t.tile_bytes, 0))]);
  rows.push(['mesh', stats.triangles.toLocaleString() + ' triangles, ' + fmtBytes(stats.bytes) + ' received']);
  const v = s.viewer;
  rows.push(['latency', 'tile→mesh p95 ' + (1000 * v.mesh_latency_p95_s).toFixed(0) + ' ms, tile→browser p95 ' +
    (1000 * v.browser_latency_p95_s).toFixed(0) + ' ms']);
  rows.push(['page', stats.frame_ms.toFixed(0) + ' ms per frame, drawn on change']);
  for (const rb of s.robots) rows.push([rb.id, rb.submaps + ' submaps, at ' + rb.position.map(x => x.toFixed(0)).join(', ')]);
  document.getElementById('status-body').innerHTML =
    '<table>' + rows.map(r => `<tr><td>${esc(r[0])}</td><td>${esc(r[1])}</td></tr>`).join('') + '</table>';
  updateRobots(s.robots);
  redraw();  // labels' ages, robots
  const tileOf = new Map(s.tiles.map(t => [t.region[0] + ',' + t.region[1], t]));
  for (const [key, r] of regions) r.tile = tileOf.get(key);
}
const esc = t => String(t).replace(/[&<>"]/g, c => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));

// Region labels (version and age), projected onto the screen each frame.
const labels = document.getElementById('labels');
const labelDivs = new Map();
function updateLabels() {
  const seen = new Set();
  const now = Date.now() / 1000;
  for (const [key, r] of regions) {
    if (!r.tile || !lastState) continue;
    const [rx, ry] = key.split(',').map(Number);
    const p = new THREE.Vector3((rx + 0.5) * regionSize, (ry + 0.5) * regionSize, r.bounds ? r.bounds.max.z + 2 : 2).project(camera);
    if (p.z > 1) continue;
    let div = labelDivs.get(key);
    if (!div) { div = document.createElement('div'); div.className = 'label'; labels.appendChild(div); labelDivs.set(key, div); }
    const age = r.tile.age_s + (now - lastStateAt);
    div.textContent = `(${rx},${ry}) v${r.tile.version} · ${age < 90 ? age.toFixed(0) + ' s' : (age / 60).toFixed(0) + ' min'}`;
    div.style.left = ((p.x + 1) / 2 * window.innerWidth) + 'px';
    div.style.top = ((1 - p.y) / 2 * window.innerHeight) + 'px';
    seen.add(key);
  }
  for (const [key, div] of labelDivs) if (!seen.has(key)) { div.remove(); labelDivs.delete(key); }
}
let lastStateAt = Date.now() / 1000;

// Click: ray-cast the mesh, ask the viewer for the SDF and gradient at the hit point.
const raycaster = new THREE.Raycaster();
let downAt = null;
renderer.domElement.addEventListener('pointerdown', e => { downAt = [e.clientX, e.clientY]; });
renderer.domElement.addEventListener('pointerup', e => {
  if (!downAt || Math.hypot(e.clientX - downAt[0], e.clientY - downAt[1]) > 4) return;
  const ndc = new THREE.Vector2(e.clientX / window.innerWidth * 2 - 1, -(e.clientY / window.innerHeight) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  const hit = raycaster.intersectObjects(mapGroup.children)[0];
  if (!hit) return;
  marker.position.copy(hit.point);
  marker.visible = true;
  redraw();
  send({ type: 'query', p: [hit.point.x, hit.point.y, hit.point.z] });
});
const marker = new THREE.Mesh(new THREE.SphereBufferGeometry(0.6, 12, 8), new THREE.MeshBasicMaterial({ color: 0xffffff }));
marker.visible = false;
scene.add(marker);
function showQuery(q) {
  const g = q.gradient, gn = Math.hypot(...g);
  document.getElementById('query').innerHTML =
    `<b>at</b> ${q.p.map(x => x.toFixed(2)).join(', ')} (region ${q.region.join(',')} v${q.tile_version})<br>` +
    `<b>SDF</b> ${q.sdf === null ? 'none' : q.sdf.toFixed(3) + ' m'} ${q.observed ? '' : '(unobserved)'}<br>` +
    `<b>gradient</b> ${g.map(x => x.toFixed(3)).join(', ')} (|g| ${gn.toFixed(3)})`;
}

// The stream, reconnecting if the viewer restarts.
let ws = null;
function send(obj) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); }
function connect() {
  ws = new WebSocket((location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws');
  ws.binaryType = 'arraybuffer';
  const conn = document.getElementById('conn');
  ws.onopen = () => { conn.textContent = 'live'; conn.className = 'ok'; };
  ws.onclose = () => { conn.textContent = 'disconnected'; conn.className = 'bad'; setTimeout(connect, 2000); };
  ws.onmessage = e => {
    stats.messages++;
    if (typeof e.data === 'string') {
      stats.bytes += e.data.length;
      const m = JSON.parse(e.data);
      if (m.type === 'state') { lastStateAt = Date.now() / 1000; updateStatus(m); frameMap(); }
      else if (m.type === 'query') showQuery(m);
    } else {
      stats.bytes += e.data.byteLength;
      applyRegion(decodeRegion(e.data));
    }
  };
}
connect();

window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
  redraw();
});

// stats.fps: frames drawn per second (on demand, so low while nothing changes); stats.frame_ms: the
// time of the latest frame, drawn to completion (readPixels waits for the renderer).
let fpsFrames = 0, fpsSince = performance.now();
const pixel = new Uint8Array(4);
function drawFrame() {
  const t0 = performance.now();
  renderer.render(scene, camera);
  const gl = renderer.getContext();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
  stats.frame_ms = performance.now() - t0;
  updateLabels();
  stats.frames++;
  fpsFrames++;
}
function animate() {
  requestAnimationFrame(animate);
  controls.update();
  if (needsRender) { needsRender = false; drawFrame(); }
  const t = performance.now();
  if (t - fpsSince > 1000) { stats.fps = 1000 * fpsFrames / (t - fpsSince); fpsFrames = 0; fpsSince = t; }
}
animate();
// For benchmarks: draws `n` frames back to back and returns the frames per second the page can draw.
window.dnmapBenchFrames = n => {
  const t0 = performance.now();
  for (let i = 0; i < n; ++i) drawFrame();
  return 1000 * n / (performance.now() - t0);
};
