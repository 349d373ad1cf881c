// DOM helpers shared by every panel: query, build an element, format a number or a time, fill a select.

export const $ = (sel, root) => (root || document).querySelector(sel);

export const el = (tag, attrs, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null) e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k instanceof Node ? k : document.createTextNode(k ?? ""));
  return e;
};

export const fmt = (v, digits = 3) => (v == null || Number.isNaN(v) ? "—" : Number(v).toFixed(digits));

export const when = (ms) => (ms ? new Date(ms).toLocaleString() : "—");

/// Replace a select's options: each value is `value` or `[value, label]`.
export function fillSelect(sel, values, chosen) {
  sel.innerHTML = "";
  for (const v of values) {
    const [value, label] = Array.isArray(v) ? v : [v, v];
    sel.append(el("option", { value }, label));
  }
  if (chosen !== undefined) sel.value = chosen;
}
