// The live telemetry stream of one vehicle: WebSocket with the token as subprotocol,
// reconnecting by itself with backoff (and only while `mayReconnect()` resolves true, so a
// stale token is not retried against the station). JSON frames are dispatched by `type`, binary frames
// are heatmaps (header layout generated from the protocol: heatmap_frame.js).
import { HEATMAP_HEADER_BYTES, HEATMAP_KINDS, HEATMAP_MAGIC, HEATMAP_OFFSETS as O } from "./heatmap_frame.js";

export function decodeHeatmap(buf) {
  const dv = new DataView(buf);
  if (buf.byteLength < HEATMAP_HEADER_BYTES || dv.getUint8(O.magic) !== HEATMAP_MAGIC[0]
      || dv.getUint8(O.magic + 1) !== HEATMAP_MAGIC[1]) return null;
  const rows = dv.getUint16(O.rows, true), cols = dv.getUint16(O.cols, true);
  if (buf.byteLength !== HEATMAP_HEADER_BYTES + rows * cols) return null;
  const f = (name) => dv.getFloat32(O[name], true);
  return {
    type: "heatmap", version: dv.getUint8(O.version), kind: HEATMAP_KINDS[dv.getUint8(O.kind)],
    frame: dv.getUint32(O.frame, true), t: dv.getFloat64(O.t, true), rows, cols,
    valueRange: [f("value_lo"), f("value_hi")], rowRange: [f("row_lo"), f("row_hi")],
    colRange: [f("col_lo"), f("col_hi")], pixels: new Uint8Array(buf, HEATMAP_HEADER_BYTES, rows * cols),
  };
}

export class VehicleStream {
  constructor(vehicleId, token, handlers, onLink, mayReconnect = async () => true) {
    this.vehicleId = vehicleId;
    this.token = token;
    this.handlers = handlers; // type -> [fn]
    this.onLink = onLink; // (state: "open" | "closed" | "auth", detail)
    this.mayReconnect = mayReconnect;
    this.delay = 500;
    this.closed = false;
    this.received = 0;
    this.connect();
  }

  connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const url = `${proto}://${location.host}/api/vehicles/${encodeURIComponent(this.vehicleId)}/stream`;
    const ws = (this.ws = new WebSocket(url, ["bearer", this.token]));
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { this.delay = 500; this.onLink("open"); };
    ws.onmessage = (ev) => {
      this.received++;
      const msg = typeof ev.data === "string" ? JSON.parse(ev.data) : decodeHeatmap(ev.data);
      if (!msg) return;
      for (const fn of this.handlers[msg.type] || []) fn(msg);
      for (const fn of this.handlers["*"] || []) fn(msg);
    };
    ws.onclose = () => {
      if (this.closed) return;
      this.onLink("closed", this.delay);
      setTimeout(async () => {
        if (this.closed) return;
        let ok = false;
        try { ok = await this.mayReconnect(); } catch { ok = false; }
        if (!this.closed && ok) this.connect();
        else if (!this.closed) this.ws.onclose(); // not now: back off and ask again
      }, this.delay);
      this.delay = Math.min(5000, this.delay * 2);
    };
  }

  close() {
    this.closed = true;
    this.ws.close();
  }
}
