// Acknowledge / resolve / snooze / note for one alert, and its audit trail.
import { api, items } from "./api.js";
import { h, clear, fmtTime, promptDialog, toast, severityBadge, statusBadge, put, add } from "./ui.js";

export const SNOOZE_CHOICES = [
  { value: "60", label: "1 hour" }, { value: "240", label: "4 hours" },
  { value: "720", label: "12 hours" }, { value: "1440", label: "24 hours" },
];

export function canAct(session) { return ["admin", "nurse"].includes(session.user.role); }

/** Buttons for an alert; `done` is called after a successful change. */
export function alertButtons(alert, session, done) {
  if (!canAct(session)) return null;
  const box = h("div", { class: "actions" });
  const run = async (fn, ok) => {
    try { await fn(); toast(ok, "ok"); await done(); } catch (e) { toast(`Could not change the alert: ${e.message}`, "error", 8000); }
  };
  if (alert.status === "open") {
    add(box, h("button", { type: "button", class: "small", dataset: { action: "acknowledge" }, onclick: async () => {
      const v = await promptDialog(`Acknowledge: ${alert.summary || alert.kind}`, [{ name: "note", label: "Note (optional)", type: "textarea" }], "Acknowledge");
      if (v) await run(() => api.acknowledge(alert.id, v.note), "Alert acknowledged");
    } }, "Acknowledge"));
  }
  if (alert.status !== "resolved") {
    add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "resolve" }, onclick: async () => {
      const v = await promptDialog(`Resolve: ${alert.summary || alert.kind}`, [{ name: "note", label: "Note (optional)", type: "textarea" }], "Resolve");
      if (v) await run(() => api.resolve(alert.id, v.note), "Alert resolved");
    } }, "Resolve"));
    add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "snooze" }, onclick: async () => {
      const v = await promptDialog(`Snooze ${alert.kind} alerts for this patient`, [
        { name: "minutes", label: "For", type: "select", options: SNOOZE_CHOICES, value: "60" },
        { name: "note", label: "Note (optional)", type: "textarea" }], "Snooze");
      if (v) {
        await run(() => api.snoozeAlert(alert.id, Number(v.minutes), v.note), `${alert.kind} alerts snoozed`);
      }
    } }, "Snooze"));
  }
  add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "note" }, onclick: async () => {
    const v = await promptDialog("Add a note", [
      { name: "note", label: "Note", type: "textarea", required: true },
      { name: "visibility", label: "Who may read it", type: "select", value: "staff",
        options: [{ value: "staff", label: "Staff only" }, { value: "relatives", label: "Staff and the patient's relatives" }] }], "Add note");
    if (v && v.note) await run(() => api.addNote(alert.id, v.note, v.visibility), "Note added");
  } }, "Add note"));
  return box;
}

/** A <details> that loads the audit trail when opened. */
export function auditTrail(alert) {
  const list = h("ol", { class: "audit" });
  const details = h("details", {}, h("summary", {}, "Audit trail"), list);
  details.addEventListener("toggle", async () => {
    if (!details.open) return;
    put(list, h("li", {}, "Loading…"));
    try {
      const rows = items(await api.audit(alert.id));
      put(list, rows.length ? rows.map(r => h("li", {},
        `${fmtTime(r.at)} — ${r.actor}: ${r.action}`,
        auditDetail(r.details))) : h("li", {}, "No changes recorded."));
    } catch (e) {
      put(list, h("li", { class: "error-text" }, `Audit trail unavailable: ${e.message}`));
    }
  });
  return details;
}

export function alertHeader(a) {
  return h("div", { class: "tile-row" }, severityBadge(a.severity), statusBadge(a.status),
    h("strong", {}, a.summary || a.kind), h("span", { class: "muted" }, `${a.kind} · ${fmtTime(a.start_at)}`));
}

export function alertWho(a) {
  const bits = [];
  if (a.acknowledged_by) bits.push(`acknowledged by ${a.acknowledged_by} ${fmtTime(a.acknowledged_at)}${a.acknowledge_note ? ` — “${a.acknowledge_note}”` : ""}`);
  if (a.resolved_by) bits.push(`resolved by ${a.resolved_by} ${fmtTime(a.resolved_at)}${a.resolve_note ? ` — “${a.resolve_note}”` : ""}`);
  return bits.length ? h("p", { class: "muted", style: "margin:.25rem 0 0" }, bits.join("; ")) : null;
}

function auditDetail(d) {
  if (!d) return "";
  const text = d.text || d.note;
  if (text) return ` — “${text}”`;
  if (d.until) return ` until ${fmtTime(d.until)}`;
  return "";
}
