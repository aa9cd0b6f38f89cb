// Dashboard entry: token, vehicle selection, stream wiring, panels, alerts, abort/land with
// confirmation and shortcuts (Shift+A, Shift+L), theme.
//
// Token: checked with GET /api/auth/check (200 with role null for a stale one, so no failed
// request); the same check runs before every periodic poll, and a rejected token (or any
// 401) stops the polls and the stream and opens the login dialog. A new `#token=` in the
// address bar is taken at once.
import { api, forgetToken, onAuthLost, setToken, showResult, takeTokenFromFragment, token } from "./api.js";
import { AlertRules, Alerts } from "./alerts.js";
import { EventLog } from "./events.js";
import { HeatmapView, SectorOverlay } from "./heatmap.js";
import { MapView } from "./map.js";
import { MissionEditor } from "./mission.js";
import { Plots } from "./plots.js";
import { ProfilesPanel, Tuner } from "./profiles.js";
import { RecordingsPanel } from "./recordings.js";
import { VehicleStream } from "./stream.js";
import { StatusPanel } from "./status.js";

const $ = (id) => document.getElementById(id);
const state = { vehicle: null, stream: null, profile: null, stopped: false, timers: [] };
const THEME_KEY = "batmobility.theme";

function applyTheme(theme) {
  document.documentElement.dataset.theme = theme;
  $("theme-btn").textContent = theme === "light" ? "dark theme" : "light theme";
}
applyTheme(localStorage.getItem(THEME_KEY) || (matchMedia("(prefers-color-scheme: light)").matches ? "light" : "dark"));
$("theme-btn").onclick = () => {
  const next = document.documentElement.dataset.theme === "light" ? "dark" : "light";
  localStorage.setItem(THEME_KEY, next);
  applyTheme(next);
};

// a new #token= link opened in this tab: use it now
addEventListener("hashchange", () => { if (takeTokenFromFragment()) location.reload(); });

async function checkRole() {
  try {
    return (await api("GET", "/api/auth/check")).role;
  } catch (e) {
    return { error: e };
  }
}

async function login() {
  takeTokenFromFragment();
  while (true) {
    if (token()) {
      const r = await checkRole();
      if (typeof r === "string") return r;
      $("login-error").textContent = r === null ? "token not accepted" : `station error: ${r.error.message}`;
      if (r === null) forgetToken();
    }
    await askToken();
  }
}

async function askToken() {
  if (!$("login").open) $("login").showModal();
  await new Promise((ok) => ($("login-form").onsubmit = ok));
  setToken($("token-input").value.trim());
}

// the token stopped working (the station restarted with new tokens): stop everything, ask
function stop(why) {
  if (state.stopped) return;
  state.stopped = true;
  for (const t of state.timers) clearInterval(t);
  if (state.stream) state.stream.close();
  forgetToken();
  document.body.classList.add("stale");
  document.body.dataset.auth = "lost";
  linkBadge("token not accepted", "bad");
  $("login-error").textContent = why;
  askToken().then(() => location.reload());
}

function linkBadge(text, cls) {
  const b = $("link-badge");
  b.textContent = text;
  b.className = `badge ${cls}`;
}

// LAND / ABORT: a dialog to confirm (Enter confirms, Esc cancels)
function confirmThen(title, text, action) {
  const d = $("confirm");
  if (d.open) return;
  $("confirm-title").textContent = title;
  $("confirm-text").textContent = text;
  $("confirm-yes").textContent = title;
  d.returnValue = "";
  d.onclose = () => { if (d.returnValue === "yes") action(); };
  d.showModal();
  $("confirm-yes").focus();
}

