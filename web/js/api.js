// The API's fetch wrapper: JSON in and out, a 401 opens the login dialog, an error carries the
// API's message, its field errors and the status.
import { $ } from "./dom.js";

export async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  if (r.status === 401) {
    $("#login").showModal();
    throw new Error("this rig needs its token");
  }
  const text = await r.text();
  let json = null;
  try { json = text ? JSON.parse(text) : null; } catch (_) { /* not JSON */ }
  if (!r.ok) {
    const err = new Error((json && json.error) || `${r.status} ${r.statusText}`);
    err.fields = (json && json.fields) || [];
    err.status = r.status;
    throw err;
  }
  return json;
}
