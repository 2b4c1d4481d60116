// Small DOM and formatting helpers shared by the views.  Every time is
// written in the screen's zone (zone.js: the patient's on a patient page, else
// the site's), which the zone note names once; fmtZoned names any other zone.
import { currentZone, knownZone, zoneLabel } from "./zone.js";

/** Create an element: h("button", {class: "x", onclick: f}, "text", child, ...). */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "html") el.innerHTML = v;
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, v);
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

/** Replace the children of el (arrays flattened, null skipped). */
export function put(el, ...children) {
  clear(el);
  append(el, children);
  return el;
}

/** Append children (arrays flattened, null skipped). */
export function add(el, ...children) {
  append(el, children);
  return el;
}

export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

export const SEVERITY_ORDER = { critical: 3, warning: 2, info: 1 };
export const PATTERNS = ["direct", "pacing", "lapping", "random", "unknown"];

export function parseTime(t) {
  if (t === null || t === undefined || t === "") return null;
  if (t instanceof Date) return t;
  if (typeof t === "number") return new Date(t * 1000);
  return new Date(t);
}

/** Date and time in the screen's zone ("24/12/2026, 22:07" by the browser's locale). */
export function fmtTime(t, opts = {}) {
  const d = parseTime(t);
  if (!d || isNaN(d)) return "—";
  return d.toLocaleString(undefined, { dateStyle: opts.date === false ? undefined : "short", timeStyle: "short", timeZone: currentZone(), ...opts.intl });
}

/** Clock time in the screen's zone ("22:07"). */
export function fmtClock(t) {
  const d = parseTime(t);
  if (!d || isNaN(d)) return "—";
  return d.toLocaleTimeString(undefined, { hour: "2-digit", minute: "2-digit", timeZone: currentZone() });
}

/** "3 min ago", "2 h 5 min ago", then the date and time. */
export function fmtAgo(t, now = Date.now()) {
  const d = parseTime(t);
  if (!d || isNaN(d)) return "never";
  // In fmtDuration's words, so "1 h 30 min ago" and "unacknowledged for 1 h 30 min" agree.
  const s = Math.max(0, (now - d.getTime()) / 1000);
  if (s < 60) return "just now";
  if (s < 86400) return `${fmtDuration(s)} ago`;
  return fmtTime(d);
}

const numberFormats = new Map();  // digits → formatter: a week's bout labels would build one per number

export function fmtNum(x, digits = 0) {
  if (x === null || x === undefined || Number.isNaN(x)) return "—";
  if (!numberFormats.has(digits)) {
    numberFormats.set(digits, new Intl.NumberFormat(undefined, { maximumFractionDigits: digits, minimumFractionDigits: digits }));
  }
  return numberFormats.get(digits).format(Number(x));
}

export function iso(d) {
  return parseTime(d).toISOString();
}

/**
 * Now, rounded up to the next full minute: ranges "up to now" built from it
 * are the same URL for every screen during that minute, so the server's
 * polling cache answers them all (bins after now are simply empty).
 */
export function nowOnMinuteGrid(now = Date.now()) {
  return new Date(Math.ceil(now / 60000) * 60000);
}

/** A short-lived message in the toast area (role=status, read by screen readers). */
export function toast(message, kind = "info", ms = 5000) {
  const area = document.getElementById("toasts");
  if (!area) return;
  const el = h("div", { class: `toast toast-${kind}`, role: kind === "error" ? "alert" : "status" }, message);
  add(area, el);
  setTimeout(() => el.remove(), ms);
}

/** Empty / error / loading states, consistent across the views. */
export function state(kind, title, detail, action) {
  return h("div", { class: `state state-${kind}`, role: kind === "error" ? "alert" : "status" },
    h("p", { class: "state-title" }, title),
    detail ? h("p", { class: "state-detail" }, detail) : null,
    action || null);
}

export function loading(what = "Loading…") {
  return h("div", { class: "state state-loading", role: "status", "aria-live": "polite" }, h("span", { class: "spinner", "aria-hidden": "true" }), what);
}

export const SEVERITY_WORDS = { critical: "Critical", warning: "Warning", info: "Info" };

