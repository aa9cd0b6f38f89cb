// The event log: agent events (failsafes, STATUSTEXT, switches), avoidance decisions (when
// the action changes), commands and their acks, link changes. Newest first, bounded.
const MAX = 300;

export class EventLog {
  constructor(ol) {
    this.ol = ol;
    this.lastAction = null;
    this.seen = new Set();
  }

  add(t, cls, text) {
    const li = document.createElement("li");
    li.className = cls;
    li.textContent = `${new Date(t * 1000).toLocaleTimeString()}  ${text}`;
    this.ol.prepend(li);
    while (this.ol.children.length > MAX) this.ol.lastChild.remove();
  }

  onEvent(m) {
    const key = `${m.t}|${m.text}`; // the snapshot on reconnect repeats recent events
    if (this.seen.has(key)) return;
    this.seen.add(key);
    this.add(m.t, m.level, `[${m.source}] ${m.text}`);
  }

  onAvoidance(m) {
    if (m.action === this.lastAction) return;
    this.lastAction = m.action;
    this.add(m.t, "info", `[avoidance] ${m.action}${m.reason ? ` — ${m.reason}` : ""}`);
  }

  onCommand(m) {
    const state = m.ok === null ? "sent" : m.ok ? "ok" : `refused: ${m.reason}`;
    this.add(m.t, m.ok === false ? "warning command" : "command", `[command] ${m.kind} ${state}`);
  }

  onLink(m) {
    this.add(m.t, m.connected ? "info" : "error", `[link] vehicle ${m.vehicle_id} ${m.connected ? "connected" : "disconnected"}`);
  }
}