function main(role) {
  document.body.dataset.role = role;
  $("role-badge").textContent = role;
  for (const el of document.querySelectorAll("[data-operator]")) el.disabled = role !== "operator";
  $("logout-btn").onclick = () => { forgetToken(); location.reload(); };
  onAuthLost(() => stop("the station no longer accepts this token (restarted with new tokens?)"));

  const vid = () => state.vehicle;
  const views = { down_x: new HeatmapView($("hm-down_x")), down_y: new HeatmapView($("hm-down_y")),
    front: new HeatmapView($("hm-front"), { flipRows: true }) };
  const sectors = new SectorOverlay($("sectors"));
  const plots = new Plots($("plots"));
  const status = new StatusPanel($("status-list"));
  const events = new EventLog($("event-log"));
  const alerts = new Alerts($("alert-banner"), $("alert-list"));
  const rules = new AlertRules(alerts);
  const map = new MapView($("map"));
  const tuner = new Tuner(vid);
  // the tuner follows the selected profile, but never overwrites an edit in progress
  const profiles = new ProfilesPanel(vid, (name, data, auto) => (!auto || !tuner.edited) && tuner.load(name, data));
  tuner.onSaved = () => profiles.refresh();
  const mission = new MissionEditor(vid, () => state.profile);
  const recordings = new RecordingsPanel(vid);
  $("pause-plots").onchange = (e) => { plots.paused = e.target.checked; };
  $("sound-toggle").onchange = (e) => alerts.enableSound(e.target.checked);
  $("alerts-ack-all").onclick = () => alerts.ack();
  $("map-follow").onchange = (e) => map.setFollow(e.target.checked);
  $("map-zoom-in").onclick = () => map.zoom(1.5);
  $("map-zoom-out").onclick = () => map.zoom(1 / 1.5);
  $("map-clear").onclick = () => map.clear();
  const fit = () => plots.resize($("plots").clientWidth - 24);
  new ResizeObserver(fit).observe($("plots"));
  fit();

  const handlers = {
    heatmap: [(m) => {
      const view = views[m.kind];
      if (!view) return;
      view.update(m);
      view.axes(m, m.kind === "front" ? "m" : "m/s");
      if (m.kind === "front") sectors.layout(m.colRange);
    }],
    flow: [(m) => { plots.onFlow(m); status.onFlow(m); }],
    obstacles: [(m) => { plots.onObstacles(m); sectors.update(m); map.onObstacles(m); }],
    timings: [(m) => plots.onTimings(m)],
    state: [(m) => { status.onState(m); rules.onState(m); state.profile = m.profile; profiles.setActive(m.profile);
      profiles.setMode(m.profile_mode, m.profile_reason);
      $("onboard-rec").checked = m.recording; }],
    pose: [(m) => { map.onPose(m); status.onPose(m); }],
    scene: [(m) => map.onScene(m)],
    avoidance: [(m) => { status.onAvoidance(m); events.onAvoidance(m); map.onAvoidance(m); rules.onAvoidance(m); }],
    counters: [(m) => { status.onCounters(m); rules.onCounters(m); }],
    event: [(m) => { events.onEvent(m); rules.onEvent(m); }],
    mission: [(m) => { mission.onProgress(m); rules.onMission(m); }],
    command_log: [(m) => { events.onCommand(m); rules.onCommand(m); }],
    client: [(m) => status.onClient(m)],
    link: [(m) => { status.onLink(m); events.onLink(m); rules.onLink(m); linkBadge(m.connected ? `${m.vehicle_id} connected` : `${m.vehicle_id} LOST`, m.connected ? "ok" : "bad"); }],
    "*": [(m) => { if (m.type !== "client") status.heard(); }],
  };

  const note = $("mission-result");
  const abort = () => confirmThen("ABORT MISSION", `Abort the mission of ${vid()} and land?`,
    () => showResult(note, api("POST", `/api/vehicles/${vid()}/mission/abort`), () => "mission aborted").catch(() => {}));
  const land = () => confirmThen("LAND", `Land ${vid()} now (any mission is aborted)?`,
    () => showResult(note, api("POST", `/api/vehicles/${vid()}/land`), () => "landing").catch(() => {}));
  $("abort-btn").onclick = abort;
  $("land-btn").onclick = land;
  addEventListener("keydown", (ev) => {
    if (!ev.shiftKey || ev.ctrlKey || ev.altKey || ev.metaKey || role !== "operator" || !vid()) return;
    if (ev.target.closest?.("input, select, textarea")) return;
    if (ev.code === "KeyA") { ev.preventDefault(); abort(); }
    if (ev.code === "KeyL") { ev.preventDefault(); land(); }
  });

  function watch(id) {
    if (state.stream) state.stream.close();
    state.vehicle = id;
    location.hash = `#/vehicle/${encodeURIComponent(id)}`;
    state.stream = new VehicleStream(id, token(), handlers, (s, delay) => {
      document.body.classList.toggle("stale", s !== "open");
      if (s !== "open") {
        linkBadge(`station link lost, retrying in ${(delay / 1000).toFixed(1)} s`, "bad");
        rules.onStation(false);
      }
    }, async () => (await checkRole()) !== null); // reconnect only while the token is accepted
  }

  async function pollVehicles() {
    const r = await checkRole();
    if (r === null) { stop("the station no longer accepts this token (restarted with new tokens?)"); return; }
    if (typeof r !== "string" || state.stopped) return;
    let list;
    try { list = await api("GET", "/api/vehicles"); } catch { return; }
    const sel = $("vehicle-select");
    const ids = list.map((v) => v.vehicle_id);
    if (sel.options.length !== ids.length || ids.some((id, i) => sel.options[i].value !== id)) {
      sel.replaceChildren(...ids.map((id) => new Option(id, id)));
    }
    const wanted = decodeURIComponent((location.hash.match(/^#\/vehicle\/(.+)$/) || [])[1] || "");
    const pick = state.vehicle || (ids.includes(wanted) ? wanted : ids[0] || (wanted || null));
    if (pick && pick !== state.vehicle) watch(pick);
    if (pick) sel.value = pick;
  }
  $("vehicle-select").onchange = (e) => watch(e.target.value);
  // one periodic poll (vehicles, every other time the recordings), each behind a token check
  let polls = 0;
  const poll = async () => {
    await pollVehicles();
    if (polls++ % 2 === 1 && !state.stopped) await recordings.refresh();
    document.body.dataset.polls = String(polls); // for tests: a poll just ended
  };
  poll();
  state.timers.push(setInterval(poll, 3000));

  // the 3D view sits behind the station's proxy: a session cookie first, then the link
  api("GET", "/api/viz").then(async (v) => {
    if (v.path === null) return;
    await api("POST", "/api/viz/session");
    const a = $("viz-link");
    a.href = v.path;
    a.hidden = false;
  }).catch(() => {});

  state.timers.push(setInterval(() => status.tick(), 500));
  const frame = (now) => {
    for (const v of Object.values(views)) v.draw();
    plots.tick(now);
    map.draw();
    if (!state.stopped) requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  document.body.dataset.ready = "1";
}

login().then(main);
