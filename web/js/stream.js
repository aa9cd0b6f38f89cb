// The live telemetry stream of one vehicle: WebSocket with the token as subprotocol,
// reconnecting by itself with backoff. JSON frames are dispatched by `type`, binary frames
// are heatmaps (header layout in docs/protocol.md).
const HEADER = 44;
const KINDS = ["down_x", "down_y", "front"];

export function decodeHeatmap(buf) {
  const dv = new DataView(buf);
  if (buf.byteLength < HEADER || dv.getUint8(0) !== 0x42 || dv.getUint8(1) !== 0x48) return null;
  const rows = dv.getUint16(16, true), cols = dv.getUint16(18, true);
  if (buf.byteLength !== HEADER + rows * cols) return null;
  const f = (o) => dv.getFloat32(o, true);
  return {
    type: "heatmap", version: dv.getUint8(2), kind: KINDS[dv.getUint8(3)], frame: dv.getUint32(4, true),
    t: dv.getFloat64(8, true), rows, cols, valueRange: [f(20), f(24)], rowRange: [f(28), f(32)],
    colRange: [f(36), f(40)], pixels: new Uint8Array(buf, HEADER, rows * cols),
  };
}

export class VehicleStream {
  constructor(vehicleId, token, handlers, onLink) {
    this.vehicleId = vehicleId;
    this.token = token;
    this.handlers = handlers; // type -> [fn]
    this.onLink = onLink; // (state: "open" | "closed" | "auth", detail)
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
      setTimeout(() => !this.closed && this.connect(), this.delay);
      this.delay = Math.min(5000, this.delay * 2);
    };
  }

  close() {
    this.closed = true;
    this.ws.close();
  }
}
