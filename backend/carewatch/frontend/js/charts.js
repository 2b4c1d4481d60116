// plotly.js (served locally at /vendor/plotly.min.js, loaded on first use)
// and SVG drawings that need no plotly (trajectory small multiples).
import { add } from "./ui.js";

let plotlyPromise = null;

export function plotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  if (!plotlyPromise) {
    plotlyPromise = new Promise((resolve, reject) => {
      const s = document.createElement("script");
      s.src = "/vendor/plotly.min.js";
      s.onload = () => resolve(window.Plotly);
      s.onerror = () => { plotlyPromise = null; reject(new Error("plotly.js could not be loaded")); };
      document.head.append(s);
    });
  }
  return plotlyPromise;
}

export const PLOT_CONFIG = { responsive: true, displaylogo: false, modeBarButtonsToRemove: ["lasso2d", "select2d"] };

// Chart colours per colour scheme, matching app.css's palettes; every text and
// marker colour has at least 4.5:1 contrast on its chart's background.
const LIGHT = {
  fg: "#1a202c", muted: "#4a5568", bg: "#fff", grid: "#e2e8f0", axis: "#a0aec0",
  speed: "#1c4f8c", fall: "#9b1c1c", alert: "#975a16", active: "#1c4f8c", night: "#6b46c1", bouts: "#c05621",
  nightShade: "rgba(40,50,120,0.10)", boutShade: "rgba(47,133,90,0.12)",
  patterns: { direct: "#2b6cb0", pacing: "#c05621", lapping: "#6b46c1", random: "#2f855a", unknown: "#4a5568" },
};
const DARK = {
  fg: "#e6ebf1", muted: "#b4becb", bg: "#1c222b", grid: "#323b47", axis: "#6b7888",
  speed: "#8cb8f0", fall: "#ff9b9b", alert: "#f5cf7a", active: "#8cb8f0", night: "#cbb8ff", bouts: "#f6ad55",
  nightShade: "rgba(160,175,255,0.10)", boutShade: "rgba(104,211,145,0.12)",
  patterns: { direct: "#90cdf4", pacing: "#f6ad55", lapping: "#d6bcfa", random: "#68d391", unknown: "#b4becb" },
};

/** The chart colours of the colour scheme the browser asks for (prefers-color-scheme). */
export function colours() {
  return window.matchMedia && window.matchMedia("(prefers-color-scheme: dark)").matches ? DARK : LIGHT;
}

/** The layout every plotly chart starts from, in the current colour scheme. */
export function chartLayout() {
  const c = colours();
  const axis = { gridcolor: c.grid, linecolor: c.axis, zerolinecolor: c.axis };
  return {
    margin: { l: 50, r: 20, t: 10, b: 95 },
    font: { family: "system-ui, sans-serif", size: 12, color: c.fg },
    paper_bgcolor: c.bg, plot_bgcolor: c.bg,
    modebar: { bgcolor: "rgba(0,0,0,0)", color: c.muted, activecolor: c.fg },
    template: { layout: { xaxis: axis, yaxis: axis } },
    // Below the time axis' ticks and title (every time axis names the zone).
    legend: { orientation: "h", x: 0, y: -0.32, yanchor: "top" },
  };
}

/**
 * A y-axis for counts or whole minutes whose largest value is `max`: ticks on whole numbers, at least 1
 * apart, so a small week reads 0, 1 (never 0, 1, 1 from halves rounded by the tick format).
 */
export function countAxis(max) {
  return { rangemode: "tozero", tickformat: "d", dtick: Math.max(1, Math.ceil(max / 5)), range: [0, Math.max(1, max) * 1.1] };
}

const hourFormats = new Map();  // zone → formatter of its hour

/** Local hour of a time in a time zone (Intl, no library). */
export function localHour(date, tz) {
  const zone = tz || "UTC";
  if (!hourFormats.has(zone)) hourFormats.set(zone, new Intl.DateTimeFormat("en-GB", { timeZone: zone, hour: "numeric", hourCycle: "h23" }));
  return Number(hourFormats.get(zone).format(date));
}

export function inNight(hour, [start, end]) {
  return start <= end ? hour >= start && hour < end : hour >= start || hour < end;
}

