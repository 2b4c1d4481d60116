// The annunciator.  Every open (unacknowledged) alert a staff member can see
// is announced until someone acknowledges it — the ones already open at login
// as well as new ones, in a foreground or a background tab: a banner on every
// view, the count of criticals in the tab title, the alarm sound (repeating for
// critical, once for a warning, none for info) and a desktop notification per
// new alert.  It polls GET /alerts?status=open and tells the views
// ("carewatch:alerts" with the open alerts) so they refresh; relatives get the
// refresh and nothing else.
import { api, get, items } from "./api.js";
import { h, clear, put, severityBadge, SEVERITY_ORDER, SEVERITY_WORDS } from "./ui.js";
import { acknowledgeButton } from "./alert-actions.js";
import { alertHeadline, alertTime, alertWho, escalationText, kindLabel, openTimes, refreshElapsed, snoozeText, snoozedForStaff } from "./alert-text.js";
import { mutedUntil, playTone, repeatSeconds, setSiteRepeatSeconds, unlockAudio } from "./alarm-sound.js";
import { showAlarmControls, hideAlarmControls, refreshAlarmControls } from "./alarm-controls.js";
import { currentZone } from "./zone.js";

const POLL_MS = Number(localStorage.getItem("carewatch.pollMs")) || 3000;
// The banner must not bury the page it sits on (at 1366 × 768 the overview's first tiles stay in view with
// any number of alerts): it has a row per incident, not per alert (a fall, the silence after it and their
// escalation are one event: one row, one acknowledgement, which the server gives every alert of the incident);
// sounding critical incidents get rows of their own, at most three (one on a phone); warnings, info and
// snoozed incidents fold into one line of counts that opens on a click, to at most five rows (three).
const phone = () => window.matchMedia("(max-width: 700px)").matches;
const criticalRows = () => (phone() ? 1 : 3);
const otherRows = () => (phone() ? 3 : 5);
const EXPANDED_KEY = "carewatch.banner.expanded";
const TITLE = "CareWatch";

let user = null;
let stopTicker = null;
let generation = 0;        // answers to polls of an earlier session are dropped
let lastPollAt = 0;
let inFlight = false;
let open = [];             // the open alerts of the newest answer
let known = null;          // their ids; null until the first answer of this session
let lastCriticalSoundAt = 0;
const warningsSounded = new Set();
let bannerSignature = null;

const isStaff = () => Boolean(user) && ["admin", "nurse"].includes(user.role);

export function startAnnunciator(u) {
  stopAnnunciator();
  user = u;
  if (isStaff()) {
    unlockAudio();
    showAlarmControls();
    get("/site").then(site => setSiteRepeatSeconds(site.alarm_repeat_s)).catch(() => { /* keep the default */ });
  }
  stopTicker = startTicker(tick);
  poll();
}

export function stopAnnunciator() {
  if (stopTicker) stopTicker();
  stopTicker = null;
  user = null;
  generation += 1;
  open = [];
  known = null;
  lastCriticalSoundAt = 0;
  warningsSounded.clear();
  drawBanner();
  drawTitle();
  hideAlarmControls();
}

/** Fetch the open alerts now (after an acknowledgement, say) instead of at the next poll. */
export async function poll() {
  const gen = generation;
  inFlight = true;
  lastPollAt = Date.now();
  try {
    const list = items(await api.alerts({ status: "open", limit: 1000 }));
    if (gen !== generation) return;
    window.dispatchEvent(new CustomEvent("carewatch:alerts", { detail: list }));
    if (isStaff()) annunciate(list);
  } catch {
    // The connection indicator says so; the banner keeps the alerts last known open.
  } finally {
    if (gen === generation) inFlight = false;
  }
}

/** What the views compare to decide whether to reload: ids, statuses and snoozes of the open alerts. */
export function alertsSignature(list) {
  return list.map(a => `${a.id}:${a.status}:${a.snoozed_until || ""}`).join(",");
}

// The screen's zone changed (another page, the site's zone learnt): the banner's times are written anew.
window.addEventListener("carewatch:zone", () => { if (open.length) drawBanner(); });

function startTicker(fn) {
  let interval = null;
  const fallback = () => { if (!interval) interval = setInterval(fn, 1000); };
  let worker = null;
  try {
    worker = new Worker("/js/ticker.js");
    worker.onmessage = fn;
    worker.onerror = fallback;  // a missing worker file must not stop the alarms
  } catch {
    fallback();
  }
  return () => { if (worker) worker.terminate(); clearInterval(interval); };
}

function tick() {
  const now = Date.now();
  if (!inFlight && now - lastPollAt >= POLL_MS) poll();
  if (!isStaff()) return;
  sound(now);
  refreshElapsed(document.getElementById("alert-banner"));
  refreshAlarmControls();
}

