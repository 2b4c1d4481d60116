// The admin forms (boards, patients, users): a modal dialog that stays open
// until the server accepts what was typed.  Each problem is said beside its
// field in plain words ("Radio ID must be 0 or more"), checked in the browser
// first where the rule is known (blank, a number outside its range, a time
// zone not in the list) and otherwise taken from the API's 422 problem, whose
// errors name the field and carry its limits (ctx).  A problem that belongs to
// no field (a serial number taken, the server away) is said above the buttons.
// What was typed is never lost: only Cancel or a saved form closes the dialog.
import { h } from "./ui.js";

let dialogs = 0;

/** Every IANA time zone the browser knows, with UTC (Chromium lists only canonical names). */
export function timeZones() {
  const zones = typeof Intl.supportedValuesOf === "function" ? Intl.supportedValuesOf("timeZone") : [];
  return [...new Set([...zones, "UTC"])].sort();
}

/** The browser's zone, the usual default for a new patient. */
export function browserZone() {
  return Intl.DateTimeFormat().resolvedOptions().timeZone || "UTC";
}

/**
 * What the zone field's text means: the zone itself when it is one (any case), the one zone whose city it
 * names ("berlin", "new york"), else {suggestions} of up to three zones that contain it.
 */
export function matchZone(text, zones) {
  const typed = text.trim();
  if (!typed) return { zone: null, suggestions: [] };
  const folded = typed.toLowerCase().replace(/\s+/g, "_");
  const exact = zones.find(z => z.toLowerCase() === folded);
  if (exact) return { zone: exact, suggestions: [] };
  const byCity = zones.filter(z => z.toLowerCase().split("/").pop() === folded);
  if (byCity.length === 1) return { zone: byCity[0], suggestions: [] };
  return { zone: null, suggestions: zones.filter(z => z.toLowerCase().includes(folded)).slice(0, 3) };
}

const capital = s => s.charAt(0).toUpperCase() + s.slice(1);
const sentence = s => { const t = capital(String(s).trim()); return /[.!?]$/.test(t) ? t : `${t}.`; };
const fmt = x => Number(x).toLocaleString(undefined, { maximumFractionDigits: 6 });

