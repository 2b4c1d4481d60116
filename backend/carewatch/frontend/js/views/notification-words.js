// The Notifications page in words: what a subscription sends, where to, and what each message was —
// never a raw URL, event type or severity code in front of a relative.

export const SEVERITIES = [
  ["info", "All alerts"], ["warning", "Warnings and above"], ["critical", "Only emergencies"]];

export const FOLLOW_UPS = [
  ["updated", "What changed (such as no signal from the board after a fall)", "what changed"],
  ["acknowledged", "When a nurse has taken it on", "when a nurse takes it on"],
  ["resolved", "When it is resolved", "when it is resolved"],
  ["withdrawn", "When it is withdrawn (a false alarm)", "when it is withdrawn"],
  ["escalated", "Reminders while nobody has acknowledged (for staff)", "reminders while nobody has acknowledged"]];

/** The follow-ups a subscription of a relative leaves out unless chosen: the staff's escalation steps. */
export const STAFF_ONLY = ["escalated"];

const EVENTS = {
  "alert.created": "Alert",
  "incident.updated": "Update: what changed",
  "alert.acknowledged": "Taken on by a nurse",
  "alert.resolved": "Resolved",
  "alert.withdrawn": "Withdrawn",
  "alert.renotified": "Reminder: still not acknowledged",
  "alert.escalated": "Reminder: managers alerted",
  "webhook.test": "Test message",
  "email.confirmation": "Confirmation e-mail",
};

const STATUSES = { pending: "waiting", sending: "sending", succeeded: "sent", failed: "failed", cancelled: "not sent" };

/** A message's event in words ("Reminder: still not acknowledged" for alert.renotified). */
export function eventWords(type) { return EVENTS[type] || type; }

/** A delivery's status in words ("sent"). */
export function deliveryWords(status) { return STATUSES[status] || status; }

/** "All alerts", "Warnings and above", "Only emergencies". */
export function severityWords(severity) { return (SEVERITIES.find(s => s[0] === severity) || [severity, severity])[1]; }

/** The chosen follow-ups in words, in the order of the form; "none" without any. */
export function followUpWords(list) {
  const words = FOLLOW_UPS.filter(([value]) => list.includes(value)).map(([, , short]) => short);
  if (!words.length) return "none";
  const text = words.join(", ");
  return text[0].toUpperCase() + text.slice(1);
}

const decode = s => { try { return decodeURIComponent(s); } catch { return s; } };

/** Where a subscription sends, in words: "E-mail to daughter@example.org", "ntfy push to the topic
 * bert-alerts (ntfy.sh)", "Telegram chat 424242", "Webhook to https://…" (an integrator's endpoint). */
export function targetWords(s) {
  if (s.channel === "email") return `E-mail to ${s.email || s.url.replace(/^mailto:/, "")}`;
  if (s.channel === "webhook") return `Webhook to ${s.url}`;
  const [scheme, rest = ""] = s.url.split("://");
  const kind = (scheme || "").toLowerCase();
  const parts = rest.split("/").filter(Boolean);
  const host = (parts[0] || "").replace(/^[^@]*@/, "");
  if (kind.startsWith("mailto")) {
    const to = parts.slice(1).map(decode);
    return `E-mail to ${to.length ? to.join(", ") : "the account's own address"} through ${host.split(":")[0]}`;
  }
  if (kind.startsWith("ntfy")) {
    const topic = parts.length > 1 ? parts[parts.length - 1] : host;
    const server = parts.length > 1 ? host.split(":")[0] : "ntfy.sh";
    return `ntfy push to the topic ${decode(topic)} (${server})`;
  }
  if (kind === "tgram") return `Telegram chat ${decode(parts[parts.length - 1] || "")}`;
  if (kind === "pover") return "Pushover notification";
  return `${kind} notification`;
}

/** Why a subscription stopped, in plain words. */
export function reasonText(reason) {
  const r = reason || "";
  if (/^unsubscribed/i.test(r)) return "Stopped: the recipient used the unsubscribe link in an e-mail. Re-enabling it sends a new confirmation e-mail, and nothing else until its link is followed.";
  if (/access revoked/i.test(r)) return `Stopped because the owner's access to this patient ended (${r.replace(/^access revoked:\s*/i, "")}). Once access is restored it can be re-enabled.`;
  if (/fail/i.test(r)) return `Stopped after deliveries kept failing (${r}). Check the channel, then re-enable it.`;
  return r ? `Stopped: ${r}` : "Stopped";
}
