// Station recordings (rerun .rrd): start, stop, list, download, "open in rerun" (a share link
// that works without a token for 10 minutes, shown as the `rerun <url>` command to run, and
// copied to the clipboard where the browser allows); and the vehicle's onboard recording
// switch. Downloads go through fetch so the token stays in a header.
import { api, showResult } from "./api.js";

export class RecordingsPanel {
  constructor(vehicle) {
    this.vehicle = vehicle; // () => current vehicle id
    this.result = document.getElementById("rec-result");
    this.tbody = document.querySelector("#rec-list tbody");
    document.getElementById("rec-start").onclick = () => {
      const name = document.getElementById("rec-name").value.trim() || null;
      showResult(this.result, api("POST", "/api/recordings/start", { name }), (r) => `recording ${r.name}`).then(() => this.refresh(), () => {});
    };
    document.getElementById("rec-stop").onclick = () =>
      showResult(this.result, api("POST", "/api/recordings/stop"), (r) => (r.name ? `stopped ${r.name}` : "nothing was recording")).then(() => this.refresh(), () => {});
    const onboard = document.getElementById("onboard-rec");
    onboard.onchange = () =>
      showResult(this.result, api("POST", `/api/vehicles/${this.vehicle()}/recording`, { on: onboard.checked }), () => `onboard recording ${onboard.checked ? "on" : "off"}`).catch(() => {});
    this.refresh(); // then every 6 s from the dashboard's poll, while the token is good
  }

  async refresh() {
    let list;
    try { list = await api("GET", "/api/recordings"); } catch { return; }
    this.tbody.replaceChildren(...list.recordings.map((r) => {
      const tr = document.createElement("tr");
      const btn = document.createElement("button");
      btn.textContent = "download";
      btn.onclick = () => this.download(r.name);
      const rerun = document.createElement("button");
      rerun.textContent = "open in rerun";
      rerun.className = "rerun";
      rerun.onclick = () => this.share(r.name);
      tr.dataset.name = r.name;
      tr.append(cell(r.name + (r.active ? " (recording)" : "")), cell(`${(r.size_bytes / 1024).toFixed(1)} kB`), cellOf(btn, rerun));
      return tr;
    }));
  }

  async share(name) {
    let link;
    try { link = await api("POST", `/api/recordings/${encodeURIComponent(name)}/share`); } catch (e) {
      this.result.className = "badmsg";
      this.result.textContent = `error ${e.status || ""}: ${e.message}`;
      return;
    }
    const command = `rerun ${location.origin}${link.url}`;
    const out = document.getElementById("rec-rerun");
    out.textContent = command;
    out.dataset.url = link.url;
    this.result.className = "okmsg";
    this.result.textContent = `run this where the rerun viewer is (the link works for ${Math.round(link.expires_s / 60)} min):`;
    try { await navigator.clipboard.writeText(command); this.result.textContent += " (copied)"; } catch { /* no clipboard here: select the text */ }
  }

  async download(name) {
    const blob = await api("GET", `/api/recordings/${encodeURIComponent(name)}/file`);
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = `${name}.rrd`;
    a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  }
}

const cell = (text) => { const td = document.createElement("td"); td.textContent = text; return td; };
const cellOf = (...els) => { const td = document.createElement("td"); td.append(...els); return td; };
