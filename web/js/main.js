// Dashboard entry: token, vehicle selection, stream wiring, panels, abort/land.
import { api, forgetToken, setToken, showResult, takeTokenFromFragment, token } from "./api.js";
import { EventLog } from "./events.js";
import { HeatmapView, SectorOverlay } from "./heatmap.js";
import { MissionEditor } from "./mission.js";
import { Plots } from "./plots.js";
import { ProfilesPanel, Tuner } from "./profiles.js";
import { RecordingsPanel } from "./recordings.js";
import { VehicleStream } from "./stream.js";
import { StatusPanel } from "./status.js";

const $ = (id) => document.getElementById(id);
const state = { vehicle: null, stream: null, profile: null };

async function login() {
  takeTokenFromFragment();
  while (true) {
    if (token()) {
      try {
        return (await api("GET", "/api/auth")).role;
      } catch (e) {
        $("login-error").textContent = e.status === 401 ? "token not accepted" : `station error: ${e.message}`;
        forgetToken();
      }
    }
    $("login").showModal();
    await new Promise((ok) => ($("login-form").onsubmit = ok));
    setToken($("token-input").value.trim());
  }
}

function linkBadge(text, cls) {
  const b = $("link-badge");
  b.textContent = text;
  b.className = `badge ${cls}`;
}

function main(role) {
  document.body.dataset.role = role;
  $("role-badge").textContent = role;
  for (const el of document.querySelectorAll("[data-operator]")) el.disabled = role !== "operator";
  $("logout-btn").onclick = () => { forgetToken(); location.reload(); };

  const vid = () => state.vehicle;
  const views = { down_x: new HeatmapView($("hm-down_x")), down_y: new HeatmapView($("hm-down_y")),
    front: new HeatmapView($("hm-front"), { flipRows: true }) };
  const sectors = new SectorOverlay($("sectors"));
  const plots = new Plots($("plots"));
  const status = new StatusPanel($("status-list"));
  const events = new EventLog($("event-log"));
  const tuner = new Tuner(vid);
  // the tuner follows the selected profile, but never overwrites an edit in progress
  const profiles = new ProfilesPanel(vid, (name, data, auto) => (!auto || !tuner.edited) && tuner.load(name, data));
  tuner.onSaved = () => profiles.refresh();
  const mission = new MissionEditor(vid, () => state.profile);
  new RecordingsPanel(vid);
  $("pause-plots").onchange = (e) => { plots.paused = e.target.checked; };

  const handlers = {
    heatmap: [(m) => {
      const view = views[m.kind];
      if (!view) return;
      view.update(m);
      view.axes(m, m.kind === "front" ? "m" : "m/s");
      if (m.kind === "front") sectors.layout(m.colRange);
    }],
    flow: [(m) => plots.onFlow(m)],
    obstacles: [(m) => { plots.onObstacles(m); sectors.update(m); }],
    timings: [(m) => plots.onTimings(m)],
    state: [(m) => { status.onState(m); state.profile = m.profile; profiles.setActive(m.profile);
      profiles.setMode(m.profile_mode, m.profile_reason);
      $("onboard-rec").checked = m.recording; }],
    avoidance: [(m) => { status.onAvoidance(m); events.onAvoidance(m); }],
    counters: [(m) => status.onCounters(m)],
    event: [(m) => events.onEvent(m)],
    mission: [(m) => mission.onProgress(m)],
    command_log: [(m) => events.onCommand(m)],
    client: [(m) => status.onClient(m)],
    link: [(m) => { status.onLink(m); events.onLink(m); linkBadge(m.connected ? `${m.vehicle_id} connected` : `${m.vehicle_id} LOST`, m.connected ? "ok" : "bad"); }],
    "*": [(m) => { if (m.type !== "client") status.heard(); }],
  };

  const abort = $("abort-btn"), land = $("land-btn");
  const note = $("mission-result");
  abort.onclick = () => showResult(note, api("POST", `/api/vehicles/${vid()}/mission/abort`), () => "mission aborted").catch(() => {});
  land.onclick = () => showResult(note, api("POST", `/api/vehicles/${vid()}/land`), () => "landing").catch(() => {});

  function watch(id) {
    if (state.stream) state.stream.close();
    state.vehicle = id;
    location.hash = `#/vehicle/${encodeURIComponent(id)}`;
    state.stream = new VehicleStream(id, token(), handlers, (s, delay) => {
      document.body.classList.toggle("stale", s !== "open");
      if (s !== "open") linkBadge(`station link lost, retrying in ${(delay / 1000).toFixed(1)} s`, "bad");
    });
  }

  async function pollVehicles() {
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
  pollVehicles();
  setInterval(pollVehicles, 3000);

  // the 3D view sits behind the station's proxy: a session cookie first, then the link
  api("GET", "/api/viz").then(async (v) => {
    if (v.path === null) return;
    await api("POST", "/api/viz/session");
    const a = $("viz-link");
    a.href = v.path;
    a.hidden = false;
  }, () => {});

  setInterval(() => status.tick(), 500);
  const frame = (now) => {
    for (const v of Object.values(views)) v.draw();
    plots.tick(now);
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  document.body.dataset.ready = "1";
}

login().then(main);
