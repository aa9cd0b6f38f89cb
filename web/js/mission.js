// Mission editor for velocity missions (schema: docs/flight.md, onboard_agent/flight/mission.py):
// add / reorder / remove steps, validate at the station, upload, start, pause, resume
// (mission_start on a paused mission), abort, and live progress from the vehicle's mission
// reports: the bar and its text say what the vehicle last reported (running, paused,
// landing, done, aborted, failed). The draft is kept in localStorage (survives a reload);
// its steps are highlighted only while the mission that runs is this draft as uploaded.
import { api, showResult } from "./api.js";

const DRAFT_KEY = "batmobility.mission-draft";
const ACTIVE = ["running", "paused", "landing"];

export const STEP_FIELDS = {
  takeoff: { altitude_m: 1.0, climb_m_s: 0.5 },
  hover: { duration_s: 2 },
  velocity: { vx: 0.5, vy: 0, vz: 0, yaw_rate_deg_s: 0, duration_s: 2 },
  turn: { angle_deg: 90, rate_deg_s: 30 },
  forward_until_blocked: { speed_m_s: 0.5, timeout_s: 10 },
  explore: { speed_m_s: 0.5, duration_s: 20 },
  land: { descend_m_s: 0.5 },
};
const DEFAULT_STEPS = [{ type: "takeoff", altitude_m: 1.0 }, { type: "hover", duration_s: 2 },
  { type: "velocity", vx: 0.5, duration_s: 2 }, { type: "turn", angle_deg: 90 }, { type: "land" }];

export class MissionEditor {
  constructor(vehicle, profile) {
    this.vehicle = vehicle;
    this.profile = profile; // () => active profile name (for the speed limit)
    this.steps = this.loadDraft();
    this.uploaded = null; // {id, json} of the draft last uploaded from this tab
    this.progress = null;
    this.list = document.getElementById("steps");
    this.problems = document.getElementById("mission-problems");
    this.result = document.getElementById("mission-result");
    const typeSel = document.getElementById("step-type");
    for (const t of Object.keys(STEP_FIELDS)) typeSel.append(new Option(t, t));
    document.getElementById("step-add").onclick = () => {
      const last = this.steps.at(-1)?.type === "land" ? this.steps.length - 1 : this.steps.length;
      this.steps.splice(last, 0, { type: typeSel.value, ...STEP_FIELDS[typeSel.value] });
      this.render();
    };
    document.getElementById("mission-reset").onclick = () => {
      this.steps = DEFAULT_STEPS.map((st) => ({ ...STEP_FIELDS[st.type], ...st }));
      this.render();
    };
    document.getElementById("mission-name").oninput = () => this.saveDraft();
    const vid = () => this.vehicle();
    const cmd = (path, text) => () => showResult(this.result, api("POST", `/api/vehicles/${vid()}/mission${path}`), () => text).catch(() => {});
    document.getElementById("mission-validate").onclick = () => this.validate();
    document.getElementById("mission-upload").onclick = () => {
      const id = this.name(), json = JSON.stringify(this.doc());
      showResult(this.result, api("POST", `/api/vehicles/${vid()}/mission`, { mission_id: id, mission: this.doc() }),
        (ack) => `uploaded ${id}${ack.detail?.steps ? ` (${ack.detail.steps} steps)` : ""}`)
        .then((ack) => { if (ack.ok) { this.uploaded = { id, json }; this.showProblems([]); } this.highlight(); },
          (e) => this.showProblems(e.problems || []));
    };
    document.getElementById("mission-start").onclick = cmd("/start", "started");
    document.getElementById("mission-pause").onclick = cmd("/pause", "paused");
    document.getElementById("mission-resume").onclick = cmd("/start", "resumed");
    document.getElementById("mission-abort").onclick = cmd("/abort", "aborted");
    this.render();
    this.buttons();
  }

  loadDraft() {
    try {
      const d = JSON.parse(localStorage.getItem(DRAFT_KEY));
      if (d && Array.isArray(d.steps) && d.steps.every((st) => STEP_FIELDS[st.type])) {
        if (typeof d.name === "string") document.getElementById("mission-name").value = d.name;
        return d.steps;
      }
    } catch { /* no draft, or not ours: start from the default */ }
    return DEFAULT_STEPS.map((st) => ({ ...STEP_FIELDS[st.type], ...st }));
  }

