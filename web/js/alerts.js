// Alerts: rules over the live stream raise an alert with a severity; the banner shows the
// most severe unacknowledged one (and beeps when sound is on) until the operator
// acknowledges it; the alerts panel lists them all. A repeat of an open alert (same key)
// counts up instead of adding a line. Rules (browser-side, per tab):
//   failsafe / error events, a disarm or a PX4 mode change nobody asked for, the vehicle's
//   link lost, the estimator losing its flow aiding, a burst of late flow updates, an
//   obstacle stop while a mission flies.
const RANK = { info: 0, warning: 1, critical: 2 };
const ASKED_S = 15; // a mode change / disarm within this long of a command or a mission change was asked for
const LATE_WINDOW_S = 10; // late-update burst: more than LATE_BURST late updates within this window
const LATE_BURST = 5;
const MAX_ALERTS = 100;

export class Alerts {
  constructor(banner, list) {
    this.banner = banner;
    this.list = list;
    this.alerts = []; // newest first: {id, key, severity, text, t, count, acked}
    this.nextId = 1;
    this.sound = false;
    this.audio = null;
    banner.querySelector("#alert-ack").onclick = () => this.ackShown();
  }

  enableSound(on) {
    this.sound = on;
    if (on && !this.audio) this.audio = new AudioContext(); // created on the operator's click
  }

  raise(key, severity, text, t = Date.now() / 1000) {
    let a = this.alerts.find((x) => x.key === key && !x.acked);
    if (a) {
      a.count += 1;
      a.text = text;
      a.t = t;
      if (RANK[severity] > RANK[a.severity]) a.severity = severity;
    } else {
      a = { id: this.nextId++, key, severity, text, t, count: 1, acked: false };
      this.alerts.unshift(a);
      this.alerts.length = Math.min(this.alerts.length, MAX_ALERTS);
      if (this.sound && RANK[severity] >= RANK.warning) this.beep(severity);
    }
    this.render();
  }

  ack(id) {
    for (const a of this.alerts) if (id === undefined || a.id === id) a.acked = true;
    this.render();
  }

  ackShown() {
    const shown = this.shown();
    if (shown) this.ack(shown.id);
  }

  shown() {
    const open = this.alerts.filter((a) => !a.acked);
    open.sort((a, b) => RANK[b.severity] - RANK[a.severity] || b.t - a.t);
    return open[0] || null;
  }

  beep(severity) {
    const ctx = this.audio;
    if (!ctx) return;
    const osc = ctx.createOscillator(), gain = ctx.createGain();
    osc.frequency.value = severity === "critical" ? 880 : 660;
    gain.gain.value = 0.15;
    osc.connect(gain).connect(ctx.destination);
    osc.start();
    osc.stop(ctx.currentTime + (severity === "critical" ? 0.6 : 0.25));
  }

  render() {
    const a = this.shown();
    const b = this.banner;
    b.hidden = !a;
    b.className = a ? a.severity : "";
    b.dataset.severity = a ? a.severity : "";
    b.dataset.key = a ? a.key : "";
    if (a) {
      b.querySelector("#alert-text").textContent = `${a.severity.toUpperCase()}: ${a.text}${a.count > 1 ? ` (×${a.count})` : ""}`;
      const more = this.alerts.filter((x) => !x.acked).length - 1;
      b.querySelector("#alert-more").textContent = more > 0 ? `+${more} more` : "";
    }
    this.list.replaceChildren(...this.alerts.map((x) => {
      const li = document.createElement("li");
      li.className = `${x.severity}${x.acked ? " acked" : ""}`;
      li.dataset.key = x.key;
      const sev = Object.assign(document.createElement("span"), { className: "sev", textContent: x.severity });
      const when = Object.assign(document.createElement("span"), { className: "dim", textContent: new Date(x.t * 1000).toLocaleTimeString() });
      const what = Object.assign(document.createElement("span"), { className: "what", textContent: x.text + (x.count > 1 ? ` (×${x.count})` : "") });
      li.append(sev, when, what);
      if (!x.acked) {
        const btn = Object.assign(document.createElement("button"), { type: "button", textContent: "ack" });
        btn.onclick = () => this.ack(x.id);
        li.append(btn);
      }
      return li;
    }));
  }
}

// The rules: fed the stream's messages, raise alerts on `alerts`.
export class AlertRules {
  constructor(alerts) {
    this.alerts = alerts;
    this.armed = null;
    this.mode = null;
    this.flowAiding = null;
    this.mission = "idle";
    this.asked = -Infinity; // when an operator command or a mission change last explained a change (s)
    this.late = []; // [t, late count] samples
    this.lastAction = null;
  }

  now() { return Date.now() / 1000; }
  explained() { return this.now() - this.asked < ASKED_S; }

  onEvent(m) {
    const failsafe = m.source === "failsafe" || /^failsafe\b/i.test(m.text);
    if (failsafe) {
      const severe = m.level === "critical" || m.level === "error" || /\b(LAND|STOP)\b/.test(m.text);
      if (!/cleared$/.test(m.text)) this.alerts.raise(`failsafe:${m.source}`, severe ? "critical" : "warning", `[${m.source}] ${m.text}`, m.t);
    } else if (m.level === "critical" || m.level === "error") {
      this.alerts.raise(`event:${m.source}`, "critical", `[${m.source}] ${m.text}`, m.t);
    }
  }

  onCommand(m) {
    if (m.ok === null) this.asked = this.now();
  }

  onMission(m) {
    if (m.state !== this.mission) this.asked = this.now();
    this.mission = m.state;
  }

  onState(m) {
    const flying = this.mission === "running" || this.mission === "paused";
    if (this.armed === true && m.armed === false && flying && !this.explained()) {
      this.alerts.raise("disarm", "critical", `disarmed during the mission (${m.mode})`, m.t);
    }
    if (this.mode !== null && m.mode !== this.mode && !this.explained()) {
      this.alerts.raise("mode", "warning", `PX4 mode ${this.mode} → ${m.mode}, not asked for`, m.t);
    }
    if (this.flowAiding === true && !m.aiding.flow) {
      this.alerts.raise("estimator", "critical", "the estimator lost its flow aiding", m.t);
    }
    this.armed = m.armed;
    this.mode = m.mode;
    this.flowAiding = m.aiding.flow;
  }

  onCounters(m) {
    const late = m.values.down_late ?? m.values.late;
    if (late === undefined) return;
    this.late.push([m.t, late]);
    while (this.late.length && this.late[0][0] < m.t - LATE_WINDOW_S) this.late.shift();
    const burst = late - this.late[0][1];
    if (burst > LATE_BURST) {
      this.alerts.raise("late", "warning", `${burst} late flow updates in the last ${LATE_WINDOW_S} s`, m.t);
      this.late = [[m.t, late]];
    }
  }

  onAvoidance(m) {
    const stop = m.action === "stop";
    if (stop && this.lastAction !== "stop" && this.mission === "running") {
      this.alerts.raise("obstacle", "warning", `obstacle stop${m.reason ? `: ${m.reason}` : ""}`, m.t);
    }
    this.lastAction = m.action;
  }

  onLink(m) {
    if (!m.connected) this.alerts.raise(`link:${m.vehicle_id}`, "critical", `vehicle ${m.vehicle_id}: link lost`, m.t);
  }

  onStation(open) {
    if (!open) this.alerts.raise("station", "warning", "station link lost, reconnecting");
  }
}
