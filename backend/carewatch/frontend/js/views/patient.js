// The patient page: speed history, trajectory small multiples, alerts
// timeline, daily summaries and the raw acceleration of a selected bout.
import { api, items } from "../api.js";
import { h, clear, fmtTime, fmtClock, fmtNum, fmtAgo, state, loading, iso, nowOnMinuteGrid, toast, PATTERNS, put, add } from "../ui.js";
import { liveOf, patientName, patientRoom, speedPoints, toS } from "../live.js";
import { plotly, PLOT_CONFIG, LAYOUT, nightSpans, trajectorySvg, patternColour } from "../charts.js";
import { alertButtons, auditTrail, alertHeader, alertWho } from "../alert-actions.js";
import { errorState, navigate } from "../app.js";

const DAY = 86400000;
const SCALE_NOTE = "All shapes are drawn at the same scale (bar = 1 m) around their own centre, coloured by time from dark (start) to yellow (end); only shape and size are meaningful.";
const MAX_MULTIPLES = 24;

export async function render(main, { params, session, query }) {
  const t0 = performance.now();
  const id = Number(params[0]);
  add(main, loading("Loading patient…"));
  const Plotly = plotly();  // starts loading in parallel with the data
  let patient, settings = {};
  try {
    [patient, settings] = await Promise.all([api.patient(id), api.patientSettings(id).catch(() => ({}))]);
  } catch (e) {
    put(main, errorState(e, "This patient"));
    main.dataset.ready = "error";
    return;
  }
  const tz = settings.timezone || patient.timezone || "UTC";
  const night = nightHours(settings, patient);
  const live = liveOf(patient);

  const range = { kind: query.get("range") || "day", start: null, end: null };
  const rangeBtns = ["day", "week", "custom"].map(k => h("button", {
    type: "button", class: "small secondary", "aria-pressed": String(range.kind === k), dataset: { range: k },
    onclick: () => { range.kind = k; custom.hidden = k !== "custom"; rangeBtns.forEach(b => b.setAttribute("aria-pressed", String(b.dataset.range === k))); if (k !== "custom") loadRange(); },
  }, { day: "Last 24 h", week: "Last 7 days", custom: "Custom…" }[k]));
  const fromIn = h("input", { type: "datetime-local", "aria-label": "From" });
  const toIn = h("input", { type: "datetime-local", "aria-label": "To" });
  const custom = h("span", { class: "toolbar", hidden: range.kind !== "custom" }, h("label", {}, "From", fromIn), h("label", {}, "To", toIn),
    h("button", { type: "button", class: "small", onclick: () => loadRange() }, "Show"));
  const exports = h("span", { class: "toolbar" });

  const speedChart = h("div", { class: "chart", id: "speed-chart", role: "img", "aria-label": "Speed history chart" });
  const speedNote = h("p", { class: "muted", id: "speed-note" });
  const multiples = h("div", { class: "multiples", id: "trajectories" });
  const trajNote = h("p", { class: "note", id: "trajectory-note" }, `${SCALE_NOTE} Absolute position is approximate.`);
  const timeline = h("ul", { class: "timeline", id: "alert-timeline" });
  const dailyChart = h("div", { class: "chart", id: "daily-chart" });
  const patternChart = h("div", { class: "chart small", id: "pattern-chart" });
  const rawBox = h("div", { id: "raw" }, state("empty", "Select a bout", "Choose a trajectory above (or a bout marker in the speed chart) to see its raw acceleration."));

  put(main, 
    h("p", {}, h("a", { href: "#/" }, "← Overview")),
    h("h1", {}, patientName(patient), patientRoom(patient) ? h("span", { class: "muted" }, ` · Room ${patientRoom(patient)}`) : ""),
    h("div", { class: "tile-row" },
      h("span", { class: `live live-${live.state}`, id: "live-state" }, live.label),
      h("span", { class: "muted" }, `Time zone ${tz} · night ${pad(night[0])}:00–${pad(night[1])}:00`)),
    h("section", { "aria-labelledby": "h-speed" }, h("h2", { id: "h-speed" }, "Speed"),
      h("div", { class: "toolbar", role: "group", "aria-label": "Time range" }, rangeBtns, custom, exports), speedChart, speedNote),
    h("section", { "aria-labelledby": "h-traj" }, h("h2", { id: "h-traj" }, "Trajectory shapes of the bouts"), trajNote, multiples),
    h("section", { "aria-labelledby": "h-raw" }, h("h2", { id: "h-raw" }, "Raw acceleration of a bout"), rawBox),
    h("div", { class: "two-col" },
      h("section", { "aria-labelledby": "h-alerts" }, h("h2", { id: "h-alerts" }, "Alerts"), timeline),
      h("section", { "aria-labelledby": "h-daily" }, h("h2", { id: "h-daily" }, "Daily summaries (last 4 weeks)"), dailyChart, patternChart)));

  let bouts = [];

  function currentRange() {
    const end = nowOnMinuteGrid();
    if (range.kind === "week") return [new Date(end - 7 * DAY), end];
    if (range.kind === "custom" && fromIn.value && toIn.value) return [new Date(fromIn.value), new Date(toIn.value)];
    return [new Date(end - DAY), end];
  }

  async function loadRange() {
    const [start, end] = currentRange();
    if (!(end > start)) { toast("The end of the range must be after its start", "error"); return; }
    const span = end - start;
    const resolution_s = span <= 2 * DAY ? 60 : span <= 8 * DAY ? 300 : 3600;
    const p = { start: iso(start), end: iso(end) };
    put(exports, 
      h("a", { class: "button small secondary", href: api.csv(id, "speed", { ...p, resolution_s }), download: "" }, "Speed CSV"),
      h("a", { class: "button small secondary", href: api.csv(id, "bouts", p), download: "" }, "Bouts CSV"));
    speedChart.dataset.ready = ""; multiples.dataset.ready = "";
    put(multiples, loading("Loading bouts…"));
    let speed, boutList;
    try {
      [speed, boutList] = await Promise.all([api.speed(id, { ...p, resolution_s }), api.bouts(id, { ...p, limit: 5000, trajectories: false })]);
    } catch (e) {
      put(speedChart, errorState(e, "The speed history"));
      clear(multiples);
      return;
    }
    bouts = items(boutList).map(normBout);
    window.carewatchBouts = bouts;  // for the curious (and the browser tests): the bouts in range
    // Trajectories only of the bouts shown as small multiples (the newest ones), in parallel with the chart.
    const newest = bouts.slice(-MAX_MULTIPLES);
    const paths = newest.length
      ? api.bouts(id, { start: iso(newest[0].start), end: p.end, limit: MAX_MULTIPLES * 2, trajectories: true }).catch(() => null)
      : Promise.resolve(null);
    try {
      await drawSpeed(await Plotly, speedPoints(speed), start, end);
    } catch (e) {
      put(speedChart, state("error", "The chart cannot be drawn", e.message));
    }
    const withPaths = await paths;
    if (withPaths) {
      if (withPaths.note) trajNote.textContent = `${SCALE_NOTE} ${withPaths.note}`;
      const byId = new Map(items(withPaths).map(b => [b.id, pathOf(b)]));
      for (const b of bouts) if (byId.has(b.id)) b.path = byId.get(b.id);
    }
    drawMultiples();
  }

  async function drawSpeed(P, pts, start, end) {
    if (!pts.some(p => p[1] !== null && p[1] !== undefined)) {
      P.purge(speedChart);
      put(speedChart, state("empty", "No data in this range", "No speed was measured in this time range yet (the board sent nothing, or the analysis is still pending)."));
      speedChart.dataset.ready = "empty";
      speedNote.textContent = "";
      return;
    }
    P.purge(speedChart);
    clear(speedChart);
    const x = pts.map(p => new Date(p[0] * 1000));
    const y = pts.map(p => p[1]);
    const ymax = Math.max(0.5, ...y.filter(v => v !== null)) * 1.1;
    const shapes = nightSpans(start.getTime(), end.getTime(), tz, night).map(([a, b]) => ({
      type: "rect", xref: "x", yref: "paper", x0: new Date(a), x1: new Date(b), y0: 0, y1: 1,
      fillcolor: "rgba(40,50,120,0.10)", line: { width: 0 }, layer: "below",
    }));
    const traces = [{ x, y, type: "scatter", mode: "lines", name: "speed (m/s)", line: { color: "#1c4f8c", width: 1.2 }, connectgaps: false, hovertemplate: "%{x}<br>%{y:.2f} m/s<extra></extra>" }];
    for (const pat of [...PATTERNS, "none"]) {
      const bs = bouts.filter(b => (b.pattern || "none") === pat);
      if (!bs.length) continue;
      traces.push({
        x: bs.map(b => b.start), y: bs.map(() => ymax * 0.97), customdata: bs.map(b => b.idx), type: "scatter", mode: "markers",
        name: `bout: ${pat}`, marker: { symbol: "triangle-down", size: 9, color: patternColour(pat) },
        text: bs.map(b => `${pat} · ${fmtNum(b.duration_s)} s · ${fmtNum(b.distance_m, 1)} m`), hovertemplate: "%{x}<br>%{text}<extra></extra>",
      });
    }
    if (bouts.length <= 300) {
      for (const b of bouts) shapes.push({ type: "rect", xref: "x", yref: "paper", x0: b.start, x1: b.end, y0: 0, y1: 1, fillcolor: "rgba(47,133,90,0.12)", line: { width: 0 }, layer: "below" });
    }
    const layout = { ...LAYOUT, height: 340, shapes, xaxis: { type: "date", range: [start, end] }, yaxis: { title: { text: "m/s" }, range: [0, ymax], fixedrange: true }, hovermode: "closest" };
    await P.newPlot(speedChart, traces, layout, PLOT_CONFIG);
    speedChart.on("plotly_click", ev => {
      const pt = ev.points && ev.points.find(q => q.customdata !== undefined);
      if (pt) selectBout(bouts[pt.customdata]);
    });
    speedChart.dataset.ready = "1";
    speedNote.textContent = `Shaded: night hours (${pad(night[0])}:00–${pad(night[1])}:00, ${tz}) and bouts. Drag to zoom, double-click to reset. ${bouts.length} bouts in range.`;
  }

  function drawMultiples() {
    clear(multiples);
    const withPath = bouts.filter(b => b.path && b.path.x && b.path.x.length > 1);
    const total = bouts.length;
    if (!withPath.length) {
      add(multiples, state("empty", "No bouts in this range", "Trajectories appear once the patient walked and the analysis finished."));
      multiples.dataset.ready = "empty";
      return;
    }
    const shown = withPath.slice(-MAX_MULTIPLES).reverse();
    let half = 0.5;
    for (const b of shown) {
      const xs = b.path.x, ys = b.path.y;
      half = Math.max(half, (Math.max(...xs) - Math.min(...xs)) / 2, (Math.max(...ys) - Math.min(...ys)) / 2);
    }
    half *= 1.05;
    for (const b of shown) {
      const label = `${b.pattern} bout at ${fmtTime(b.start)}, ${fmtNum(b.duration_s)} s, ${fmtNum(b.distance_m, 1)} m`;
      const card = h("button", { type: "button", class: "multiple secondary", style: "text-align:left;color:inherit", dataset: { boutIdx: b.idx, pattern: b.pattern }, "aria-label": `Show raw acceleration: ${label}`, onclick: () => selectBout(b) },
        trajectorySvg(b.path, half, { label }),
        h("div", { class: "multiple-caption" }, h("strong", { style: `color:${patternColour(b.pattern)}` }, b.pattern), h("span", {}, fmtClock(b.start))),
        h("div", { class: "multiple-caption muted" }, h("span", {}, `${fmtNum(b.duration_s)} s · ${fmtNum(b.distance_m, 1)} m`), h("span", {}, b.confidence ? `conf. ${fmtNum(b.confidence * 100)} %` : "")));
      add(multiples, card);
    }
    if (total > shown.length) add(multiples, h("p", { class: "muted" }, `Showing the ${shown.length} most recent of ${total} bouts; narrow the range (Custom…) to see others.`));
    multiples.dataset.ready = "1";
  }

  async function selectBout(b) {
    if (!b) return;
    put(rawBox, loading("Loading raw acceleration…"));
    try {
      const r = await api.raw(id, { start: iso(new Date(b.start.getTime() - 2000)), end: iso(new Date(b.end.getTime() + 2000)), max_points: 4000 });
      const series = rawSeries(r);
      if (!series.t.length) { put(rawBox, state("empty", "No raw data for this bout", "Raw frames are kept for a limited time (retention) and may have been purged.")); return; }
      const P = await Plotly;
      const chart = h("div", { class: "chart", id: "raw-chart" });
      put(rawBox, h("p", {}, `${b.pattern} bout ${fmtTime(b.start)}–${fmtClock(b.end)} (${fmtNum(b.duration_s)} s)`), chart,
        h("a", { class: "button small secondary", href: api.csv(id, "acceleration", { start: iso(b.start), end: iso(b.end) }), download: "" }, "Raw CSV"));
      const x = series.t.map(t => new Date(t * 1000));
      await P.newPlot(chart, series.channels.map(c => ({ x, y: c.values, name: c.name, type: "scatter", mode: "lines", line: { width: 1 } })),
        { ...LAYOUT, height: 300, yaxis: { title: { text: series.unit } }, xaxis: { type: "date" } }, PLOT_CONFIG);
      chart.dataset.ready = "1";
    } catch (e) {
      put(rawBox, errorState(e, "The raw acceleration"));
    }
  }

  async function loadAlerts() {
    try {
      const list = items(await api.alerts({ patient_id: id, limit: 100 })).sort((a, b) => new Date(b.start_at) - new Date(a.start_at));
      clear(timeline);
      if (!list.length) { add(timeline, h("li", {}, state("empty", "No alerts", "Nothing was raised for this patient."))); return; }
      for (const a of list) {
        add(timeline, h("li", { dataset: { alertId: a.id, status: a.status } }, alertHeader(a), alertWho(a),
          alertButtons(a, session, loadAlerts), auditTrail(a)));
      }
    } catch (e) {
      put(timeline, h("li", {}, errorState(e, "The alerts")));
    }
  }

  async function loadDaily() {
    const last = new Date();
    const first = new Date(last - 27 * DAY);
    try {
      const days = items(await api.daily(id, { from: dayStr(first, tz), to: dayStr(last, tz) }));
      const P = await Plotly;
      if (!days.length) {
        put(dailyChart, state("empty", "No daily summaries yet", "They appear after the first analysed day."));
        clear(patternChart);
        return;
      }
      const x = days.map(d => d.day);
      const dayAxis = { type: "date", tickformat: "%d %b", dtick: 7 * DAY, ticklabelmode: "period" };
      await P.newPlot(dailyChart, [
        { x, y: days.map(d => d.active_min), type: "bar", name: "active min", marker: { color: "#1c4f8c" } },
        { x, y: days.map(d => d.night_active_min), type: "bar", name: "night active min", marker: { color: "#6b46c1" } },
        { x, y: days.map(d => d.n_bouts), type: "scatter", mode: "lines+markers", name: "bouts", yaxis: "y2", line: { color: "#c05621" } },
      ], { ...LAYOUT, height: 300, barmode: "group", yaxis: { title: { text: "minutes" } }, yaxis2: { title: { text: "bouts" }, overlaying: "y", side: "right", rangemode: "tozero" }, xaxis: dayAxis, margin: { ...LAYOUT.margin, r: 50 } }, PLOT_CONFIG);
      const pats = [...new Set(days.flatMap(d => Object.keys(d.pattern_min || {})))];
      await P.newPlot(patternChart, pats.map(p => ({ x, y: days.map(d => (d.pattern_min || {})[p] || 0), type: "bar", name: p, marker: { color: patternColour(p) } })),
        { ...LAYOUT, height: 240, barmode: "stack", yaxis: { title: { text: "min per pattern" } }, xaxis: dayAxis }, PLOT_CONFIG);
      dailyChart.dataset.ready = "1";
    } catch (e) {
      put(dailyChart, errorState(e, "The daily summaries"));
    }
  }

  await Promise.all([loadRange(), loadAlerts(), loadDaily()]);
  main.dataset.ready = "1";
  main.dataset.renderMs = String(Math.round(performance.now() - t0));
  const onAlerts = () => loadAlerts();
  let lastIds = "";
  const watch = ev => { const ids = ev.detail.filter(a => a.patient_id === id).map(a => `${a.id}:${a.status}`).join(","); if (ids !== lastIds) { if (lastIds) onAlerts(); lastIds = ids; } };
  window.addEventListener("carewatch:alerts", watch);
  return () => window.removeEventListener("carewatch:alerts", watch);
}

