// Live plots beside the 3D view: plain 2D canvas, a sliding time window over the series rows.
// Rows follow the scene's series_columns: t, body pose, body reference, each leg's largest |thrust|,
// each leg's stance weight (or wheel contact in a replayed CSV).

const LEG_COLOURS = ['#e6194b', '#3cb44b', '#ffe119', '#4363d8', '#f58231', '#42d4f4', '#f032e6', '#bfef45'];
const DEG = 180 / Math.PI;

export class Plots {
  constructor(scene, columns, windowS = 10) {
    this.scene = scene;
    this.col = Object.fromEntries(columns.map((c, k) => [c, k]));
    this.nLegs = scene.n_legs;
    this.rows = [];
    this.maxRows = 20000;
    this.windowS = windowS;
    this.cursor = null;          // replay: the time shown
    this.canvases = ['p_att', 'p_z', 'p_thrust', 'p_gait'].map((id) => document.getElementById(id));
    this.dirty = true;
  }

  setRows(rows) { this.rows = rows.slice(-this.maxRows); this.dirty = true; }

  addRows(rows) {
    for (const r of rows) this.rows.push(r);
    if (this.rows.length > this.maxRows) this.rows.splice(0, this.rows.length - this.maxRows);
    this.dirty = true;
  }

  setCursor(t) { this.cursor = t; this.dirty = true; }

  window() {
    if (!this.rows.length) return [0, this.windowS];
    if (this.cursor !== null) {
      const t0 = Math.max(this.rows[0][0], this.cursor - 0.8 * this.windowS);
      return [t0, t0 + this.windowS];
    }
    const tEnd = this.rows[this.rows.length - 1][0];
    const t0 = Math.max(this.rows[0][0], tEnd - this.windowS);
    return [t0, t0 + this.windowS];
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    const [t0, t1] = this.window();
    const rows = this.rows.filter((r) => r[0] >= t0 && r[0] <= t1);
    const c = this.col;
    this.line(this.canvases[0], rows, t0, t1, [
      { k: c.roll, s: DEG, colour: '#ff6b6b' }, { k: c.roll_ref, s: DEG, colour: '#ff6b6b', dash: true },
      { k: c.pitch, s: DEG, colour: '#4dabf7' }, { k: c.pitch_ref, s: DEG, colour: '#4dabf7', dash: true },
    ], null, 0.5);
    this.line(this.canvases[1], rows, t0, t1, [
      { k: c.z, s: 1, colour: '#94d82d' }, { k: c.z_ref, s: 1, colour: '#dddddd', dash: true },
    ], null, 0.005);
    const thrust = [];
    for (let i = 0; i < this.nLegs; i++) thrust.push({ k: c[`thrust_max_${i}`], s: 1, colour: LEG_COLOURS[i % 8] });
    this.line(this.canvases[2], rows, t0, t1, thrust, this.scene.thrust_limit_n, 10, 0);
    this.gait(this.canvases[3], rows, t0, t1);
  }

  prepare(canvas) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    }
    const g = canvas.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    g.font = '10px sans-serif';
    return { g, w, h, left: 46, right: w - 6, top: 6, bottom: h - 16 };
  }

  timeAxis(p, t0, t1) {
    const { g, left, right, bottom } = p;
    g.fillStyle = '#889';
    g.textAlign = 'center';
    const step = niceStep((t1 - t0) / 5);
    for (let t = Math.ceil(t0 / step) * step; t <= t1; t += step) {
      const x = left + (t - t0) / (t1 - t0) * (right - left);
      g.fillText(`${+t.toFixed(3)}`, x, bottom + 12);
    }
    if (this.cursor !== null && this.cursor >= t0 && this.cursor <= t1) {
      const x = left + (this.cursor - t0) / (t1 - t0) * (right - left);
      g.strokeStyle = '#fff'; g.setLineDash([]); g.lineWidth = 1;
      g.beginPath(); g.moveTo(x, p.top); g.lineTo(x, bottom); g.stroke();
    }
  }

  line(canvas, rows, t0, t1, traces, limit, minSpan, floor = null) {
    const p = this.prepare(canvas);
    const { g, left, right, top, bottom } = p;
    let lo = Infinity, hi = -Infinity;
    for (const r of rows) for (const tr of traces) {
      const v = r[tr.k];
      if (v !== null && v !== undefined) { lo = Math.min(lo, v * tr.s); hi = Math.max(hi, v * tr.s); }
    }
    if (limit !== null) hi = Math.max(hi, limit * 1.05);
    if (floor !== null) lo = Math.min(lo, floor);
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < minSpan) { const m = 0.5 * (hi + lo); lo = m - minSpan / 2; hi = m + minSpan / 2; }
    const pad = 0.05 * (hi - lo); lo -= floor !== null && lo >= floor ? 0 : pad; hi += pad;
    const X = (t) => left + (t - t0) / (t1 - t0) * (right - left);
    const Y = (v) => bottom - (v - lo) / (hi - lo) * (bottom - top);
    g.strokeStyle = '#333a42'; g.lineWidth = 1; g.fillStyle = '#889'; g.textAlign = 'right';
    const step = niceStep((hi - lo) / 4);
    for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
      g.beginPath(); g.moveTo(left, Y(v)); g.lineTo(right, Y(v)); g.stroke();
      g.fillText(`${+v.toPrecision(4)}`, left - 3, Y(v) + 3);
    }
    if (limit !== null) {
      g.strokeStyle = '#ff2020'; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(left, Y(limit)); g.lineTo(right, Y(limit)); g.stroke();
    }
    for (const tr of traces) {
      g.strokeStyle = tr.colour; g.lineWidth = 1.3; g.setLineDash(tr.dash ? [4, 3] : []);
      g.beginPath();
      let pen = false;
      for (const r of rows) {
        const v = r[tr.k];
        if (v === null || v === undefined) { pen = false; continue; }
        if (pen) g.lineTo(X(r[0]), Y(v * tr.s)); else g.moveTo(X(r[0]), Y(v * tr.s));
        pen = true;
      }
      g.stroke();
    }
    g.setLineDash([]);
    this.timeAxis(p, t0, t1);
  }

  gait(canvas, rows, t0, t1) {
    const p = this.prepare(canvas);
    const { g, left, right, top, bottom } = p;
    const n = this.nLegs, h = (bottom - top) / n;
    const X = (t) => left + (t - t0) / (t1 - t0) * (right - left);
    g.textAlign = 'right';
    for (let i = 0; i < n; i++) {
      const k = this.col[`stance_${i}`], y = top + i * h;
      g.fillStyle = '#889'; g.fillText(`leg ${i}`, left - 3, y + h / 2 + 3);
      g.fillStyle = '#2b3138'; g.fillRect(left, y + 1, right - left, h - 2);
      g.fillStyle = LEG_COLOURS[i % 8];
      for (let j = 0; j + 1 < rows.length; j++) {
        const w = rows[j][k];
        if (w === null || w <= 0) continue;
        g.globalAlpha = Math.min(1, w);
        g.fillRect(X(rows[j][0]), y + 1, Math.max(1, X(rows[j + 1][0]) - X(rows[j][0]) + 0.5), h - 2);
      }
      g.globalAlpha = 1;
    }
    this.timeAxis(p, t0, t1);
  }
}

function niceStep(raw) {
  if (!(raw > 0)) return 1;
  const e = Math.pow(10, Math.floor(Math.log10(raw)));
  const f = raw / e;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * e;
}
