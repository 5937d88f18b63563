// The BIT-NAZA view: the robot in three.js (z up, metres) from the server's frames, live or replayed.
// Frames and the scene are described in naza/view/scene.py; this file only draws them.
import * as THREE from 'three';
import { OrbitControls } from '/static/OrbitControls.js';
import { Plots } from '/static/plots.js';

const Y_AXIS = new THREE.Vector3(0, 1, 0);
const api = {
  ready: false, mode: null, shown: null, frames: 0, ended: null, error: null,
};
window.nazaView = api;

function rotMatrix(r) {
  return new THREE.Matrix4().set(r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0, 0, 0, 0, 1);
}

class RobotView {
  constructor(canvas, scene) {
    this.sceneDesc = scene;
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xb8c6d1);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.05, 200);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(-3.2, -3.6, 2.4);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0, 0, 0.6);
    this.controls.update();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x445544, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(-3, -2, 6);
    this.scene.add(sun);
    this.buildTerrain(scene.terrain);
    this.buildRobot(scene);
    this.buildPaths();
    this.follow = null;
    this.resize();
    window.addEventListener('resize', () => this.resize());
  }

  resize() {
    const w = this.canvas.clientWidth || 800, h = this.canvas.clientHeight || 600;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  buildTerrain(t) {
    const groundMat = new THREE.MeshLambertMaterial({ color: 0x9aa58f });
    const ground = new THREE.Mesh(new THREE.PlaneGeometry(60, 60), groundMat);
    this.scene.add(ground);
    const grid = new THREE.GridHelper(60, 120, 0x3a4233, 0x55604b);
    grid.rotation.x = Math.PI / 2;
    grid.position.z = 0.002;
    this.scene.add(grid);
    const rough = new THREE.MeshLambertMaterial({ color: 0x8c7f6e });
    if (t.kind === 'steps') {
      for (const s of t.steps) {
        const box = new THREE.Mesh(new THREE.BoxGeometry(s.size_m[0], s.size_m[1], s.height_m), rough);
        box.position.set(s.centre_m[0], s.centre_m[1], s.height_m / 2);
        box.rotation.z = s.yaw_rad;
        this.scene.add(box);
      }
    } else if (t.kind === 'heightfield') {
      const rows = t.heights_m.length, cols = t.heights_m[0].length, c = t.cell_size_m;
      const geo = new THREE.PlaneGeometry((cols - 1) * c, (rows - 1) * c, cols - 1, rows - 1);
      const pos = geo.attributes.position;
      for (let iy = 0; iy < rows; iy++) {
        for (let ix = 0; ix < cols; ix++) pos.setZ(iy * cols + ix, t.heights_m[rows - 1 - iy][ix] + 0.001);
      }
      geo.computeVertexNormals();
      const mesh = new THREE.Mesh(geo, rough);
      mesh.position.set(t.origin_m[0], t.origin_m[1], 0);
      this.scene.add(mesh);
    }
  }

  buildRobot(s) {
    this.robot = new THREE.Group();
    this.scene.add(this.robot);
    const [sx, sy, sz] = s.body_size_m;
    this.body = new THREE.Group();
    this.body.matrixAutoUpdate = false;
    const bodyMesh = new THREE.Mesh(new THREE.BoxGeometry(sx, sy, sz),
      new THREE.MeshLambertMaterial({ color: 0x3b6ea5 }));
    this.body.add(bodyMesh);
    if (s.payload_side_m > 0) {
      const a = s.payload_side_m;
      const payload = new THREE.Mesh(new THREE.BoxGeometry(a, a, a), new THREE.MeshLambertMaterial({ color: 0xc08a3e }));
      payload.position.set(0, 0, sz / 2 + s.payload_height_m);
      this.body.add(payload);
    }
    const plateMat = new THREE.MeshLambertMaterial({ color: 0x50555c });
    for (const hip of s.hips_m) {
      const plate = new THREE.Mesh(new THREE.CylinderGeometry(s.base_radius_m, s.base_radius_m, 0.02, 32), plateMat);
      plate.rotation.x = Math.PI / 2;
      plate.position.set(hip[0], hip[1], hip[2]);
      this.body.add(plate);
    }
    this.robot.add(this.body);
    const a = s.actuator;
    const cylGeo = new THREE.CylinderGeometry(a.cylinder_radius_m, a.cylinder_radius_m, a.cylinder_length_m, 12);
    const pisGeo = new THREE.CylinderGeometry(a.piston_radius_m, a.piston_radius_m, a.piston_length_m, 8);
    const pisMat = new THREE.MeshLambertMaterial({ color: 0xd9dde2 });
    const footMat = new THREE.MeshLambertMaterial({ color: 0x50555c });
    const wheelGeo = new THREE.CylinderGeometry(s.wheel_radius_m, s.wheel_radius_m, s.wheel_width_m, 28);
    const refGeo = new THREE.SphereGeometry(0.03, 12, 8);
    const refMat = new THREE.MeshBasicMaterial({ color: 0xff3b6b });
    this.legs = [];
    for (let i = 0; i < s.n_legs; i++) {
      const leg = { cyl: [], pis: [] };
      for (let j = 0; j < s.n_actuators; j++) {
        const c = new THREE.Mesh(cylGeo, new THREE.MeshLambertMaterial({ color: 0x888c91 }));
        const p = new THREE.Mesh(pisGeo, pisMat);
        this.robot.add(c); this.robot.add(p);
        leg.cyl.push(c); leg.pis.push(p);
      }
      leg.foot = new THREE.Group();
      leg.foot.matrixAutoUpdate = false;
      const plat = new THREE.Mesh(new THREE.CylinderGeometry(s.platform_radius_m, s.platform_radius_m, 0.02, 28), footMat);
      plat.rotation.x = Math.PI / 2;
      leg.foot.add(plat);
      leg.wheel = new THREE.Mesh(wheelGeo, new THREE.MeshLambertMaterial({ color: 0x222222 }));
      leg.wheel.position.set(0, 0, -s.wheel_axle_m);    // axle along the platform's y axis
      leg.foot.add(leg.wheel);
      this.robot.add(leg.foot);
      leg.ref = new THREE.Mesh(refGeo, refMat);
      this.scene.add(leg.ref);
      this.legs.push(leg);
    }
  }

  buildPaths() {
    const mk = (colour) => {
      const geo = new THREE.BufferGeometry();
      geo.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * 20000), 3));
      geo.setDrawRange(0, 0);
      const line = new THREE.Line(geo, new THREE.LineBasicMaterial({ color: colour }));
      line.frustumCulled = false;
      this.scene.add(line);
      return line;
    };
    this.path = mk(0xffb000);
    this.plan = mk(0x99aabb);
  }

  setPaths(rows, col) {
    // the body path and its plan just above the ground's highest point, from series rows (at most
    // 20000 points: every k-th)
    const t = this.sceneDesc.terrain;
    const top = t.kind === 'heightfield' ? Math.max(...t.heights_m.map((r) => Math.max(...r)))
      : t.kind === 'steps' ? Math.max(...t.steps.map((s) => s.height_m)) : 0;
    const k = Math.max(1, Math.ceil(rows.length / 20000));
    for (const [line, cx, cy] of [[this.path, col.x, col.y], [this.plan, col.x_ref, col.y_ref]]) {
      const a = line.geometry.attributes.position;
      let n = 0;
      for (let r = 0; r < rows.length; r += k) {
        const x = rows[r][cx], y = rows[r][cy];
        if (x === null || y === null) continue;
        a.setXYZ(n++, x, y, top + 0.01);
      }
      a.needsUpdate = true;
      line.geometry.setDrawRange(0, n);
    }
  }

  show(f) {
    const s = this.sceneDesc;
    const body = new THREE.Matrix4().copy(rotMatrix(f.body_rot)).setPosition(f.body[0], f.body[1], f.body[2]);
    this.body.matrix.copy(body);
    this.body.matrixWorldNeedsUpdate = true;
    const dir = new THREE.Vector3();
    const lim = s.thrust_limit_n;
    for (let i = 0; i < this.legs.length; i++) {
      const leg = this.legs[i], L = f.legs[i];
      for (let j = 0; j < leg.cyl.length; j++) {
        const a = new THREE.Vector3(...L.base[j]), b = new THREE.Vector3(...L.plat[j]);
        dir.subVectors(b, a).normalize();
        const q = new THREE.Quaternion().setFromUnitVectors(Y_AXIS, dir);
        leg.cyl[j].quaternion.copy(q);
        leg.cyl[j].position.copy(a).addScaledVector(dir, s.actuator.cylinder_length_m / 2);
        leg.pis[j].quaternion.copy(q);
        leg.pis[j].position.copy(b).addScaledVector(dir, -s.actuator.piston_length_m / 2);
        const u = Math.min(1, Math.abs(L.thrust[j]) / lim);
        leg.cyl[j].material.color.setRGB(0.53 + 0.47 * u, 0.55 * (1 - u) + 0.1, 0.57 * (1 - u) + 0.1);
      }
      leg.foot.matrix.copy(rotMatrix(L.foot_rot)).setPosition(L.foot[0], L.foot[1], L.foot[2]);
      leg.foot.matrixWorldNeedsUpdate = true;
      leg.ref.visible = L.ref !== null;
      if (L.ref !== null) leg.ref.position.set(...L.ref);
    }
    const p = new THREE.Vector3(f.body[0], f.body[1], f.body[2]);
    if (this.follow === null) {                       // first frame: look at the robot from front left, above
      this.follow = p.clone();
      this.controls.target.set(p.x, p.y, 0.55 * p.z);
      this.camera.position.set(p.x - 3.7, p.y - 4.1, 0.55 * p.z + 2.2);
    }
    const d = p.clone().sub(this.follow);           // keep the user's view, move it with the body
    this.camera.position.add(d);
    this.controls.target.add(d);
    this.follow.copy(p);
    this.controls.update();
  }

  render() { this.renderer.render(this.scene, this.camera); }

  drawn() {
    // the pose as drawn: read back from the scene graph (what the tests compare with the record)
    this.scene.updateMatrixWorld(true);
    const e = this.body.matrixWorld.elements;      // column-major
    const s = this.sceneDesc;
    const legs = this.legs.map((leg) => {
      const plat = leg.pis.map((m) => {
        const d = Y_AXIS.clone().applyQuaternion(m.quaternion);
        return m.position.clone().addScaledVector(d, s.actuator.piston_length_m / 2).toArray();
      });
      const base = leg.cyl.map((m) => {
        const d = Y_AXIS.clone().applyQuaternion(m.quaternion);
        return m.position.clone().addScaledVector(d, -s.actuator.cylinder_length_m / 2).toArray();
      });
      return { plat, base, wheel: leg.wheel.getWorldPosition(new THREE.Vector3()).toArray() };
    });
    return { body: [e[12], e[13], e[14]], body_rot: [e[0], e[4], e[8], e[1], e[5], e[9], e[2], e[6], e[10]], legs };
  }

  project(points) {
    // world points -> CSS pixels of the canvas
    const r = this.canvas.getBoundingClientRect();
    return points.map((p) => {
      const v = new THREE.Vector3(...p).project(this.camera);
      return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
    });
  }
}

