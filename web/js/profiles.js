// Profile switcher (shipped 15/30/40/50 Hz + custom) with derived quantities and problems
// inline, the adaptive selection control (auto on / off / pin the selected profile, with the
// vehicle's current mode and reason), and the chirp/preprocessing tuner: edits are validated
// by the station as you type (every limit the agent checks: board limits, T_int, model
// input), each problem highlights the field it names (by path, or by the TI cfg parameter the
// field sets: radar_fields.js, generated), and Save / Apply stay disabled while the form is
// invalid.
import { api, showResult } from "./api.js";
import { RADAR_CFG_NAMES } from "./radar_fields.js";

const DERIVED = [
  ["profile", "frame_period_ms", "frame period (ms)"], ["profile", "realised_integration_ms", "T_int realised (ms)"],
  ["profile", "fifo_v_res_m_s", "FIFO v resolution (m/s)"], ["down", "v_max_m_s", "down v_max (m/s)"],
  ["down", "range_resolution_m", "down range res (m)"], ["down", "max_range_m", "down max range (m)"],
  ["down", "loops_per_frame", "down loops / frame"], ["down", "duty_cycle", "down duty cycle"],
  ["down", "data_rate_mbps", "down data rate (Mb/s)"], ["front", "range_resolution_m", "front range res (m)"],
  ["front", "max_range_m", "front max range (m)"], ["front", "data_rate_mbps", "front data rate (Mb/s)"],
];
const FIELDS = [
  ["update_rate_hz", "update rate (Hz)"], ["model", "model", ["resnet18", "mini", "micro", "nano"]],
  ["flow.integration_time_ms", "T_int (ms)"], ["flow.theta_res_deg", "θ res (deg)"],
  ["flow.theta_max_deg", "θ max (deg)"], ["flow.range_subsample", "K"],
  ["flow.heatmap_rows", "M (doppler rows)"], ["flow.heatmap_cols", "N (angle cols)"],
  ["down.idle_us", "down idle (µs)"], ["down.ramp_end_us", "down ramp end (µs)"],
  ["down.slope_mhz_us", "down slope (MHz/µs)"], ["down.samples", "down samples"],
  ["down.sample_rate_ksps", "down fs (ksps)"], ["front.loops_per_frame", "front loops"],
  ["obstacle.angle_res_deg", "Capon angle res (deg)"], ["obstacle.diagonal_loading", "Capon loading"],
];

const getPath = (obj, path) => path.split(".").reduce((o, k) => (o ? o[k] : undefined), obj);
function setPath(obj, path, value) {
  const keys = path.split(".");
  const last = keys.pop();
  keys.reduce((o, k) => (o[k] ??= {}), obj)[last] = value;
}

export function derivedTable(derived) {
  const table = document.createElement("table");
  table.className = "derived";
  for (const [group, key, label] of DERIVED) {
    const v = derived[group]?.[key];
    if (v === undefined) continue;
    const tr = table.insertRow();
    tr.insertCell().textContent = label;
    tr.insertCell().textContent = key === "duty_cycle" ? `${(100 * v).toFixed(1)} %` : Number(v.toPrecision(4)).toString();
  }
  return table;
}

// does a problem ("down.profileCfg rampEndTime: ...", "flow.heatmap_rows/cols: ...") name this field?
export function names(problem, path) {
  const head = problem.split(":")[0];
  if (head === path || head.startsWith(`${path} `) || head.startsWith(`${path}/`)) return true;
  const m = head.match(/^(.*_)(\w+)\/(\w+)$/); // flow.heatmap_rows/cols
  if (m && (path === m[1] + m[2] || path === m[1] + m[3])) return true;
  const [role, field] = path.split(".");
  if (field && RADAR_CFG_NAMES[field] && head.startsWith(`${role}.${RADAR_CFG_NAMES[field]}`)) return true;
  // a radar frame period that does not match the rate is the update rate's problem too
  return path === "update_rate_hz" && /^(down|front)\.(frame_period_ms|frameCfg framePeriodicity)/.test(head);
}

function problemList(ul, problems) {
  ul.replaceChildren(...problems.map((p) => Object.assign(document.createElement("li"), { textContent: p })));
}

export class ProfilesPanel {
  constructor(vehicle, onTune) {
    this.vehicle = vehicle;
    this.onTune = onTune; // (name, data, automatic) => void: offer the profile to the tuner
    this.buttons = document.getElementById("profile-buttons");
    this.detail = document.getElementById("profile-detail");
    this.active = null;
    this.selected = null;
    this.userPicked = false; // until the operator picks one, the detail follows the vehicle
    this.autoControl();
    this.refresh();
  }

  autoControl() {
    const box = document.createElement("div");
    box.id = "profile-auto";
    const mode = Object.assign(document.createElement("p"), { id: "profile-mode", textContent: "mode –" });
    const result = Object.assign(document.createElement("p"), { id: "profile-auto-result" });
    const send = (body, ok) => showResult(result, api("POST", `/api/vehicles/${this.vehicle()}/profile/auto`, body), ok).catch(() => {});
    const button = (id, text, onclick) => {
      const b = Object.assign(document.createElement("button"), { id, textContent: text, onclick });
      b.dataset.operator = "";
      b.disabled = document.body.dataset.role !== "operator";
      return b;
    };
    box.append(mode,
      button("profile-auto-on", "Auto on", () => send({ mode: "on" }, () => "auto on")),
      button("profile-auto-off", "Auto off", () => send({ mode: "off" }, () => "auto off")),
      button("profile-pin", "Pin selected", () => send({ mode: "pin", profile: this.selected },
        () => `pinned ${this.selected}`)),
      result);
    this.buttons.before(box);
    this.modeLine = mode;
  }

