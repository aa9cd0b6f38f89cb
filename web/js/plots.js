// Live time series (uPlot 1.6.32, vendored): ring buffers per plot (x = the vehicle's
// timestamp, Unix s; the axis reads seconds before the newest sample), redrawn at most every
// REDRAW_MS, never per message. Axes carry units and enough ticks; a flat series gets a
// minimum span so its axis still has ticks. Hovering shows every series' value in the legend.
// Zoom and pan work while live: drag to zoom into a span, wheel to zoom, shift+wheel to pan,
// double-click for the whole window; the view is kept relative to the newest sample, so it
// moves on with the data. The latency plot has link age on its own right-hand axis.
import uPlot from "uplot";

const WINDOW_S = 30;
const REDRAW_MS = 100;
const COLORS = ["#58a6ff", "#f0883e", "#3fb950", "#d2a8ff", "#f85149", "#e3b341"];
const MIN_VIEW_S = 0.5;

const fmt = (digits, unit) => (u, v) => (v === null || v === undefined ? "–" : `${v.toFixed(digits)}${unit ? ` ${unit}` : ""}`);

// y range with at least `span` (so a nearly flat series shows several ticks, not "1.29" alone)
const padded = (span) => (u, lo, hi) => {
  if (lo === null || hi === null) return [0, span];
  const mid = (lo + hi) / 2, half = Math.max(span / 2, ((hi - lo) / 2) * 1.1);
  return [mid - half, mid + half];
};

