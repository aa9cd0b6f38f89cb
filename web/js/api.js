// REST client: every call carries the token in the Authorization header (never in a URL).
// A 401 calls the hook set with onAuthLost (the dashboard then stops and asks for a token).
const KEY = "batmobility.token";
let authLost = () => {};

export const onAuthLost = (fn) => { authLost = fn; };

// The station prints http://host:port/#token=...; fragments are never sent to a server.
// True when the fragment held a token (now in localStorage, gone from the address bar).
export function takeTokenFromFragment() {
  const m = location.hash.match(/(?:^#|&)token=([^&]+)/);
  if (!m) return false;
  localStorage.setItem(KEY, decodeURIComponent(m[1]));
  history.replaceState(null, "", location.pathname + location.search);
  return true;
}

export const token = () => localStorage.getItem(KEY);
export const setToken = (t) => localStorage.setItem(KEY, t);
export const forgetToken = () => localStorage.removeItem(KEY);

export class ApiError extends Error {
  constructor(status, detail) {
    super(Array.isArray(detail) ? detail.map((d) => (d.msg ? `${d.loc.join(".")}: ${d.msg}` : d)).join("; ") : String(detail));
    this.status = status;
    this.problems = Array.isArray(detail) ? detail.map((d) => (d.msg ? `${d.loc.join(".")}: ${d.msg}` : String(d))) : [String(detail)];
  }
}

export async function api(method, path, body) {
  const headers = { Authorization: `Bearer ${token()}` };
  const init = { method, headers };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const r = await fetch(path, init);
  if (r.status === 401) authLost();
  if (r.status === 204) return null;
  const ct = r.headers.get("content-type") || "";
  const data = ct.includes("json") ? await r.json() : await r.blob();
  if (!r.ok) throw new ApiError(r.status, data && data.detail !== undefined ? data.detail : r.statusText);
  return data;
}

// Show an ack (or an error) in a status line: "ok" or the vehicle's reason.
export function showResult(el, promise, okText = (ack) => "ok") {
  el.className = "";
  el.textContent = "…";
  return promise.then(
    (ack) => {
      const good = !ack || ack.ok !== false;
      el.className = good ? "okmsg" : "badmsg";
      el.textContent = good ? okText(ack) : `refused: ${ack.reason}`;
      return ack;
    },
    (err) => {
      el.className = "badmsg";
      el.textContent = `error ${err.status || ""}: ${err.message}`;
      throw err;
    },
  );
}
