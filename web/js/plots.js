// Live time series (uPlot 1.6.32, vendored): ring buffers per plot, x = the vehicle's
// timestamp (Unix s), redrawn at most every REDRAW_MS, never per message.
import uPlot from "uplot";

const WINDOW_S = 30;
const REDRAW_MS = 100;
const COLORS = ["#58a6ff", "#f0883e", "#3fb950", "#d2a8ff", "#f85149", "#e3b341"];

class Series {
  constructor(el, title, names, { yRange, width = 430, height = 120 } = {}) {
    this.el = el;
    this.names = names;
    this.data = [[], ...names.map(() => [])];
    const scales = { x: { time: true } };
    if (yRange) scales.y = { range: yRange };
    this.plot = new uPlot(
      {
        title, width, height, scales,
        series: [{}, ...names.map((n, i) => ({ label: n, stroke: COLORS[i % COLORS.length], width: 1.5, spanGaps: true }))],
        axes: [{ stroke: "#8894a3", grid: { stroke: "#2a3038" } }, { stroke: "#8894a3", grid: { stroke: "#2a3038" } }],
        legend: { live: false },
      },
      this.data,
      el,
    );
    this.dirty = false;
    el.classList.add("plot");
    el.dataset.points = "0";
  }

  push(t, values) {
    this.data[0].push(t);
    values.forEach((v, i) => this.data[i + 1].push(v ?? null));
    const cut = this.data[0].findIndex((x) => x >= t - WINDOW_S);
    if (cut > 0) for (const col of this.data) col.splice(0, cut);
    this.dirty = true;
  }

  redraw() {
    if (!this.dirty) return;
    this.dirty = false;
    this.plot.setData(this.data);
    this.el.dataset.points = String(this.data[0].length);
  }
}

export class Plots {
  constructor(container) {
    const add = (id, title, names, opts) => {
      const div = document.createElement("div");
      div.id = `plot-${id}`;
      container.append(div);
      return new Series(div, title, names, opts);
    };
    this.flow = add("flow", "flow (rad/s) and quality/255", ["flow_x", "flow_y", "quality"]);
    this.velocity = add("velocity", "velocity (m/s, array frame)", ["vx", "vy"]);
    this.altitude = add("altitude", "altitude (m)", ["altitude"]);
    this.obstacles = add("obstacles", "obstacle probability", ["p_left", "p_center", "p_right"], { yRange: [0, 1] });
    this.latency = add("latency", "latency (ms)", ["dsp", "inference", "mavlink", "down total", "front total", "link age"]);
    this.all = [this.flow, this.velocity, this.altitude, this.obstacles, this.latency];
    this.paused = false;
    this.lastRedraw = 0;
    this.downTimings = null;
  }

  onFlow(m) {
    this.flow.push(m.t, [m.flow_x, m.flow_y, m.quality / 255]);
    this.velocity.push(m.t, [m.vx, m.vy]);
    this.altitude.push(m.t, [m.altitude]);
    this.latency.push(m.t, [null, null, null, null, null, Math.max(0, Date.now() / 1000 - m.t) * 1000]);
  }

  onObstacles(m) {
    this.obstacles.push(m.t, [m.p_left, m.p_center, m.p_right]);
  }

  onTimings(m) {
    const s = m.stages_ms;
    if (m.pipeline === "down") this.latency.push(m.t, [s.dsp, s.inference, s.mavlink, s.total, null, null]);
    else this.latency.push(m.t, [null, null, null, null, s.total, null]);
  }

  tick(now) {
    if (this.paused || now - this.lastRedraw < REDRAW_MS) return;
    this.lastRedraw = now;
    for (const p of this.all) p.redraw();
  }
}