class Series {
  constructor(el, title, names, { yRange, yLabel, unit = "", digits = 2, minSpan = 0.5, width = 430, height = 150, right } = {}) {
    this.el = el;
    this.names = names;
    this.data = [[], ...names.map(() => [])];
    this.view = null; // null: the whole window; else [from, to] s before the newest sample
    this.latest = null;
    const stroke = () => getComputedStyle(document.documentElement).getPropertyValue("--dim").trim() || "#8894a3";
    const grid = () => getComputedStyle(document.documentElement).getPropertyValue("--grid").trim() || "#2a3038";
    const scales = { x: { time: false }, y: { range: yRange || padded(minSpan) } };
    if (right) scales[right.scale] = { range: padded(right.minSpan) };
    const axes = [
      { stroke, grid: { stroke: grid, width: 1 }, ticks: { stroke: grid }, space: 50, label: "s before newest", labelSize: 16, size: 34,
        values: (u, splits) => splits.map((v) => (this.latest === null ? "" : `${(v - this.latest).toFixed(Math.abs(v - this.latest) < 10 && this.spanNow() < 10 ? 1 : 0)}`)) },
      { stroke, grid: { stroke: grid, width: 1 }, ticks: { stroke: grid }, space: 18, label: yLabel, labelSize: 16, size: 50,
        values: (u, splits) => { el.dataset.yticks = String(splits.length); return splits.map((v) => String(Number(v.toPrecision(6)))); } },
    ];
    if (right) axes.push({ scale: right.scale, side: 1, stroke, grid: { show: false }, space: 22, label: right.label, labelSize: 16, size: 50 });
    this.plot = new uPlot(
      {
        title, width, height, scales, axes,
        series: [
          { label: "t", value: (u, v) => (v === null || this.latest === null ? "–" : `${(v - this.latest).toFixed(2)} s`) },
          ...names.map((n, i) => ({
            label: n, stroke: COLORS[i % COLORS.length], width: 1.5, spanGaps: true,
            value: fmt(digits, unit), ...(right && right.series.includes(n) ? { scale: right.scale, value: fmt(right.digits ?? digits, right.unit) } : {}),
          })),
        ],
        legend: { live: true },
        cursor: { drag: { x: true, y: false, setScale: false } },
        hooks: { setSelect: [(u) => this.selected(u)] },
      },
      this.data,
      el,
    );
    this.dirty = false;
    el.classList.add("plot");
    el.dataset.points = "0";
    el.dataset.view = "live";
    const over = this.plot.over;
    over.addEventListener("dblclick", () => this.setView(null));
    over.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const [from, to] = this.view || [WINDOW_S, 0];
      const span = from - to;
      if (ev.shiftKey) {
        const shift = Math.sign(ev.deltaY || ev.deltaX) * span * 0.2;
        const t = Math.max(0, Math.min(WINDOW_S - span, to + shift));
        this.setView([t + span, t]);
      } else {
        const f = ev.deltaY < 0 ? 0.8 : 1.25;
        const at = this.latest === null ? 0 : this.latest - this.plot.posToVal(ev.offsetX, "x"); // s before newest under the cursor
        const nFrom = Math.min(WINDOW_S, at + (from - at) * f), nTo = Math.max(0, at - (at - to) * f);
        this.setView(nFrom - nTo >= WINDOW_S - 1e-6 ? null : [nFrom, nTo]);
      }
    }, { passive: false });
  }

  spanNow() {
    return this.view ? this.view[0] - this.view[1] : WINDOW_S;
  }

  selected(u) {
    if (u.select.width < 3 || this.latest === null) return;
    const a = u.posToVal(u.select.left, "x"), b = u.posToVal(u.select.left + u.select.width, "x");
    u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    const from = this.latest - a, to = Math.max(0, this.latest - b);
    if (from - to >= MIN_VIEW_S) this.setView([from, to]);
  }

  setView(view) {
    this.view = view;
    this.el.dataset.view = view ? `${view[0].toFixed(2)},${view[1].toFixed(2)}` : "live";
    this.dirty = true;
  }

  push(t, values) {
    this.data[0].push(t);
    values.forEach((v, i) => this.data[i + 1].push(v ?? null));
    const cut = this.data[0].findIndex((x) => x >= t - WINDOW_S);
    if (cut > 0) for (const col of this.data) col.splice(0, cut);
    this.dirty = true;
  }

  redraw() {
    if (!this.dirty || this.data[0].length === 0) return;
    this.dirty = false;
    this.latest = this.data[0].at(-1);
    const [from, to] = this.view || [WINDOW_S, 0];
    this.plot.batch(() => {
      this.plot.setData(this.data, false);
      this.plot.setScale("x", { min: this.latest - from, max: this.latest - to });
    });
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
    this.flow = add("flow", "flow and quality", ["flow_x", "flow_y", "quality"], { yLabel: "rad/s · quality/255", minSpan: 0.5 });
    this.velocity = add("velocity", "velocity (array frame)", ["vx", "vy"], { yLabel: "m/s", unit: "m/s", minSpan: 0.5 });
    this.altitude = add("altitude", "altitude", ["altitude"], { yLabel: "m", unit: "m", minSpan: 1 });
    this.obstacles = add("obstacles", "obstacle probability", ["p_left", "p_center", "p_right"], { yRange: [0, 1], yLabel: "probability" });
    this.latency = add("latency", "stage latency and link age", ["dsp", "inference", "mavlink", "down total", "front total", "link age"],
      { yLabel: "stage ms", unit: "ms", minSpan: 2, right: { scale: "age", series: ["link age"], label: "link age ms", unit: "ms", digits: 0, minSpan: 20 } });
    this.all = [this.flow, this.velocity, this.altitude, this.obstacles, this.latency];
    this.paused = false;
    this.lastRedraw = 0;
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

  // fit the plots to their container (two columns where they fit, one on a phone)
  resize(width) {
    const cols = width >= 880 ? 2 : 1;
    const w = Math.max(240, Math.floor((width - 12 * (cols - 1)) / cols) - 2);
    for (const p of this.all) if (p.plot.width !== w) p.plot.setSize({ width: w, height: 150 });
  }

  tick(now) {
    if (this.paused || now - this.lastRedraw < REDRAW_MS) return;
    this.lastRedraw = now;
    for (const p of this.all) p.redraw();
  }
}
