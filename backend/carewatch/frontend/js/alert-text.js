// How an alert is worded for staff beside the server's plain headline (who,
// where, what): when, in the patient's time zone; for how long nobody answered
// it; whether it is snoozed or escalated.  The rule's numbers stay in the details.
import { h, fmtAgo, fmtDuration, fmtZoned, parseTime } from "./ui.js";
import { roomWords } from "./live.js";
import { currentZone, knownZone } from "./zone.js";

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

/**
 * A sentence of the server's ending in a local time with its zone ("… possible fall at 22:37 Europe/Berlin",
 * alerts/wording.py: named for messages read away from a screen) with that time written as every other on
 * the screen: "… at 22:37" in the screen's zone (the zone note names it), "… at 21:37 in UTC" in another.
 * Given the instant, it is written anew (with the date when not today there); without, the zone is only
 * dropped when it is the screen's.  Any other sentence is returned as it is.
 */
export function zonedSentence(text, timeZone, at = null) {
  const zone = timeZone || "UTC";
  const m = typeof text === "string" ? text.match(new RegExp(` at (\\d\\d:\\d\\d) ${zone.replace(/[.*+?^${}()|[\]\\]/g, "\\$&")}$`)) : null;
  if (!m) return text;
  const head = text.slice(0, m.index);
  if (at) return `${head} at ${fmtZoned(at, zone)}`;
  return knownZone(zone) === currentZone() ? `${head} at ${m[1]}` : text;
}

/** "Bert Bloggs, room 2: possible fall at 22:37": who, where, what, and when in the screen's zone. */
export function alertHeadline(a) { return zonedSentence(a.headline, a.patient_timezone, a.start_at); }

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

/**
 * The times of an open alert: when it happened and how long it has waited for an answer — counted from
 * when it was raised.  When the alert came a minute or more after what it is about (a window analysed
 * later, a silence noticed), it says so, so "4 min ago" and "unacknowledged for less than a minute" never
 * stand side by side unexplained.
 */
export function openTimes(a) {
  const late = (parseTime(a.created_at) - parseTime(a.start_at)) / 1000 >= 60;
  if (a.status !== "open") return h("span", { class: "alert-times" }, elapsed(a.start_at, "ago"));
  return h("span", { class: "alert-times" },
    elapsed(a.start_at, "ago"), " · ",
    late ? ["alert raised ", elapsed(a.created_at, "ago"), ", "] : null,
    elapsed(a.created_at, "unacknowledged"));
}

// --- the rule's evidence in words ----------------------------------------------------------------

// What each figure of an alert's evidence is, in words; keys not listed are worded from their name and unit.
const EVIDENCE_LABELS = {
  peak_g: "Impact", rule: "Judged by", orientation_change_deg: "Change of posture", tilt_before_deg: "Tilt before",
  tilt_after_deg: "Tilt after", lying_fraction: "Lying afterwards", still_after_s: "Still afterwards",
  activity_after_g: "Movement afterwards", duration_s: "Duration", bouts: "Bouts of walking", distance_m: "Distance",
  pattern_s: "Time per pattern", pattern: "Pattern", threshold_s: "Alert after", day_hours: "Day hours",
  night_hours: "Night hours", moving_s: "Time on the move", period: "Compared per", active_s: "Active",
  baseline_median_s: "Usually active", baseline_spread_s: "Usual spread", baseline_hours: "Hours compared",
  baseline_days: "Days compared", z: "Difference from usual", threshold_z: "Alert from", serial_number: "Board",
  silent_s: "Silent for", last_frame_at: "Last data from the board", cause: "Cause", error_pct: "Gravity error",
  disagreement_pct: "Sensors disagree by", still_s: "Still time per sensor", threshold_pct: "Alert from",
  disagree_threshold_pct: "Disagreement alert from",
};
// Internal references, not for people: the windows analysed and the board's database id (its serial is shown).
const EVIDENCE_HIDDEN = new Set(["windows", "device_id"]);
const UNITS = [["_deg", "°"], ["_pct", " %"], ["_mps", " m/s"], ["_min", " min"], ["_g", " g"], ["_m", " m"]];

/** A number of seconds in words: "35 s", "4 min 10 s", "2 h 5 min". */
export function fmtSeconds(seconds) {
  const s = Math.round(Math.max(0, seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min${s % 60 ? ` ${s % 60} s` : ""}`;
  const m = Math.round(s / 60);
  return `${Math.floor(m / 60)} h${m % 60 ? ` ${m % 60} min` : ""}`;
}

const ISO_TIME = /^\d{4}-\d\d-\d\dT\d\d:\d\d/;
const words = text => String(text).replaceAll("_", " ");
const number = x => new Intl.NumberFormat(undefined, { maximumFractionDigits: Math.abs(x) >= 10 || Number.isInteger(x) ? 0 : Math.abs(x) >= 1 ? 1 : 2 }).format(x);
const hours = ([a, b]) => `${String(a).padStart(2, "0")}:00–${String(b).padStart(2, "0")}:00`;

/** One figure as people read it: local times, durations in words, units after numbers. */
function evidenceValue(key, v, a) {
  if (v === null || v === undefined || v === "") return "—";
  if (typeof v === "string") return key.endsWith("_at") || ISO_TIME.test(v) ? alertTime(v, a) : words(v);
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (Array.isArray(v)) return key.endsWith("_hours") && v.length === 2 ? hours(v) : v.map(x => evidenceValue(key, x, a)).join(", ");
  if (typeof v === "object") return Object.entries(v).map(([k, x]) => `${words(k)} ${evidenceValue(key, x, a)}`).join(", ");
  if (key.endsWith("_s")) return fmtSeconds(v);
  if (key === "lying_fraction") return `${Math.round(v * 100)} %`;
  if (key === "z" || key === "threshold_z") return `${number(v)} × the usual spread`;
  const unit = UNITS.find(([suffix]) => key.endsWith(suffix));
  return `${number(v)}${unit ? unit[1] : ""}`;
}

function evidenceLabel(key) {
  if (EVIDENCE_LABELS[key]) return EVIDENCE_LABELS[key];
  const bare = key.replace(/_(s|at|deg|pct|mps|min|g|m)$/, "");
  const text = words(bare);
  return text.charAt(0).toUpperCase() + text.slice(1);
}

/** [label, value] pairs of an alert's evidence, in words and local times (no field names, no ISO strings). */
export function evidenceRows(a) {
  return Object.entries(a.evidence || {}).filter(([k]) => !EVIDENCE_HIDDEN.has(k)).map(([k, v]) => [evidenceLabel(k), evidenceValue(k, v, a)]);
}
