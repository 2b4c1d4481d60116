// Acknowledge / resolve / snooze / note for one alert, how it is shown
// (header, outcome line, status badge) and its details with the audit trail.
import { api, items } from "./api.js";
import { h, promptDialog, toast, severityBadge, put, add } from "./ui.js";
import { alertHeadline, alertTime, alertWho, escalationText, evidenceRows, kindLabel, openTimes, snoozeText, snoozedForStaff, SCOPE_LABELS } from "./alert-text.js";

export const SNOOZE_CHOICES = [
  { value: "60", label: "1 hour" }, { value: "240", label: "4 hours" },
  { value: "720", label: "12 hours" }, { value: "1440", label: "24 hours" },
];

const SCOPE_CHOICES = [
  { value: "staff", label: "Staff alarms: no sound, title count or desktop notification for staff (it stays listed as snoozed); relatives are still notified" },
  { value: "relatives", label: "Relatives' notifications: relatives are not notified; staff alarms go on" },
  { value: "both", label: "Both: staff alarms and relatives' notifications" },
];

const AUDIT_WORDS = {
  created: "raised", updated: "updated", acknowledged: "acknowledged", resolved: "resolved", withdrawn: "withdrawn",
  snoozed: "snoozed", escalated: "escalated", note: "added a note",
};

export function canAct(session) { return ["admin", "nurse"].includes(session.user.role); }

async function run(fn, ok, done) {
  try { await fn(); toast(ok, "ok"); await done(); } catch (e) { toast(`Could not change the alert: ${e.message}`, "error", 8000); }
}

/** The Acknowledge button of an open alert (a note is optional); `done` runs after success. */
export function acknowledgeButton(alert, done) {
  return h("button", { type: "button", class: "small", dataset: { action: "acknowledge" }, onclick: async () => {
    const v = await promptDialog(`Acknowledge: ${alertHeadline(alert)}`, [{ name: "note", label: "Note (optional)", type: "textarea" }], "Acknowledge");
    if (v) await run(() => api.acknowledge(alert.id, v.note), "Alert acknowledged", done);
  } }, "Acknowledge");
}

/** Buttons for an alert; `done` is called after a successful change. */
export function alertButtons(alert, session, done) {
  if (!canAct(session)) return null;
  const box = h("div", { class: "actions" });
  if (alert.status === "open") add(box, acknowledgeButton(alert, done));
  if (alert.status !== "resolved") {
    add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "resolve" }, onclick: async () => {
      const v = await promptDialog(`Resolve: ${alertHeadline(alert)}`, [{ name: "note", label: "Note (optional)", type: "textarea" }], "Resolve");
      if (v) await run(() => api.resolve(alert.id, v.note), "Alert resolved", done);
    } }, "Resolve"));
    add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "snooze" }, onclick: () => snoozeDialog(alert, done) }, "Snooze"));
  }
  add(box, h("button", { type: "button", class: "small secondary", dataset: { action: "note" }, onclick: async () => {
    const v = await promptDialog("Add a note", [
      { name: "note", label: "Note", type: "textarea", required: true,
        requiredText: "Type the note first: what you saw or did, e.g. “Helped her back to bed, no injury”." },
      { name: "visibility", label: "Who may read it", type: "select", value: "staff",
        options: [{ value: "staff", label: "Staff only" }, { value: "relatives", label: "Staff and the patient's relatives" }] }], "Add note");
    if (v) await run(() => api.addNote(alert.id, v.note.trim(), v.visibility), "Note added", done);
  } }, "Add note"));
  return box;
}

async function snoozeDialog(alert, done) {
  const kind = kindLabel(alert.kind);
  const v = await promptDialog(`Snooze “${kind}” alerts for ${alertWho(alert)}`, [
    { name: "minutes", label: "For", type: "select", options: SNOOZE_CHOICES, value: "60" },
    { name: "scope", label: "What it silences", type: "radio", options: SCOPE_CHOICES, value: "staff" },
    { name: "note", label: "Note (optional)", type: "textarea" }], "Snooze",
  `A snooze silences this and new “${kind}” alerts of this patient for the time you choose. Other kinds of alert, and other patients, still sound.`);
  if (!v) return;
  const scope = v.scope || "staff";
  await run(() => api.snoozeAlert(alert.id, Number(v.minutes), v.note, scope), `${kind} alerts snoozed (${SCOPE_LABELS[scope]})`, done);
}

