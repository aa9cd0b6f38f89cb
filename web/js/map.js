// Top-down map (canvas, north up, east right, metres): the estimated pose and its trail
// (PX4's local position, from `pose` estimate), the simulator's true trail (`pose` truth),
// the current velocity command (`avoidance`, body frame turned by the heading), the three
// forward sectors coloured by their obstacle probability, the scene's obstacles (`scene`)
// and the agent's remembered obstacle points (`avoidance` memory: the surface returns of
// blocked sectors its avoidance keeps, NED). Follows the vehicle (until dragged), wheel or
// +/- to zoom. Redrawn at most once per animation frame.
import { SECTORS } from "./sectors.js";

const TRAIL_MAX = 3000; // points per trail
const TRAIL_STEP_M = 0.03; // a new trail point once the vehicle moved this far
const SECTOR_R_M = 1.5; // drawn radius of the sector wedges

const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim();

export function yawOf(q) {
  const [w, x, y, z] = q;
  return Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
}

export class MapView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.scale = 60; // px per m
    this.center = [0, 0]; // north, east (m) at the canvas centre
    this.follow = true;
    this.pose = null; // {n, e, d, yaw}
    this.trails = { estimate: [], truth: [] };
    this.points = [];
    this.obstacles = [];
    this.command = null; // {vx, vy, yaw_rate} body
    this.p = null; // sector probabilities
    this.dirty = true;
    this.poses = 0;
    canvas.dataset.poses = "0";
    this.bindInput();
  }

  bindInput() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("pointerdown", (ev) => { drag = [ev.clientX, ev.clientY]; c.setPointerCapture(ev.pointerId); });
    c.addEventListener("pointermove", (ev) => {
      if (!drag) return;
      const dx = ev.clientX - drag[0], dy = ev.clientY - drag[1];
      drag = [ev.clientX, ev.clientY];
      if (dx === 0 && dy === 0) return;
      this.setFollow(false);
      this.center = [this.center[0] + dy / this.scale, this.center[1] - dx / this.scale];
      this.dirty = true;
    });
    c.addEventListener("pointerup", () => { drag = null; });
    c.addEventListener("wheel", (ev) => { ev.preventDefault(); this.zoom(ev.deltaY < 0 ? 1.25 : 0.8); }, { passive: false });
  }

  setFollow(on) {
    this.follow = on;
    const box = document.getElementById("map-follow");
    if (box) box.checked = on;
    this.dirty = true;
  }

  zoom(f) {
    this.scale = Math.min(400, Math.max(5, this.scale * f));
    this.canvas.dataset.scale = String(this.scale);
    this.dirty = true;
  }

  clear() {
    this.trails = { estimate: [], truth: [] };
    this.points = [];
    this.dirty = true;
  }

  onPose(m) {
    const [n, e, d] = m.position;
    const trail = this.trails[m.source];
    const last = trail.at(-1);
    if (!last || Math.hypot(n - last[0], e - last[1]) >= TRAIL_STEP_M) {
      trail.push([n, e]);
      if (trail.length > TRAIL_MAX) trail.splice(0, trail.length - TRAIL_MAX);
    }
    if (m.source === "estimate") {
      this.pose = { n, e, d, yaw: yawOf(m.q_wxyz) };
      this.poses += 1;
      this.canvas.dataset.poses = String(this.poses);
      this.canvas.dataset.vehicle = `${n.toFixed(2)},${e.toFixed(2)}`;
    }
    this.dirty = true;
  }

  onScene(m) {
    this.obstacles = m.obstacles;
    this.dirty = true;
  }

  onAvoidance(m) {
    this.command = { vx: m.vx, vy: m.vy, yaw_rate: m.yaw_rate };
    if (m.memory) {
      this.points = m.memory;
      this.canvas.dataset.points = String(this.points.length);
    }
    this.dirty = true;
  }

  onObstacles(m) {
    this.p = { left: m.p_left, center: m.p_center, right: m.p_right };
    this.dirty = true;
  }

  draw() {
    const c = this.canvas;
    const w = Math.round(c.clientWidth * devicePixelRatio), h = Math.round(c.clientHeight * devicePixelRatio);
    if (w === 0 || h === 0) return;
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; this.dirty = true; }
    if (!this.dirty) return;
    this.dirty = false;
    if (this.follow && this.pose) this.center = [this.pose.n, this.pose.e];
    const ctx = this.ctx, dpr = devicePixelRatio, s = this.scale * dpr;
    const [cn, ce] = this.center;
    const X = (e) => w / 2 + (e - ce) * s, Y = (n) => h / 2 - (n - cn) * s;
    ctx.clearRect(0, 0, w, h);
    // grid: 1 m, or coarser when zoomed out
    const step = [0.5, 1, 2, 5, 10, 20].find((g) => g * s >= 40) || 50;
    ctx.strokeStyle = css("--grid");
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let e = Math.floor((ce - w / 2 / s) / step) * step; e <= ce + w / 2 / s; e += step) { ctx.moveTo(X(e), 0); ctx.lineTo(X(e), h); }
    for (let n = Math.floor((cn - h / 2 / s) / step) * step; n <= cn + h / 2 / s; n += step) { ctx.moveTo(0, Y(n)); ctx.lineTo(w, Y(n)); }
    ctx.stroke();
    ctx.fillStyle = css("--dim");
    ctx.font = `${11 * dpr}px system-ui, sans-serif`;
    ctx.fillText(`grid ${step} m · N ${cn.toFixed(1)} E ${ce.toFixed(1)}`, 6 * dpr, h - 6 * dpr);
    // scene obstacles (NED boxes / cylinders)
    ctx.fillStyle = "rgba(136,148,163,0.55)";
    for (const o of this.obstacles) {
      const [n, e] = o.center, [sn, se] = o.size;
      if (o.shape === "cylinder") {
        ctx.beginPath();
        ctx.arc(X(e), Y(n), (sn / 2) * s, 0, 2 * Math.PI);
        ctx.fill();
      } else ctx.fillRect(X(e - se / 2), Y(n + sn / 2), se * s, sn * s);
    }
    // trails
    for (const [src, color] of [["truth", "#f0883e"], ["estimate", "#58a6ff"]]) {
      const t = this.trails[src];
      if (t.length < 2) continue;
      ctx.strokeStyle = color;
      ctx.lineWidth = 2 * dpr;
      ctx.beginPath();
      t.forEach(([n, e], i) => (i ? ctx.lineTo(X(e), Y(n)) : ctx.moveTo(X(e), Y(n))));
      ctx.stroke();
    }
    // obstacle points
    ctx.fillStyle = "#f85149";
    for (const [n, e] of this.points) ctx.fillRect(X(e) - 2 * dpr, Y(n) - 2 * dpr, 4 * dpr, 4 * dpr);
    const p = this.pose;
    if (!p) return;
    const vx = X(p.e), vy = Y(p.n);
    // sectors: wedges ahead of the vehicle, azimuth positive to the right (clockwise from above)
    if (this.p) {
      for (const [name, [a, b]] of Object.entries(SECTORS)) {
        const q = this.p[name];
        ctx.fillStyle = `rgba(${Math.round(255 * Math.min(1, 2 * q))},${Math.round(255 * Math.min(1, 2 * (1 - q)))},40,0.28)`;
        ctx.beginPath();
        ctx.moveTo(vx, vy);
        // canvas angle of a heading h (from north, clockwise) is h - 90 deg
        ctx.arc(vx, vy, SECTOR_R_M * s, p.yaw + (a * Math.PI) / 180 - Math.PI / 2, p.yaw + (b * Math.PI) / 180 - Math.PI / 2);
        ctx.closePath();
        ctx.fill();
      }
    }
    // velocity command (body vx forward, vy right) turned into north/east
    if (this.command) {
      const { vx: bx, vy: by } = this.command;
      const dn = bx * Math.cos(p.yaw) - by * Math.sin(p.yaw), de = bx * Math.sin(p.yaw) + by * Math.cos(p.yaw);
      ctx.strokeStyle = "#3fb950";
      ctx.lineWidth = 3 * dpr;
      ctx.beginPath();
      ctx.moveTo(vx, vy);
      ctx.lineTo(X(p.e + de), Y(p.n + dn));
      ctx.stroke();
    }
    // the vehicle: a triangle pointing along its heading
    ctx.save();
    ctx.translate(vx, vy);
    ctx.rotate(p.yaw);
    ctx.fillStyle = css("--fg");
    ctx.beginPath();
    ctx.moveTo(0, -10 * dpr);
    ctx.lineTo(7 * dpr, 8 * dpr);
    ctx.lineTo(-7 * dpr, 8 * dpr);
    ctx.closePath();
    ctx.fill();
    ctx.restore();
  }
}
