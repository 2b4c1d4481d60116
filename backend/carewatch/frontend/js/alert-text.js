// How an alert is worded for staff beside the server's plain headline (who,
// where, what): when, in the patient's time zone; for how long nobody answered
// it; whether it is snoozed or escalated.  The rule's numbers stay in the details.
import { h, fmtAgo, fmtDuration, fmtZoned, parseTime } from "./ui.js";
import { roomWords } from "./live.js";

export const SCOPE_LABELS = {
  staff: "staff alarms",
  relatives: "relatives' notifications",
  both: "staff alarms and relatives' notifications",
};

const ESCALATION_LABELS = { 1: "escalated to all staff on duty", 2: "escalated to the administrators" };

export function kindLabel(kind) { return String(kind || "").replaceAll("_", " "); }

/** "Bert Bloggs, room 2". */
export function alertWho(a) {
  return a.patient_room ? `${a.patient_name}, ${roomWords(a.patient_room, "room")}` : a.patient_name;
}

export function alertTime(t, a) { return fmtZoned(t, a.patient_timezone); }

/** Snoozed for staff: it stays in the lists but does not sound, notify or count in the title. */
export function snoozedForStaff(a, now = Date.now()) {
  const until = parseTime(a.snoozed_until ?? null);
  return Boolean(until && until.getTime() > now && a.snooze_scope !== "relatives");
}

/** "snoozed until 23:15 CET by Nina Nurse (staff alarms)", or null. */
export function snoozeText(a, now = Date.now()) {
  const until = parseTime(a.snoozed_until ?? null);
  if (!until || until.getTime() <= now) return null;
  const by = a.snoozed_by_name ? ` by ${a.snoozed_by_name}` : "";
  const scope = SCOPE_LABELS[a.snooze_scope] ? ` (${SCOPE_LABELS[a.snooze_scope]})` : "";
  return `snoozed until ${alertTime(until, a)}${by}${scope}`;
}

export function escalationText(a) {
  const label = ESCALATION_LABELS[a.escalation_level];
  if (!label) return null;
  return a.escalated_at ? `${label} at ${alertTime(a.escalated_at, a)}` : label;
}

/**
 * A live elapsed-time span ("12 min ago" or "unacknowledged for 4 min");
 * refreshElapsed() rewrites its text in place, so focus and selection stay.
 */
export function elapsed(t, form) {
  const el = h("span", { class: "elapsed", dataset: { since: parseTime(t).toISOString(), form } });
  writeElapsed(el);
  return el;
}

export function refreshElapsed(root) {
  for (const el of root.querySelectorAll(".elapsed[data-since]")) writeElapsed(el);
}

function writeElapsed(el) {
  const since = new Date(el.dataset.since);
  el.textContent = el.dataset.form === "unacknowledged"
    ? `unacknowledged for ${fmtDuration((Date.now() - since.getTime()) / 1000)}`
    : fmtAgo(since);
}

/** The times of an open alert: when it happened and how long it has waited for an answer. */
export function openTimes(a) {
  return h("span", { class: "alert-times" },
    elapsed(a.start_at, "ago"),
    a.status === "open" ? [" · ", elapsed(a.created_at, "unacknowledged")] : null);
}