function annunciate(list) {
  const fresh = known ? list.filter(a => !known.has(a.id) && !snoozedForStaff(a)) : [];
  known = new Set(list.map(a => a.id));
  open = list;
  for (const id of warningsSounded) if (!known.has(id)) warningsSounded.delete(id);
  if (fresh.some(a => a.severity === "critical")) lastCriticalSoundAt = 0;  // a new critical sounds at once
  for (const a of fresh) {
    notifyDesktop(a);
    say(`New ${a.severity} alert: ${alertHeadline(a)}`);
  }
  drawBanner();
  drawTitle();
  sound(Date.now());
}

const loud = now => open.filter(a => !snoozedForStaff(a, now));

function sound(now) {
  if (mutedUntil()) return;
  const alarming = loud(now);
  if (alarming.some(a => a.severity === "critical")) {
    if (now - lastCriticalSoundAt >= repeatSeconds() * 1000 && playTone("critical")) {
      lastCriticalSoundAt = now;
      for (const a of alarming) warningsSounded.add(a.id);  // the critical alarm was heard for them too
    }
    return;
  }
  // A warning sounds once; one muted or blocked by the browser sounds when it can.
  const pending = alarming.filter(a => a.severity === "warning" && !warningsSounded.has(a.id));
  if (pending.length && playTone("warning")) for (const a of pending) warningsSounded.add(a.id);
}

function drawTitle() {
  const criticals = incidents(loud(Date.now()), Date.now()).filter(i => i.lead.severity === "critical").length;
  document.title = criticals ? `(${criticals}) ${TITLE}` : TITLE;
}

/** Most urgent first: sounding before snoozed, severity, escalation, then the one waiting longest. */
function urgency(now) {
  return (a, b) => (Number(snoozedForStaff(a, now)) - Number(snoozedForStaff(b, now)))
    || (SEVERITY_ORDER[b.severity] || 0) - (SEVERITY_ORDER[a.severity] || 0)
    || b.escalation_level - a.escalation_level
    || new Date(a.created_at) - new Date(b.created_at);
}

/**
 * The open alerts as incidents, most urgent first: one per `incident_id` (an alert without one is an incident
 * of its own), with `alerts` most urgent first, `lead` the most urgent (it sets the row's severity: sounding
 * before snoozed) and `first` the alert that began it (its headline names the event; the others follow it).
 */
export function incidents(list, now = Date.now()) {
  const by = new Map();
  for (const a of list) {
    const key = a.incident_id ?? a.id;
    if (!by.has(key)) by.set(key, []);
    by.get(key).push(a);
  }
  const order = urgency(now);
  return [...by].map(([id, alerts]) => {
    alerts.sort(order);
    const first = alerts.reduce((f, a) => (new Date(a.start_at) - new Date(f.start_at) || a.id - f.id) < 0 ? a : f);
    return { id, alerts, lead: alerts[0], first };
  }).sort((x, y) => order(x.lead, y.lead));
}

function drawBanner() {
  const banner = document.getElementById("alert-banner");
  const now = Date.now();
  const rows = incidents(open, now);
  const signature = `${currentZone()}/${criticalRows()}/${otherRows()}/` + rows.map(i => i.alerts.map(a => `${a.id}:${a.severity}:${snoozedForStaff(a, now)}:${a.escalation_level}:${a.headline}`).join("+")).join(",");
  if (signature === bannerSignature) return;
  bannerSignature = signature;
  if (!rows.length) {
    banner.hidden = true;
    clear(banner);
    delete banner.dataset.severity;
    return;
  }
  const refocus = banner.contains(document.activeElement) && document.activeElement.id === "banner-toggle";
  const alarming = rows.filter(i => !snoozedForStaff(i.lead, now));
  const tone = alarming.length ? alarming[0].lead.severity : "snoozed";
  const critical = alarming.filter(i => i.lead.severity === "critical");
  const others = rows.filter(i => !critical.includes(i));
  banner.className = `alert-banner tone-${tone}`;
  banner.dataset.severity = tone;
  const allAlerts = () => h("a", { href: "#/alerts", class: "button small secondary" }, "All alerts");
  put(banner,
    critical.length ? h("div", { class: "banner-critical", id: "banner-critical" },
      h("div", { class: "banner-head" },
        h("h2", { class: "banner-title" }, `Unacknowledged: ${critical.length} critical`),
        allAlerts()),
      h("ul", { class: "banner-list" }, critical.slice(0, criticalRows()).map(i => bannerRow(i, now))),
      critical.length > criticalRows()
        ? h("p", { class: "banner-more" }, h("a", { href: "#/alerts" }, `and ${critical.length - criticalRows()} more critical`)) : null) : null,
    others.length ? othersBlock(others, now, critical.length ? null : allAlerts()) : null);
  banner.hidden = false;
  if (refocus) document.getElementById("banner-toggle").focus();
}