  setMode(mode, reason) {
    this.modeLine.dataset.mode = mode || "manual";
    this.modeLine.textContent = `mode ${mode || "manual"}${reason ? ` — ${reason}` : ""}`;
  }

  async refresh() {
    let list;
    try { list = await api("GET", "/api/profiles"); } catch { return; }
    this.buttons.replaceChildren(...list.map((p) => {
      const b = document.createElement("button");
      b.textContent = p.source === "custom" ? `${p.name} (custom)` : p.name;
      b.dataset.profile = p.name;
      b.onclick = () => { this.userPicked = true; this.select(p.name); };
      return b;
    }));
    this.mark();
    if (!this.selected && list.length) this.select(this.active || list[0].name);
  }

  setActive(name) {
    if (name === this.active) return;
    this.active = name;
    this.mark();
    if (!this.userPicked && name) this.select(name);
  }

  mark() {
    for (const b of this.buttons.children) {
      b.classList.toggle("active", b.dataset.profile === this.active);
      b.classList.toggle("selected", b.dataset.profile === this.selected);
    }
  }

  async select(name) {
    this.selected = name;
    this.mark();
    const seq = (this.seq = (this.seq || 0) + 1);
    let p;
    try { p = await api("GET", `/api/profiles/${encodeURIComponent(name)}`); } catch { return; }
    if (seq !== this.seq) return; // a newer selection won
    const head = document.createElement("p");
    head.append(`${p.name}: ${p.profile?.description || ""} `);
    const sw = document.createElement("button");
    sw.textContent = `Switch vehicle to ${p.name}`;
    sw.id = "profile-switch";
    sw.dataset.operator = "";
    sw.disabled = !p.valid || document.body.dataset.role !== "operator";
    const result = document.createElement("p");
    result.id = "profile-result";
    sw.onclick = () => showResult(result, api("POST", `/api/vehicles/${this.vehicle()}/profile`, { profile: p.name }),
      (ack) => `switched to ${p.name}${ack.detail?.switch_time_ms ? ` in ${ack.detail.switch_time_ms} ms` : ""}`).catch(() => {});
    const tune = document.createElement("button");
    tune.textContent = "Edit in tuner";
    tune.onclick = () => this.onTune(p.name, p.profile, false);
    const problems = document.createElement("ul");
    problems.className = "problems";
    problemList(problems, p.problems);
    this.detail.replaceChildren(head, sw, tune, result, problems, p.derived ? derivedTable(p.derived) : "");
    this.detail.dataset.profile = p.name;
    if (p.profile) this.onTune(p.name, p.profile, !this.userPicked);
  }
}

export class Tuner {
  constructor(vehicle) {
    this.vehicle = vehicle;
    this.form = document.getElementById("tuner-form");
    this.problems = document.getElementById("tuner-problems");
    this.result = document.getElementById("tuner-result");
    this.data = null;
    this.timer = null;
    this.inputs = {};
    for (const [path, label, options] of FIELDS) {
      const lab = document.createElement("label");
      lab.textContent = label;
      const input = document.createElement(options ? "select" : "input");
      if (options) for (const o of options) input.append(new Option(o, o));
      else input.type = "number", input.step = "any";
      input.name = path;
      input.id = `tune-${path.replace(".", "-")}`;
      lab.htmlFor = input.id;
      input.oninput = () => this.changed();
      if (options) input.onchange = () => this.changed();
      this.inputs[path] = input;
      this.form.append(lab, input);
    }
    document.getElementById("tuner-save").onclick = () => {
      const name = document.getElementById("tuner-name").value.trim();
      const data = { ...this.collect(), name };
      showResult(this.result, api("PUT", `/api/profiles/${encodeURIComponent(name)}`, data), () => `saved custom profile ${name}`)
        .then(() => this.onSaved?.(), (e) => problemList(this.problems, e.problems));
    };
    document.getElementById("tuner-apply").onclick = () =>
      showResult(this.result, api("POST", `/api/vehicles/${this.vehicle()}/profile/edit`, this.collect()),
        (ack) => `applied${ack.detail?.switch_time_ms ? ` in ${ack.detail.switch_time_ms} ms` : ""}`).catch((e) => problemList(this.problems, e.problems));
  }

  load(name, data) {
    this.data = structuredClone(data);
    this.edited = false; // set by the first edit; automatic loads then leave the form alone
    for (const [path, input] of Object.entries(this.inputs)) input.value = getPath(data, path) ?? "";
    document.getElementById("tuner-name").value = `${name}-tuned`;
    this.validate();
  }

  enable(valid) {
    const operator = document.body.dataset.role === "operator";
    for (const id of ["tuner-save", "tuner-apply"]) document.getElementById(id).disabled = !operator || !valid;
  }

  collect() {
    const data = structuredClone(this.data);
    for (const [path, input] of Object.entries(this.inputs)) {
      if (input.value === "") continue;
      setPath(data, path, input.tagName === "SELECT" ? input.value : Number(input.value));
    }
    return data;
  }

  changed() {
    this.edited = true;
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.validate(), 250);
  }

  async validate() {
    if (!this.data) return;
    const seq = (this.seq = (this.seq || 0) + 1);
    this.enable(false); // until this edit is known to be valid
    let v;
    try { v = await api("POST", "/api/validate/profile", this.collect()); } catch { return; }
    if (seq !== this.seq) return; // a newer edit is being checked
    problemList(this.problems, v.problems);
    for (const [path, input] of Object.entries(this.inputs)) {
      input.classList.toggle("invalid", v.problems.some((p) => names(p, path)));
    }
    this.enable(v.valid);
    this.form.dataset.valid = String(v.valid);
    this.result.className = v.valid ? "okmsg" : "badmsg";
    this.result.textContent = v.valid ? "valid" : `${v.problems.length} problem(s)`;
  }
}
