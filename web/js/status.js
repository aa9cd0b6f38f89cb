// PX4 and agent status: mode, armed, estimator aiding flags, battery, link ages, counters,
// and how fresh the agent link is ("last heard N s ago").
const fmtAge = (s) => (s === null || s === undefined ? "–" : `${s.toFixed(2)} s`);

export class StatusPanel {
  constructor(dl) {
    this.dl = dl;
    this.rows = {};
    for (const [key, label] of [
      ["link", "agent link"], ["heard", "last heard"], ["mode", "PX4 mode"], ["armed", "armed"],
      ["aiding", "EKF aiding"], ["battery", "battery"], ["px4", "PX4 heartbeat age"],
      ["radars", "radar frame age (down / front)"], ["profile", "profile"], ["recording", "onboard recording"],
      ["avoidance", "avoidance"], ["counters", "agent counters"], ["client", "this browser"],
    ]) {
      const dt = document.createElement("dt"), dd = document.createElement("dd");
      dt.textContent = label;
      dd.id = `st-${key}`;
      dd.textContent = "–";
      dl.append(dt, dd);
      this.rows[key] = dd;
    }
    this.lastHeard = null;
  }

  set(key, text, cls) {
    const dd = this.rows[key];
    dd.textContent = text;
    dd.className = cls || "";
  }

  heard() {
    this.lastHeard = Date.now();
  }

  tick() {
    if (this.lastHeard === null) return;
    const age = (Date.now() - this.lastHeard) / 1000;
    this.set("heard", `${age.toFixed(1)} s ago`, age > 2 ? "badmsg" : "");
  }

  onLink(m) {
    this.set("link", m.connected ? "connected" : "LOST", m.connected ? "okmsg" : "badmsg");
  }

  onState(m) {
    this.set("mode", m.mode);
    this.set("armed", m.armed ? "ARMED" : "disarmed", m.armed ? "badmsg" : "");
    const flags = Object.entries(m.aiding).filter(([, on]) => on).map(([k]) => k);
    this.set("aiding", flags.length ? flags.join(", ") : "none", flags.includes("flow") ? "okmsg" : "badmsg");
    const b = m.battery;
    this.set("battery", b ? `${b.voltage_v.toFixed(2)} V${b.remaining === null ? "" : `, ${Math.round(b.remaining * 100)} %`}` : "–");
    this.set("px4", fmtAge(m.link.px4_age_s), m.link.px4_age_s > 1 ? "badmsg" : "");
    this.set("radars", `${fmtAge(m.link.down_radar_age_s)} / ${fmtAge(m.link.front_radar_age_s)}`);
    this.set("profile", m.profile || "–");
    this.set("recording", m.recording ? "on" : "off");
  }

  onAvoidance(m) {
    this.set("avoidance", `${m.action} (vx ${m.vx.toFixed(2)}, yaw ${m.yaw_rate.toFixed(2)})`);
  }

  onCounters(m) {
    this.set("counters", Object.entries(m.values).map(([k, v]) => `${k} ${v}`).join(", "));
  }

  onClient(m) {
    this.set("client", `received ${m.sent}, dropped ${m.dropped}, queued ${m.queued}`, m.dropped ? "badmsg" : "");
    this.rows.client.dataset.dropped = String(m.dropped);
  }
}