/** How a field is named in a sentence: its `words`, else its label without the parenthesis. */
function words(field) {
  return field.words || String(field.label).replace(/\s*[(,].*$/, "");
}

/** A pydantic error of the API's problem ({loc, msg, type, ctx}) in words, for the field it names. */
export function problemWords(error, field) {
  const name = field ? words(field) : "This value";
  const ctx = error.ctx || {};
  switch (error.type) {
    case "missing": return `Enter ${name.toLowerCase()}.`;
    case "greater_than_equal": return `${name} must be ${fmt(ctx.ge)} or more.`;
    case "greater_than": return `${name} must be more than ${fmt(ctx.gt)}.`;
    case "less_than_equal": return `${name} must be ${fmt(ctx.le)} or less.`;
    case "less_than": return `${name} must be less than ${fmt(ctx.lt)}.`;
    case "string_too_long": return `${name} can be at most ${ctx.max_length} characters long.`;
    case "string_too_short": return ctx.min_length === 1 ? `Enter ${name.toLowerCase()}.` : `${name} needs at least ${ctx.min_length} characters.`;
    case "int_type": case "int_parsing": case "int_from_float": return `${name} must be a whole number.`;
    case "float_type": case "float_parsing": case "finite_number": return `${name} must be a number.`;
    case "enum": case "literal_error": return `Choose ${name.toLowerCase()} from the list.`;
    default: return sentence(String(error.msg || "is not valid").replace(/^(Value|Assertion) error,\s*/, ""));
  }
}

/** The browser's own check of one field's text: the problem in words, or null. */
function check(field, raw, zones) {
  const text = String(raw ?? "").trim();
  const name = words(field);
  if (!text) return field.required ? (field.requiredText || `Enter ${name.toLowerCase()}.`) : null;
  if (field.type === "number") {
    const x = Number(text);
    if (!Number.isFinite(x)) return `${name} must be a number.`;
    if (field.integer && !Number.isInteger(x)) return `${name} must be a whole number.`;
    if (field.min !== undefined && x < field.min) return `${name} must be ${fmt(field.min)} or more.`;
    if (field.max !== undefined && x > field.max) return `${name} must be ${fmt(field.max)} or less.`;
  }
  if (field.type === "zone" && !matchZone(text, zones).zone) {
    const { suggestions } = matchZone(text, zones);
    return `Choose a time zone from the list (type a city, e.g. Berlin)${suggestions.length ? `: did you mean ${suggestions.join(", ")}?` : "."}`;
  }
  return null;
}

/** The value the API gets: numbers as numbers (null when left empty), zones by their IANA name, text as typed. */
function value(field, raw, zones) {
  const text = String(raw ?? "");
  if (field.type === "number") return text.trim() === "" ? null : Number(text);
  if (field.type === "zone") return matchZone(text, zones).zone;
  return text;
}

/**
 * Open the form.  `fields`: [{name, label, type: "text" | "number" | "password" | "select" | "zone", value,
 * required, requiredText, words, hint, min, max, step, integer, options: [{value, label}], shownWhen(values)}].
 * `submit(values)` sends them; when it throws an ApiError the form shows the problems and stays open.
 * Resolves with what `submit` returned, or null when cancelled.
 */
export function formDialog({ title, fields, submitLabel = "Save", intro = null, submit }) {
  const id = `form-${++dialogs}`;
  // A stored zone the browser does not list (an alias such as US/Eastern) stays acceptable as it is.
  const zones = fields.some(f => f.type === "zone") ? [...new Set([...timeZones(), ...fields.filter(f => f.type === "zone" && f.value).map(f => f.value)])] : [];
  return new Promise(resolve => {
    const rows = new Map();
    const summary = h("p", { class: "form-problem", id: `${id}-problem`, role: "alert", hidden: true });
    const submitButton = h("button", { type: "submit" }, submitLabel);
    for (const f of fields) {
      const fid = `${id}-${f.name}`;
      const problem = h("p", { class: "field-problem", id: `${fid}-problem`, hidden: true });
      const hint = f.hint ? h("p", { class: "field-hint", id: `${fid}-hint` }, f.hint) : null;
      const described = [hint ? `${fid}-hint` : null, `${fid}-problem`].filter(Boolean).join(" ");
      const common = { id: fid, name: f.name, "aria-describedby": described, "aria-required": f.required ? "true" : null };
      let control;
      let list = null;
      if (f.type === "select") {
        control = h("select", common, f.options.map(o => h("option", { value: o.value, selected: String(o.value) === String(f.value) }, o.label)));
      } else if (f.type === "zone") {
        list = h("datalist", { id: `${fid}-zones` }, zones.map(z => h("option", { value: z })));
        control = h("input", { ...common, type: "text", list: `${fid}-zones`, value: f.value ?? "", autocomplete: "off", spellcheck: "false" });
      } else {
        const number = f.type === "number";
        control = h("input", {
          ...common, type: f.type || "text", value: f.value ?? "",
          inputmode: number ? (f.integer ? "numeric" : "decimal") : null,
          min: number ? f.min : null, max: number ? f.max : null, step: number ? (f.step ?? (f.integer ? 1 : "any")) : null,
          autocomplete: f.autocomplete || (f.type === "password" ? "new-password" : null),
        });
      }
      const row = h("div", { class: "form-row", dataset: { field: f.name } }, h("label", { for: fid }, f.label), control, list, hint, problem);
      rows.set(f.name, { field: f, row, control, problem });
    }
    const form = h("form", { class: "dialog-form admin-form", novalidate: true, "aria-describedby": `${id}-problem` },
      h("h2", { id: `${id}-title` }, title),
      intro ? h("p", { class: "dialog-intro" }, intro) : null,
      [...rows.values()].map(r => r.row),
      summary,
      h("div", { class: "dialog-actions" },
        h("button", { type: "button", class: "secondary", onclick: () => dlg.close() }, "Cancel"),
        submitButton));
    const dlg = h("dialog", { class: "dialog", "aria-labelledby": `${id}-title` }, form);

    let done = false;
    const raw = () => Object.fromEntries([...rows].map(([name, r]) => [name, r.control.value]));
    const shown = values => [...rows.values()].filter(r => !r.field.shownWhen || r.field.shownWhen(values));
    function relayout() {
      const values = raw();
      for (const r of rows.values()) r.row.hidden = !shown(values).includes(r);
    }
    function say(r, text) {
      r.problem.hidden = !text;
      r.problem.textContent = text || "";
      if (text) r.control.setAttribute("aria-invalid", "true"); else r.control.removeAttribute("aria-invalid");
    }
    function sayForm(text) {
      summary.hidden = !text;
      summary.textContent = text || "";
    }
    function focusFirstProblem() {
      const first = [...rows.values()].find(r => !r.problem.hidden && !r.row.hidden);
      if (first) first.control.focus();
    }
    /** The API's problem: each error beside its field; the rest (or a problem without errors) above the buttons. */
    function showProblem(e) {
      const errors = (e.problem && Array.isArray(e.problem.errors)) ? e.problem.errors : [];
      const loose = [];
      for (const err of errors) {
        const name = Array.isArray(err.loc) ? err.loc[err.loc.length - 1] : null;
        const r = rows.get(name);
        if (r && !r.row.hidden) say(r, problemWords(err, r.field));
        else loose.push(problemWords(err, r ? r.field : null));
      }
      if (!errors.length) loose.push(e.status === 0 ? "The server did not answer: nothing was saved. Check the network and try again." : sentence(e.message));
      sayForm(loose.length ? loose.join(" ") : (errors.length ? "Nothing was saved: change what is marked and try again." : null));
      focusFirstProblem();
    }

    form.addEventListener("input", ev => {
      const r = [...rows.values()].find(x => x.control === ev.target);
      if (r && !r.problem.hidden) say(r, null);  // the marked field is being corrected
      relayout();
    });
    form.addEventListener("submit", async ev => {
      ev.preventDefault();
      sayForm(null);
      const typed = raw();
      const visible = shown(typed);
      let bad = false;
      for (const r of rows.values()) {
        const problem = visible.includes(r) ? check(r.field, typed[r.field.name], zones) : null;
        say(r, problem);
        bad = bad || !!problem;
      }
      if (bad) { focusFirstProblem(); return; }
      const values = Object.fromEntries(visible.map(r => [r.field.name, value(r.field, typed[r.field.name], zones)]));
      submitButton.disabled = true;
      dlg.setAttribute("aria-busy", "true");
      try {
        const result = await submit(values);
        done = true;
        dlg.close();
        resolve(result ?? true);
      } catch (e) {
        showProblem(e);
      } finally {
        submitButton.disabled = false;
        dlg.removeAttribute("aria-busy");
      }
    });
    dlg.addEventListener("close", () => { dlg.remove(); if (!done) resolve(null); });
    document.body.append(dlg);
    relayout();
    dlg.showModal();
    const first = form.querySelector("input,select");
    if (first) first.focus();
  });
}