/** open / acknowledged / snoozed / resolved, each with its own look (data-status keeps the API's status). */
export function alertStatusBadge(a) {
  const shown = a.status === "open" && snoozedForStaff(a) ? "snoozed" : a.status;
  return h("span", { class: `badge status-${shown}` }, shown === "acknowledged" ? "✓ acknowledged" : shown);
}

/** The class of a list item or row: how an alert looks depends on whether anyone answered it. */
export function alertLook(a) {
  if (a.status === "open") return snoozedForStaff(a) ? "alert-snoozed" : `alert-open alert-open-${a.severity}`;
  return `alert-${a.status}`;
}

export function alertHeader(a) {
  return h("div", { class: "tile-row" }, severityBadge(a.severity), alertStatusBadge(a),
    h("strong", {}, alertHeadline(a)), h("span", { class: "muted" }, openTimes(a)));
}

/** Who answered it and when, the snooze and any escalation, in one line (or null). */
export function alertOutcome(a) {
  const bits = [];
  const escalation = escalationText(a);
  if (escalation && a.status === "open") bits.push(escalation);
  const snooze = snoozeText(a);
  if (snooze && a.status !== "resolved") bits.push(snooze);
  if (a.acknowledged_at) bits.push(`acknowledged by ${a.acknowledged_by_name} at ${alertTime(a.acknowledged_at, a)}${a.acknowledge_note ? ` — “${a.acknowledge_note}”` : ""}`);
  if (a.resolved_at) bits.push(`resolved by ${a.resolved_by} at ${alertTime(a.resolved_at, a)}${a.resolve_note ? ` — “${a.resolve_note}”` : ""}`);
  return bits.length ? h("p", { class: "alert-outcome" }, bits.join("; ")) : null;
}

/** A <details> with the rule's summary and numbers, and the audit trail (loaded when opened). */
export function alertDetails(a) {
  const list = h("ol", { class: "audit" });
  const details = h("details", { class: "alert-details" }, h("summary", {}, "Details and audit trail"),
    h("p", {}, a.summary),
    h("dl", { class: "kv" },
      h("dt", {}, "Kind"), h("dd", {}, kindLabel(a.kind)),
      h("dt", {}, "Started"), h("dd", {}, alertTime(a.start_at, a)),
      evidenceRows(a).map(([label, value]) => [h("dt", {}, label), h("dd", {}, value)])),
    h("h3", {}, "Audit trail"), list);
  details.addEventListener("toggle", async () => {
    if (!details.open) return;
    put(list, h("li", {}, "Loading…"));
    try {
      const rows = items(await api.audit(a.id));
      put(list, rows.length ? rows.map(r => h("li", {},
        `${alertTime(r.at, a)} — ${r.actor_name}: ${AUDIT_WORDS[r.action] || kindLabel(r.action)}`,
        auditDetail(r.details, a))) : h("li", {}, "No changes recorded."));
    } catch (e) {
      put(list, h("li", { class: "error-text" }, `Audit trail unavailable: ${e.message}`));
    }
  });
  return details;
}

function auditDetail(d, a) {
  if (!d) return "";
  const text = d.text || d.note;
  if (text) return ` — “${text}”`;
  if (d.until) return ` until ${alertTime(d.until, a)}${SCOPE_LABELS[d.scope] ? ` (${SCOPE_LABELS[d.scope]})` : ""}`;
  return "";
}

/**
 * Bring the alert a link named into view (an e-mail's or notification's #/patients/2?alert=7, on a phone
 * far down the page): its section unfolded, the item marked, scrolled to the top and focused.  False when it
 * is not in the list (not this patient's, or no longer visible to the user).
 */
export function revealAlert(list, alertId) {
  const item = list.querySelector(`li[data-alert-id="${Number(alertId)}"]`);
  if (!item) {
    toast("The alert in the link is not among this patient's alerts (or you cannot see it)", "error", 8000);
    return false;
  }
  const fold = item.closest("details.fold");
  if (fold) fold.open = true;
  item.classList.add("is-target");
  item.setAttribute("tabindex", "-1");
  item.setAttribute("aria-current", "true");
  const show = () => item.scrollIntoView({ block: "start" });
  show();
  item.focus({ preventScroll: true });
  requestAnimationFrame(show);  // again once the charts above have taken their final height
  return true;
}