/** Warning, info and snoozed incidents as one line of counts; a click opens (and closes) their rows. */
function othersBlock(others, now, allAlerts) {
  const expanded = sessionStorage.getItem(EXPANDED_KEY) === "1";
  const shown = others.slice(0, otherRows());
  const more = others.length > shown.length
    ? h("p", { class: "banner-more" }, h("a", { href: "#/alerts" }, `and ${others.length - shown.length} more`)) : null;
  const list = h("ul", { class: "banner-list", id: "banner-others-list", hidden: !expanded }, shown.map(i => bannerRow(i, now)));
  if (more) more.hidden = !expanded;
  const mark = h("span", { class: "toggle-mark", "aria-hidden": "true" }, expanded ? "▾" : "▸");
  const verb = h("span", { class: "toggle-verb" }, expanded ? "Hide" : "Show");
  const toggle = h("button", {
    type: "button", id: "banner-toggle", class: "banner-toggle", "aria-expanded": String(expanded), "aria-controls": "banner-others-list",
    onclick: () => {
      const opening = list.hidden;
      list.hidden = !opening;
      if (more) more.hidden = !opening;
      toggle.setAttribute("aria-expanded", String(opening));
      mark.textContent = opening ? "▾" : "▸";
      verb.textContent = opening ? "Hide" : "Show";
      sessionStorage.setItem(EXPANDED_KEY, opening ? "1" : "0");
    },
  }, mark, h("span", { class: "toggle-counts" }, othersTitle(others, now)), verb);
  const look = others.some(i => i.lead.severity === "warning" && !snoozedForStaff(i.lead, now)) ? "warning"
    : others.some(i => !snoozedForStaff(i.lead, now)) ? "info" : "snoozed";
  return h("div", { class: `banner-others others-${look}`, id: "banner-others" },
    h("div", { class: "banner-head" }, toggle, allAlerts), list, more);
}

/** "5 warnings, 1 info alert unacknowledged · 2 snoozed" (incidents: a warning and its follow-up count once). */
function othersTitle(others, now) {
  const sounding = others.filter(i => !snoozedForStaff(i.lead, now));
  const words = [["warning", "warning", "warnings"], ["info", "info alert", "info alerts"]]
    .map(([sev, one, many]) => [sounding.filter(i => i.lead.severity === sev).length, one, many])
    .filter(([n]) => n).map(([n, one, many]) => `${n} ${n === 1 ? one : many}`);
  const snoozed = others.length - sounding.length;
  return [words.length ? `${words.join(", ")} unacknowledged` : null, snoozed ? `${snoozed} snoozed` : null].filter(Boolean).join(" · ");
}

/**
 * One incident's row: the event that began it (its headline, how long it waits), what followed ("then no signal
 * after fall at 22:41"), its highest escalation; one Acknowledge for all of it, and the link to the first alert.
 */
function bannerRow(incident, now) {
  const { lead, first } = incident;
  const snoozed = snoozedForStaff(lead, now);
  const escalated = incident.alerts.reduce((top, a) => (a.escalation_level > top.escalation_level ? a : top));
  const escalation = escalationText(escalated);
  const after = incident.alerts.filter(a => a !== first).sort((a, b) => new Date(a.start_at) - new Date(b.start_at));
  return h("li", {
    class: `banner-alert ${snoozed ? "is-snoozed" : `is-${lead.severity}`}`,
    dataset: { alertId: first.id, incidentId: incident.id, alerts: incident.alerts.length, severity: lead.severity },
  },
    severityBadge(lead.severity),
    h("span", { class: "banner-text" },
      h("span", { class: "banner-headline" }, alertHeadline(first)),
      h("span", { class: "banner-when" },
        after.length ? h("span", { class: "banner-followups" }, `then ${after.map(a => `${kindLabel(a.kind)} at ${alertTime(a.start_at, a)}`).join(", ")} · `) : null,
        openTimes(first),
        escalation ? ` · ${escalation}` : null,
        snoozed ? ` · ${snoozeText(lead, now)}` : null)),
    h("span", { class: "banner-actions" },
      acknowledgeButton(first, poll),
      h("a", { href: alertLink(first), class: "button small secondary" }, "Open patient")));
}

/** The patient page opened at the alert (as the e-mails link to it). */
function alertLink(a) { return `#/patients/${a.patient_id}?alert=${a.id}`; }

/** Read to screen readers once per new alert (the banner itself is redrawn and would repeat). */
function say(text) {
  const live = document.getElementById("alarm-live");
  live.textContent = text;
}

function notifyDesktop(a) {
  if (!("Notification" in window) || Notification.permission !== "granted") return;
  try {
    const n = new Notification(`${SEVERITY_WORDS[a.severity] || a.severity} alert: ${alertWho(a)}`, {
      body: a.headline,
      tag: `carewatch-incident-${a.incident_id ?? a.id}`,  // several open tabs show it once; a follow-up replaces it
      renotify: true,
      requireInteraction: a.severity === "critical",
    });
    n.addEventListener("click", () => {
      window.focus();
      location.hash = alertLink(a);
      n.close();
    });
  } catch {
    // Some mobile browsers allow notifications only from a service worker: the banner and sound remain.
  }
}
