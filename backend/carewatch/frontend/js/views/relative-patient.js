// A relative's patient page: the day in plain words (the digest), the week's
// trend and today's alerts with what the care staff did — no raw signals and
// no analysis jargon, which only staff can judge.
import { api, items } from "../api.js";
import { h, state, loading, put } from "../ui.js";
import { alertHeader, alertLook, alertOutcome, revealAlert } from "../alert-actions.js";
import { zonedSentence } from "../alert-text.js";
import { patientName, roomLabel } from "../live.js";
import { plotly, PLOT_CONFIG, chartLayout, colours, countAxis } from "../charts.js";
import { reportLinks } from "../report-links.js";
import { boardMeasures } from "../board-note.js";
import { setScreenZone } from "../zone.js";
import { errorState } from "../app.js";

export async function renderRelative(main, patient, query) {
  const t0 = performance.now();
  setScreenZone(patient.timezone || "UTC");  // every time here is the patient's wall clock, named once
  const target = Number(query && query.get("alert")) || null;
  const today = h("section", { "aria-labelledby": "h-today", id: "digest" }, h("h2", { id: "h-today" }, "Today"), loading("Loading…"));
  const weekChart = h("div", { class: "chart small", id: "week-chart", role: "figure", "aria-label": "Active and night-time minutes of the last seven days" });
  const timeline = h("ul", { class: "timeline", id: "alert-timeline" });
  put(main,
    h("p", {}, h("a", { href: "#/" }, "← My patients")),
    h("h1", {}, patientName(patient), roomLabel(patient) ? h("span", { class: "muted" }, ` · ${roomLabel(patient)}`) : ""),
    reportLinks(patient),
    boardMeasures(patient.status?.boards || []),
    today,
    h("section", { "aria-labelledby": "h-week" }, h("h2", { id: "h-week" }, "The last seven days"), weekChart),
    h("section", { "aria-labelledby": "h-alerts" }, h("h2", { id: "h-alerts" }, "Alerts and what was done"), timeline));
  const alertsShown = loadAlerts(patient.id, timeline, target);
  const Plotly = plotly();
  let digest;
  try {
    digest = await api.digest(patient.id);
  } catch (e) {
    put(today, h("h2", { id: "h-today" }, "Today"), errorState(e, "The summary of the day"));
    await alertsShown;
    main.dataset.ready = "1";
    if (target) revealAlert(timeline, target);
    return;
  }
  put(today, h("h2", { id: "h-today" }, "Today"), h("ul", { class: "digest" },
    digest.sentences.map(s => h("li", {}, s)),
    digest.alerts.map(a => h("li", { class: "digest-alert" }, h("strong", {}, zonedSentence(a.headline, patient.timezone)), " ", a.what_was_done))));
  const days = digest.week.map(d => d.day);
  await (await Plotly).newPlot(weekChart, [
    { x: days, y: digest.week.map(d => d.active_min), type: "bar", name: "minutes on the move", marker: { color: colours().active }, hovertemplate: "%{x|%a %d %b}: %{y} min<extra></extra>" },
    { x: days, y: digest.week.map(d => d.night_active_min), type: "bar", name: "of them at night", marker: { color: colours().night }, hovertemplate: "%{x|%a %d %b}: %{y} min at night<extra></extra>" },
  ], { ...chartLayout(), height: 260, barmode: "group", showlegend: true, xaxis: { type: "date", tickformat: "%a %d", dtick: 86400000, title: { text: "day" } }, yaxis: { title: { text: "minutes" }, ...countAxis(Math.max(0, ...digest.week.map(d => d.active_min))) } },
  { ...PLOT_CONFIG, displayModeBar: false });
  weekChart.dataset.ready = "1";
  await alertsShown;
  main.dataset.ready = "1";
  main.dataset.renderMs = String(Math.round(performance.now() - t0));
  if (target) revealAlert(timeline, target);
}

/** The alerts a relative may see, newest first, each with who took it on and when (no evidence figures). */
async function loadAlerts(patientId, timeline, target) {
  try {
    const list = items(await api.alerts({ patient_id: patientId, limit: 50 })).sort((a, b) => new Date(b.start_at) - new Date(a.start_at));
    if (target && !list.some(a => a.id === target)) {
      const older = await api.alert(target).catch(() => null);  // older than the 50 listed
      if (older && older.patient_id === patientId) list.push(older);
    }
    if (!list.length) { put(timeline, h("li", {}, state("empty", "No alerts", "Nothing needed the care staff's attention."))); return; }
    put(timeline, list.map(a => h("li", { class: alertLook(a), dataset: { alertId: a.id, status: a.status } }, alertHeader(a), alertOutcome(a))));
  } catch (e) {
    put(timeline, h("li", {}, errorState(e, "The alerts")));
  }
}