  saveDraft() {
    localStorage.setItem(DRAFT_KEY, JSON.stringify({ name: this.name(), steps: this.steps }));
    this.highlight();
  }

  name() {
    return document.getElementById("mission-name").value.trim() || "dashboard";
  }

  doc() {
    return { name: this.name(), steps: this.steps.map((s) => ({ ...s })) };
  }

  render() {
    this.list.replaceChildren(...this.steps.map((step, i) => {
      const li = document.createElement("li");
      const kind = document.createElement("span");
      kind.className = "kind";
      kind.textContent = step.type;
      li.append(kind);
      for (const key of Object.keys(STEP_FIELDS[step.type])) {
        const input = document.createElement("input");
        input.type = "number";
        input.step = "any";
        input.title = key;
        input.setAttribute("aria-label", `${step.type} ${key}`);
        input.value = step[key];
        input.oninput = () => { step[key] = Number(input.value); this.saveDraft(); };
        li.append(` ${key} `, input);
      }
      const btn = (text, fn) => { const b = document.createElement("button"); b.textContent = text; b.type = "button"; b.onclick = fn; return b; };
      li.append(" ", btn("↑", () => this.move(i, -1)), btn("↓", () => this.move(i, 1)), btn("✕", () => { this.steps.splice(i, 1); this.render(); }));
      return li;
    }));
    this.saveDraft();
  }

  move(i, d) {
    const j = i + d;
    if (j < 0 || j >= this.steps.length) return;
    [this.steps[i], this.steps[j]] = [this.steps[j], this.steps[i]];
    this.render();
  }

  showProblems(problems) {
    this.problems.replaceChildren(...problems.map((p) => Object.assign(document.createElement("li"), { textContent: p })));
  }

  async validate() {
    const check = await showResult(this.result, api("POST", "/api/validate/mission", { mission: this.doc(), profile: this.profile() || "40hz" }),
      (c) => (c.valid ? `valid: ${c.steps} steps, ${c.planned_duration_s.toFixed(0)} s, speed limit ${c.speed_limit_m_s.toFixed(2)} m/s (${c.profile})` : `${c.problems.length} problem(s)`));
    if (!check.valid) this.result.className = "badmsg";
    this.showProblems(check.problems);
  }

  // Start only without an active mission, Pause while running, Resume while paused
  buttons() {
    const st = this.progress?.state ?? "idle";
    const operator = document.body.dataset.role === "operator";
    const set = (id, on) => { document.getElementById(id).disabled = !operator || !on; };
    set("mission-start", !ACTIVE.includes(st));
    set("mission-pause", st === "running");
    set("mission-resume", st === "paused");
    set("mission-abort", ACTIVE.includes(st));
    set("mission-upload", !ACTIVE.includes(st));
  }

  highlight() {
    const m = this.progress;
    const same = m && this.uploaded && m.mission_id === this.uploaded.id && JSON.stringify(this.doc()) === this.uploaded.json;
    [...this.list.children].forEach((li, i) => li.classList.toggle("current", Boolean(same && ACTIVE.includes(m.state) && i === m.step)));
    this.list.dataset.highlight = same && ACTIVE.includes(m.state) ? String(m.step) : "";
  }

  onProgress(m) {
    this.progress = m;
    const bar = document.getElementById("mission-bar");
    bar.max = Math.max(1, m.steps);
    bar.value = m.state === "done" ? m.steps : m.step; // steps completed
    const st = document.getElementById("mission-state");
    const where = m.steps ? ` — step ${m.step + 1}/${m.steps}` : "";
    const text = { done: `done${m.mission_id ? ` — ${m.mission_id}` : ""}, all ${m.steps} steps`,
      aborted: `aborted${m.mission_id ? ` — ${m.mission_id}` : ""} at step ${m.step + 1}/${m.steps}`,
      failed: `failed${m.mission_id ? ` — ${m.mission_id}` : ""} at step ${m.step + 1}/${m.steps}`,
      landing: `landing (mission ended)${m.mission_id ? ` — ${m.mission_id}` : ""}`,
    }[m.state] ?? `${m.state}${m.mission_id ? ` — ${m.mission_id}` : ""}${ACTIVE.includes(m.state) ? where : ""}`;
    if (st.textContent !== text) st.textContent = text;
    st.dataset.state = m.state;
    bar.dataset.state = m.state;
    this.highlight();
    this.buttons();
  }
}
