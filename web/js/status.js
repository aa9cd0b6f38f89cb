// PX4 and agent status: mode, armed, position / velocity / attitude, estimator aiding
// flags, battery, link ages, profile ("40hz (modified)" for an edited shipped profile), and
// how fresh the agent link is ("last heard N s ago"); the agent's raw counters sit folded
// in their own list.
import { yawOf } from "./map.js";

const deg = (r) => (r * 180) / Math.PI;
const fmtAge = (s) => (s === null || s === undefined ? "–" : `${s.toFixed(2)} s`);

export class StatusPanel {
  constructor(dl) {
    this.dl = dl;
    this.rows = {};
    for (const [key, label] of [
      ["link", "agent link"], ["heard", "last heard"], ["mode", "PX4 mode"], ["armed", "armed"],
      ["position", "position N / E / alt (m)"], ["velocity", "velocity vx / vy (m/s)"],
      ["attitude", "roll / pitch / yaw (deg)"], ["aiding", "EKF aiding"], ["battery", "battery"],
      ["px4", "PX4 heartbeat age"], ["radars", "radar frame age (down / front)"], ["profile", "profile"],
      ["recording", "onboard recording"], ["avoidance", "avoidance"], ["client", "this browser"],
    ]) {
      const dt = document.createElement("dt"), dd = document.createElement("dd");
      dt.textContent = label;
      dd.id = `st-${key}`;
      dd.textContent = "–";
      dl.append(dt, dd);
      this.rows[key] = dd;
    }
    this.lastHeard = null;
    this.counterList = document.getElementById("counter-list");
    this.counterRows = {};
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
    this.set("armed", m.armed ? "ARMED" : "disarmed", m.armed ? "warnmsg" : "okmsg");
    const flags = Object.entries(m.aiding).filter(([, on]) => on).map(([k]) => k);
    this.set("aiding", flags.length ? flags.join(", ") : "none", flags.includes("flow") ? "okmsg" : "badmsg");
    const b = m.battery;
    this.set("battery", b ? `${b.voltage_v.toFixed(2)} V${b.remaining === null ? "" : `, ${Math.round(b.remaining * 100)} %`}` : "–");
    this.set("px4", fmtAge(m.link.px4_age_s), m.link.px4_age_s > 1 ? "badmsg" : "");
    this.set("radars", `${fmtAge(m.link.down_radar_age_s)} / ${fmtAge(m.link.front_radar_age_s)}`);
    this.set("profile", m.profile ? `${m.profile}${m.profile_modified ? " (modified)" : ""}` : "–",
      m.profile_modified ? "warnmsg" : "");
    this.set("recording", m.recording ? "on" : "off");
  }

  onAvoidance(m) {
    this.set("avoidance", `${m.action} (vx ${m.vx.toFixed(2)}, yaw ${m.yaw_rate.toFixed(2)})`);
  }

  onPose(m) {
    if (m.source !== "estimate") return;
    const [n, e, d] = m.position, [w, x, y, z] = m.q_wxyz;
    this.set("position", `${n.toFixed(2)} / ${e.toFixed(2)} / ${(-d).toFixed(2)}`);
    const roll = Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y));
    const pitch = Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x))));
    this.set("attitude", `${deg(roll).toFixed(1)} / ${deg(pitch).toFixed(1)} / ${deg(yawOf(m.q_wxyz)).toFixed(1)}`);
  }

  onFlow(m) {
    this.set("velocity", `${m.vx.toFixed(2)} / ${m.vy.toFixed(2)} (|v| ${Math.hypot(m.vx, m.vy).toFixed(2)})`);
  }

  onCounters(m) {
    for (const [k, v] of Object.entries(m.values)) {
      let dd = this.counterRows[k];
      if (!dd) {
        const dt = Object.assign(document.createElement("dt"), { textContent: k });
        dd = this.counterRows[k] = document.createElement("dd");
        this.counterList.append(dt, dd);
      }
      dd.textContent = String(v);
    }
  }

  onClient(m) {
    this.set("client", `received ${m.sent}, dropped ${m.dropped}, queued ${m.queued}`, m.dropped ? "badmsg" : "");
    this.rows.client.dataset.dropped = String(m.dropped);
  }
}
