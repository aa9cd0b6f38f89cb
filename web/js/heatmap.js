// Heatmaps on canvases: uint8 pixels through a viridis LUT (packed RGBA), one ImageData per
// size, CSS scales the small canvas. Tick labels on both axes (rows left, columns below) and
// a colour bar with the value range under each map. The forward view gets its three sectors
// (sectors.js, generated from onboard_agent/sectors.py) and their obstacle probabilities.
import { SECTOR_EDGE_DEG, SECTOR_LIMIT_DEG, SECTORS } from "./sectors.js";

const ANCHORS = [[68,1,84],[72,24,106],[71,45,123],[66,64,134],[59,82,139],[51,99,141],[44,114,142],
  [38,130,142],[33,145,140],[31,160,136],[40,174,128],[63,188,115],[94,201,98],[132,212,75],
  [173,220,48],[216,226,25],[253,231,37]];
export const LUT = new Uint32Array(256);
for (let i = 0; i < 256; i++) {
  const x = (i / 255) * (ANCHORS.length - 1), k = Math.min(ANCHORS.length - 2, Math.floor(x)), f = x - k;
  const c = ANCHORS[k].map((v, j) => Math.round(v + (ANCHORS[k + 1][j] - v) * f));
  LUT[i] = (255 << 24) | (c[2] << 16) | (c[1] << 8) | c[0];
}

export class HeatmapView {
  constructor(canvas, { flipRows = false } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.flipRows = flipRows;
    this.image = null;
    this.pending = null;
    canvas.dataset.frames = "0";
  }

  update(hm) {
    this.pending = hm; // drawn at the next animation frame: newest wins
  }

  // "rows lo..hi unit, cols lo..hi deg" under the canvas, tick labels on both axes and the
  // colour bar's value range, when they change
  axes(hm, rowUnit, valueUnit = "") {
    const f = (v) => Number(v.toFixed(2));
    const text = `rows ${f(hm.rowRange[0])}..${f(hm.rowRange[1])} ${rowUnit}, cols ${f(hm.colRange[0])}..${f(hm.colRange[1])} deg`;
    const fig = this.canvas.closest("figure");
    const cap = fig.querySelector(".axes");
    if (cap && cap.textContent !== text) {
      cap.textContent = text;
      this.ticks(fig, hm);
    }
    if (!this.bar) this.bar = colourBar(fig);
    const [lo, hi] = hm.valueRange;
    const range = `${Number(lo.toPrecision(3))}`, top = `${Number(hi.toPrecision(3))}${valueUnit ? ` ${valueUnit}` : ""}`;
    if (this.bar.lo.textContent !== range) this.bar.lo.textContent = range;
    if (this.bar.hi.textContent !== top) this.bar.hi.textContent = top;
  }

  ticks(fig, hm) {
    const wrap = fig.querySelector(".hm-wrap");
    for (const old of wrap.querySelectorAll(".ticks-x, .ticks-y")) old.remove();
    const label = (v) => String(Number(v.toFixed(Math.abs(v) < 10 ? 1 : 0)));
    const xs = Object.assign(document.createElement("div"), { className: "ticks-x" });
    const ys = Object.assign(document.createElement("div"), { className: "ticks-y" });
    for (let k = 0; k <= 4; k++) {
      const f = k / 4;
      const x = document.createElement("span");
      x.textContent = `${label(hm.colRange[0] + f * (hm.colRange[1] - hm.colRange[0]))}${k === 4 ? "°" : ""}`;
      x.style.left = `${100 * f}%`;
      const y = document.createElement("span");
      // row 0 is drawn at the top, or at the bottom for a flipped (range) view
      const row = this.flipRows ? 1 - f : f;
      y.textContent = label(hm.rowRange[0] + row * (hm.rowRange[1] - hm.rowRange[0]));
      y.style.top = `${100 * f}%`;
      xs.append(x);
      ys.append(y);
    }
    wrap.append(xs, ys);
  }

  draw() {
    const hm = this.pending;
    if (!hm) return;
    this.pending = null;
    if (!this.image || this.image.width !== hm.cols || this.image.height !== hm.rows) {
      this.canvas.width = hm.cols;
      this.canvas.height = hm.rows;
      this.image = this.ctx.createImageData(hm.cols, hm.rows);
    }
    const px = new Uint32Array(this.image.data.buffer), src = hm.pixels, cols = hm.cols;
    for (let r = 0; r < hm.rows; r++) {
      const out = (this.flipRows ? hm.rows - 1 - r : r) * cols, inp = r * cols;
      for (let c = 0; c < cols; c++) px[out + c] = LUT[src[inp + c]];
    }
    this.ctx.putImageData(this.image, 0, 0);
    this.canvas.dataset.frames = String(Number(this.canvas.dataset.frames) + 1);
    this.canvas.dataset.frame = String(hm.frame);
  }
}

// the LUT as a horizontal bar with the value range at its ends
function colourBar(fig) {
  const box = Object.assign(document.createElement("div"), { className: "cbar" });
  const canvas = document.createElement("canvas");
  canvas.width = 256;
  canvas.height = 1;
  const ctx = canvas.getContext("2d"), img = ctx.createImageData(256, 1);
  new Uint32Array(img.data.buffer).set(LUT);
  ctx.putImageData(img, 0, 0);
  const lo = document.createElement("span"), hi = document.createElement("span");
  box.append(lo, canvas, hi);
  fig.querySelector("figcaption").before(box);
  return { lo, hi };
}

export class SectorOverlay {
  constructor(el) {
    this.el = el;
    this.labels = {};
    this.range = null;
  }

  layout(colRange) {
    const [lo, hi] = colRange;
    if (this.range && this.range[0] === lo && this.range[1] === hi) return;
    this.range = [lo, hi];
    const pct = (deg) => `${(100 * (deg - lo)) / (hi - lo)}%`;
    this.el.replaceChildren();
    for (const deg of [-SECTOR_EDGE_DEG, SECTOR_EDGE_DEG]) {
      const line = document.createElement("div");
      line.className = "edge";
      line.style.left = pct(deg);
      this.el.append(line);
    }
    for (const [name, [a, b]] of Object.entries(SECTORS)) {
      const label = document.createElement("div");
      label.className = "sector";
      label.id = `sector-${name}`;
      label.style.left = pct((a + b) / 2);
      label.textContent = `${name} –`;
      this.labels[name] = label;
      this.el.append(label);
    }
  }

  update(msg) {
    if (!this.range) this.layout([-SECTOR_LIMIT_DEG, SECTOR_LIMIT_DEG]);
    for (const name of Object.keys(SECTORS)) {
      const p = msg[`p_${name}`];
      const label = this.labels[name];
      label.textContent = `${name} ${p.toFixed(2)}`;
      label.dataset.p = String(p);
      label.style.background = `rgb(${Math.round(255 * Math.min(1, 2 * p))},${Math.round(255 * Math.min(1, 2 * (1 - p)))},40)`;
    }
  }
}