// Three shapes as well as three colours, so severity never rests on colour alone.
const SEVERITY_SHAPES = {
  critical: "M5 1h6l4 4v6l-4 4H5l-4-4V5z",
  warning: "M8 1l7.5 14h-15z",
  info: "M8 1a7 7 0 1 0 0.01 0z",
};
const SEVERITY_MARKS = { critical: "!", warning: "!", info: "i" };

/** The severity's icon (octagon, triangle, circle), decorative: the word always goes with it. */
export function severityIcon(sev) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", "0 0 16 16");
  svg.setAttribute("class", `sev-icon sev-icon-${sev}`);
  svg.setAttribute("aria-hidden", "true");
  const shape = document.createElementNS(ns, "path");
  shape.setAttribute("d", SEVERITY_SHAPES[sev] || SEVERITY_SHAPES.info);
  const mark = document.createElementNS(ns, "text");
  mark.setAttribute("x", "8");
  mark.setAttribute("y", sev === "warning" ? "13.5" : "12");
  mark.setAttribute("text-anchor", "middle");
  mark.textContent = SEVERITY_MARKS[sev] || "i";
  add(svg, shape, mark);
  return svg;
}

/** A severity badge: colour, icon and the word, never colour alone. */
export function severityBadge(sev, count) {
  const label = count === undefined ? sev : `${count} ${sev}`;
  return h("span", { class: `badge sev-${sev}`, title: `${sev} alerts` }, severityIcon(sev), label);
}

export function statusBadge(status) {
  return h("span", { class: `badge status-${status}` }, status);
}

/**
 * A clock time in a patient's zone ("22:37"; "24 Dec, 22:37" unless it is today there); a zone other than
 * the screen's is named in its one form ("22:37 in UTC"), the screen's zone is named once by the zone note.
 */
export function fmtZoned(t, timeZone) {
  const d = parseTime(t);
  if (!d || isNaN(d)) return "—";
  const zone = knownZone(timeZone || currentZone());
  const day = x => zonedFormat(zone, "day").format(x);
  const text = zonedFormat(zone, day(d) === day(new Date()) ? "clock" : "dated").format(d);
  return zone === currentZone() ? text : `${text} in ${zoneLabel(zone, d)}`;
}

const ZONED_OPTIONS = {
  day: ["en-CA", {}],
  clock: [undefined, { hour: "2-digit", minute: "2-digit" }],
  dated: [undefined, { hour: "2-digit", minute: "2-digit", day: "numeric", month: "short" }],
};
const zonedFormats = new Map();  // a page writes hundreds of times: one formatter per zone and form, not per time

function zonedFormat(zone, form) {
  const key = `${zone}/${form}`;
  if (!zonedFormats.has(key)) {
    const [locale, opts] = ZONED_OPTIONS[form];
    zonedFormats.set(key, new Intl.DateTimeFormat(locale, { ...opts, timeZone: zone }));
  }
  return zonedFormats.get(key);
}

/** A duration in words: "less than a minute", "4 min", "2 h 5 min". */
export function fmtDuration(seconds) {
  const m = Math.floor(Math.max(0, seconds) / 60);
  if (m < 1) return "less than a minute";
  if (m < 60) return `${m} min`;
  return `${Math.floor(m / 60)} h${m % 60 ? ` ${m % 60} min` : ""}`;
}

