// The event log: agent events (failsafes, STATUSTEXT, switches), avoidance decisions (when
// the action changes), commands and their acks, link changes. Newest first, bounded. A
// repeat of one of the last REPEAT_WINDOW lines (same source and text) moves that line to
// the top with a "×N" count instead of adding one; filters by lowest severity and source.
// Each line keeps the message's fields in its dataset (level, source) for the filters.
const MAX = 300;
const REPEAT_WINDOW = 20;
const RANK = { debug: 0, info: 1, warning: 2, error: 3, critical: 4 };

export class EventLog {
  constructor(ol) {
    this.ol = ol;
    this.lastAction = null;
    this.seen = new Set();
    this.sources = new Set();
    this.level = document.getElementById("event-level");
    this.source = document.getElementById("event-source");
    this.level.onchange = this.source.onchange = () => this.filterAll();
  }

  add(t, cls, text, source = "", level = "info") {
    const key = `${source}|${text}`;
    const recent = [...this.ol.children].slice(0, REPEAT_WINDOW);
    let li = recent.find((x) => x.dataset.key === key);
    if (li) {
      li.dataset.count = String(Number(li.dataset.count) + 1);
      li.querySelector(".repeat").textContent = `×${li.dataset.count}`;
      li.firstChild.textContent = `${new Date(t * 1000).toLocaleTimeString()}  ${text}`;
      this.ol.prepend(li);
      return;
    }
    li = document.createElement("li");
    li.className = cls;
    Object.assign(li.dataset, { key, count: "1", level, source });
    li.append(document.createTextNode(`${new Date(t * 1000).toLocaleTimeString()}  ${text}`),
      Object.assign(document.createElement("span"), { className: "repeat" }));
    this.filter(li);
    this.ol.prepend(li);
    while (this.ol.children.length > MAX) this.ol.lastChild.remove();
    if (source && !this.sources.has(source)) {
      this.sources.add(source);
      this.source.append(new Option(source, source));
    }
  }

  filter(li) {
    const lowest = RANK[this.level.value] ?? 0;
    li.hidden = (RANK[li.dataset.level] ?? 1) < lowest || (this.source.value !== "" && li.dataset.source !== this.source.value);
  }

  filterAll() {
    for (const li of this.ol.children) this.filter(li);
  }

  onEvent(m) {
    const key = `${m.t}|${m.text}`; // the snapshot on reconnect repeats recent events
    if (this.seen.has(key)) return;
    this.seen.add(key);
    this.add(m.t, m.level, `[${m.source}] ${m.text}`, m.source, m.level);
  }

  onAvoidance(m) {
    if (m.action === this.lastAction) return;
    this.lastAction = m.action;
    this.add(m.t, "info", `[avoidance] ${m.action}${m.reason ? ` — ${m.reason}` : ""}`, "avoidance", "info");
  }

  onCommand(m) {
    const state = m.ok === null ? "sent" : m.ok ? "ok" : `refused: ${m.reason}`;
    this.add(m.t, m.ok === false ? "warning command" : "command", `[command] ${m.kind} ${state}`, "command", m.ok === false ? "warning" : "info");
  }

  onLink(m) {
    this.add(m.t, m.connected ? "info" : "error", `[link] vehicle ${m.vehicle_id} ${m.connected ? "connected" : "disconnected"}`, "link", m.connected ? "info" : "error");
  }
}