function normBout(b, idx) {
  const start = new Date(b.start_at ?? b.start * 1000), end = new Date(b.end_at ?? b.end * 1000);
  return { ...b, idx, start, end, duration_s: (end - start) / 1000, pattern: b.pattern || "none", path: pathOf(b) };
}

function pathOf(b) {
  const p = b.trajectory || b.path;
  if (!p) return null;
  return { t: p.t || [], x: p.x_m || p.x || [], y: p.y_m || p.y || [] };
}

function nightHours(settings, patient) {
  const s = settings.thresholds || settings;
  const nh = s.night_hours ?? patient.night_hours;
  if (Array.isArray(nh) && nh.length === 2) return nh.map(Number);
  if (s.night_start_hour !== undefined) return [Number(s.night_start_hour), Number(s.night_end_hour)];
  return [22, 7];
}

/** Acceleration segments (one per board) → {t: [s], channels: [{name, values}], unit}. */
function rawSeries(r) {
  const segs = Array.isArray(r) ? r : [r];
  const t = [], names = new Map();
  for (const seg of segs) {
    const ts = (seg.t || []).map(toS);
    const offset = t.length;
    t.push(...ts);
    for (const [name, values] of Object.entries(seg.channels_mps2 || {})) {
      if (!names.has(name)) names.set(name, []);
      const col = names.get(name);
      while (col.length < offset) col.push(null);
      col.push(...values);
    }
  }
  return { t, unit: "m/s²", channels: [...names].map(([name, values]) => ({ name, values })) };
}

function pad(n) { return String(n).padStart(2, "0"); }

function dayStr(d, tz) {
  return new Intl.DateTimeFormat("en-CA", { timeZone: tz, year: "numeric", month: "2-digit", day: "2-digit" }).format(d);
}