/** Inline SVG sparkline of [t, v] points (fast: no plotly on the overview). */
export function sparkline(points, { width = 220, height = 40, max = null, label = "speed, last 24 h" } = {}) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  svg.setAttribute("class", "sparkline");
  svg.setAttribute("preserveAspectRatio", "none");
  svg.setAttribute("role", "img");
  svg.setAttribute("aria-label", label);
  const valid = points.filter(p => p[1] !== null && p[1] !== undefined);
  if (!valid.length) {
    const t = document.createElementNS(ns, "text");
    t.setAttribute("x", width / 2); t.setAttribute("y", height / 2 + 4);
    t.setAttribute("text-anchor", "middle"); t.setAttribute("class", "sparkline-empty");
    t.textContent = "no data in the last 24 h";
    add(svg, t);
    return svg;
  }
  const t0 = points[0][0], t1 = points[points.length - 1][0];
  const span = Math.max(1, t1 - t0);
  const vmax = max || Math.max(0.2, ...valid.map(p => p[1]));
  let d = "", pen = false;
  for (const [t, v] of points) {
    if (v === null || v === undefined) { pen = false; continue; }
    const x = ((t - t0) / span) * width;
    const y = height - 2 - (v / vmax) * (height - 4);
    d += `${pen ? "L" : "M"}${x.toFixed(1)},${y.toFixed(1)}`;
    pen = true;
  }
  const path = document.createElementNS(ns, "path");
  path.setAttribute("d", d);
  path.setAttribute("vector-effect", "non-scaling-stroke");
  add(svg, path);
  // A value with no neighbour draws no line: the first 15 minutes of a board would look like no data.
  const missing = i => i < 0 || i >= points.length || points[i][1] === null || points[i][1] === undefined;
  points.forEach(([t, v], i) => {
    if (missing(i) || !missing(i - 1) || !missing(i + 1)) return;
    const dot = document.createElementNS(ns, "circle");
    dot.setAttribute("cx", (((t - t0) / span) * width).toFixed(1));
    dot.setAttribute("cy", (height - 2 - (v / vmax) * (height - 4)).toFixed(1));
    dot.setAttribute("r", "2");
    dot.setAttribute("class", "sparkline-dot");
    add(svg, dot);
  });
  return svg;
}

/**
 * A modal dialog with a form (an optional intro paragraph first); resolves with the form's values or null.
 * A field with `required` must not be left blank (spaces count as blank): the dialog stays open and says
 * under the field what to enter (`requiredText`, or "Enter …" from its label), keeping what was typed.
 */
export function promptDialog(title, fields, submitLabel = "Save", intro = null) {
  return new Promise(resolve => {
    const errors = new Map(fields.filter(f => f.required).map(f => [f.name, h("p", { class: "field-error", id: `error-${f.name}`, role: "alert", hidden: true })]));
    const control = f => f.type === "select"
      ? h("select", { name: f.name }, f.options.map(o => h("option", { value: o.value, selected: o.value === f.value }, o.label)))
      : f.type === "textarea"
        ? h("textarea", { name: f.name, rows: 3, "aria-required": f.required ? "true" : null, "aria-describedby": f.required ? `error-${f.name}` : null }, f.value || "")
        : h("input", { name: f.name, type: f.type || "text", value: f.value ?? "", "aria-required": f.required ? "true" : null, "aria-describedby": f.required ? `error-${f.name}` : null });
    const form = h("form", { method: "dialog", class: "dialog-form", novalidate: true },
      h("h2", {}, title),
      intro ? h("p", { class: "dialog-intro" }, intro) : null,
      fields.map(f => f.type === "radio"
        ? h("fieldset", { class: "choices" }, h("legend", {}, f.label), f.options.map(o => h("label", {},
          h("input", { type: "radio", name: f.name, value: o.value, checked: o.value === f.value }), o.label)))
        : [h("label", {}, f.label, control(f)), errors.get(f.name) || null]),
      h("div", { class: "dialog-actions" },
        h("button", { type: "button", class: "secondary", value: "cancel", onclick: () => { dlg.close(); } }, "Cancel"),
        h("button", { type: "submit", value: "ok" }, submitLabel)));
    const dlg = h("dialog", { class: "dialog", "aria-label": title }, form);
    let result = null;
    form.addEventListener("submit", ev => {
      ev.preventDefault();
      const values = Object.fromEntries(new FormData(form).entries());
      let first = null;
      for (const f of fields.filter(x => x.required)) {
        const blank = !String(values[f.name] ?? "").trim();
        const el = form.elements[f.name];
        const msg = errors.get(f.name);
        msg.hidden = !blank;
        msg.textContent = blank ? (f.requiredText || `Enter ${String(f.label).replace(/\s*\(.*\)$/, "").toLowerCase()}.`) : "";
        if (blank) el.setAttribute("aria-invalid", "true"); else el.removeAttribute("aria-invalid");
        if (blank && !first) first = el;
      }
      if (first) { first.focus(); return; }
      result = values;
      dlg.close();
    });
    dlg.addEventListener("close", () => { dlg.remove(); resolve(result); });
    document.body.append(dlg);
    dlg.showModal();
    const first = form.querySelector("input,select,textarea");
    if (first) first.focus();
  });
}

export function downloadLink(href, label) {
  return h("a", { href, class: "button secondary small", download: "" }, label);
}