function statusText(scene, f, extra) {
  if (!f) return `${scene.mode}: waiting for the first frame`;
  const deg = (v) => (v * 180 / Math.PI).toFixed(2);
  return `${scene.mode}${extra}  t = ${f.t.toFixed(3)} s  ${f.mode}\n` +
    `body z ${f.body[2].toFixed(3)} m  roll ${deg(f.body[3])}  pitch ${deg(f.body[4])} deg`;
}

async function getJSON(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: ${r.status} ${await r.text()}`);
  return r.json();
}

async function main() {
  const scene = await getJSON('/api/scene');
  const series = await getJSON('/api/series');
  api.mode = scene.mode;
  document.getElementById('title').textContent = `BIT-NAZA ${scene.name ? '- ' + scene.name : ''} (${scene.mode})`;
  if (scene.stance_source === 'contact') {
    document.getElementById('gait_title').textContent = 'gait phase: wheel contact (filled) per leg';
  }
  const view = new RobotView(document.getElementById('view3d'), scene);
  const plots = new Plots(scene, series.columns);
  const col = plots.col;
  plots.setRows(series.rows);
  const status = document.getElementById('status');
  let current = null;
  const show = (f, extra = '') => {
    current = f;
    view.show(f);
    api.shown = { i: f.i ?? null, seq: f.seq ?? null, t: f.t, mode: f.mode };
    api.frames += 1;
    status.textContent = statusText(scene, f, extra);
  };
  api.drawn = () => view.drawn();
  api.project = (pts) => view.project(pts);
  api.setRobotVisible = (v) => { view.robot.visible = v; for (const l of view.legs) l.ref.visible = v; view.render(); };
  api.camera = () => ({ position: view.camera.position.toArray(), target: view.controls.target.toArray() });

  if (scene.mode === 'live') {
    document.body.classList.add('live');
    view.setPaths(plots.rows, col);
    const es = new EventSource(`/api/stream?after=${series.seq}`);   // the rows since the history too
    es.addEventListener('frame', (ev) => {
      const msg = JSON.parse(ev.data);
      plots.addRows(msg.rows);
      view.setPaths(plots.rows, col);
      show(msg.frame);
    });
    es.addEventListener('end', (ev) => {
      api.ended = JSON.parse(ev.data);
      es.close();
      status.textContent = statusText(scene, current, `  (run ${api.ended})`);
    });
    es.onerror = () => {
      if (api.ended === null) { api.ended = 'disconnected'; es.close(); status.textContent = statusText(scene, current, '  (disconnected)'); }
    };
  } else {
    view.setPaths(plots.rows, col);
    const times = scene.times_s;
    const bar = document.getElementById('bar');
    const scrub = document.getElementById('scrub');
    const play = document.getElementById('play');
    const label = document.getElementById('tlabel');
    const speed = document.getElementById('speed');
    bar.hidden = false;
    view.resize();
    scrub.max = String(times.length - 1);
    let playing = false, simT = times[0], wanted = 0, inFlight = false, lastWall = null;
    const indexAt = (t) => {            // last sample at or before t
      let lo = 0, hi = times.length - 1;
      if (t <= times[0]) return 0;
      while (lo < hi) { const m = (lo + hi + 1) >> 1; if (times[m] <= t) lo = m; else hi = m - 1; }
      return lo;
    };
    const request = async () => {
      if (inFlight || (current && current.i === wanted)) return;
      inFlight = true;
      const i = wanted;
      try { show(await getJSON(`/api/frame?i=${i}`), playing ? '  playing' : '  paused'); } finally { inFlight = false; }
      if (current && current.i !== wanted) request();
    };
    const seekIndex = (i) => {
      wanted = Math.max(0, Math.min(times.length - 1, i));
      simT = times[wanted];
      scrub.value = String(wanted);
      label.textContent = `${simT.toFixed(3)} s`;
      plots.setCursor(simT);
      request();
    };
    scrub.addEventListener('input', () => { playing = false; play.textContent = 'play'; seekIndex(Number(scrub.value)); });
    play.addEventListener('click', () => {
      playing = !playing;
      play.textContent = playing ? 'pause' : 'play';
      if (playing && wanted >= times.length - 1) seekIndex(0);
      lastWall = null;
    });
    window.addEventListener('keydown', (ev) => {   // space: play / pause; arrows: one sample (shift: 100)
      if (ev.target instanceof HTMLSelectElement) return;
      if (ev.key === ' ') { ev.preventDefault(); play.click(); }
      const step = ev.shiftKey ? 100 : 1;
      if (ev.key === 'ArrowRight' || ev.key === 'ArrowLeft') {
        ev.preventDefault();
        playing = false; play.textContent = 'play';
        seekIndex(wanted + (ev.key === 'ArrowRight' ? step : -step));
      }
    });
    api.seek = (t) => seekIndex(indexAt(t));
    api.play = () => { if (!playing) play.click(); };
    api.pause = () => { if (playing) play.click(); };
    api.times = () => times.length;
    api.tick = (wallDt) => {
      if (!playing) return;
      simT += wallDt * Number(speed.value);
      if (simT >= times[times.length - 1]) { simT = times[times.length - 1]; playing = false; play.textContent = 'play'; }
      const i = indexAt(simT);
      if (i !== wanted) { wanted = i; scrub.value = String(i); label.textContent = `${simT.toFixed(3)} s`; plots.setCursor(simT); request(); }
    };
    seekIndex(0);
    const loop = (now) => {
      if (lastWall !== null) api.tick((now - lastWall) / 1000);
      lastWall = now;
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }
  const draw = () => { plots.draw(); view.render(); requestAnimationFrame(draw); };
  requestAnimationFrame(draw);
  api.ready = true;
}

main().catch((e) => { api.error = String(e); document.getElementById('status').textContent = `error: ${e}`; console.error(e); });