/** Rectangles [from, to] (ms) of the night hours between start and end. */
export function nightSpans(startMs, endMs, tz, night) {
  const spans = [];
  let t = Math.floor(startMs / 3600000) * 3600000;
  let open = null;
  for (; t < endMs; t += 3600000) {
    const n = inNight(localHour(new Date(t), tz), night);
    if (n && open === null) open = Math.max(t, startMs);
    if (!n && open !== null) { spans.push([open, t]); open = null; }
  }
  if (open !== null) spans.push([open, endMs]);
  return spans;
}

/** Viridis-like ramp for 0..1 (start of a bout dark blue, end yellow). */
export function ramp(u) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const x = Math.min(0.9999, Math.max(0, u)) * (stops.length - 1);
  const i = Math.floor(x), f = x - i;
  const c = stops[i].map((v, k) => Math.round(v + f * (stops[i + 1][k] - v)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

const TIME_BANDS = 32;

/**
 * One trajectory as SVG, drawn at `halfSpan` metres around its own centre so
 * every multiple has the same scale; segments coloured by time.
 */
export function trajectorySvg(path, halfSpan, { size = 180, label = "" } = {}) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", `0 0 ${size} ${size}`);
  svg.setAttribute("class", "trajectory");
  if (label) { svg.setAttribute("role", "img"); svg.setAttribute("aria-label", label); } else svg.setAttribute("aria-hidden", "true");
  const xs = path.x || [], ys = path.y || [];
  const cx = (Math.min(...xs) + Math.max(...xs)) / 2, cy = (Math.min(...ys) + Math.max(...ys)) / 2;
  const pad = 8, scale = (size / 2 - pad) / halfSpan;
  const X = x => size / 2 + (x - cx) * scale, Y = y => size / 2 - (y - cy) * scale;
  const bg = document.createElementNS(ns, "rect");
  bg.setAttribute("width", size); bg.setAttribute("height", size); bg.setAttribute("fill", "#fafbfc");
  add(svg, bg);
  // 1 m scale bar
  const bar = document.createElementNS(ns, "path");
  bar.setAttribute("d", `M${pad},${size - pad} h${scale.toFixed(1)}`);
  bar.setAttribute("stroke", "#4a5568"); bar.setAttribute("stroke-width", "2");
  add(svg, bar);
  const bl = document.createElementNS(ns, "text");
  bl.setAttribute("x", pad); bl.setAttribute("y", size - pad - 4); bl.setAttribute("font-size", "10"); bl.setAttribute("fill", "#4a5568");
  bl.textContent = "1 m";
  add(svg, bl);
  const n = xs.length;
  // A few dozen runs of one colour each, not an element per segment: 24 shapes of two minutes at 4 Hz were
  // 11,000 elements, the page's largest cost after plotly.js; at 180 px the steps of the ramp do not show.
  const runs = Math.min(n - 1, TIME_BANDS);
  for (let k = 0; k < runs; k++) {
    const i0 = Math.floor((k * (n - 1)) / runs), i1 = Math.floor(((k + 1) * (n - 1)) / runs);
    const points = [];
    for (let i = i0; i <= i1; i++) points.push(`${X(xs[i]).toFixed(1)},${Y(ys[i]).toFixed(1)}`);
    const run = document.createElementNS(ns, "polyline");
    run.setAttribute("points", points.join(" "));
    run.setAttribute("fill", "none");
    run.setAttribute("stroke", ramp((i0 + i1) / 2 / (n - 1)));
    run.setAttribute("stroke-width", "2.5"); run.setAttribute("stroke-linecap", "round"); run.setAttribute("stroke-linejoin", "round");
    add(svg, run);
  }
  if (n) {
    const start = document.createElementNS(ns, "circle");
    start.setAttribute("cx", X(xs[0])); start.setAttribute("cy", Y(ys[0])); start.setAttribute("r", 4);
    start.setAttribute("fill", "#fff"); start.setAttribute("stroke", ramp(0)); start.setAttribute("stroke-width", 2);
    add(svg, start);
  }
  return svg;
}

export function patternColour(p) { const { patterns } = colours(); return patterns[p] || patterns.unknown; }
