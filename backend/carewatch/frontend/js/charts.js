// plotly.js (served locally at /vendor/plotly.min.js, loaded on first use)
// and SVG drawings that need no plotly (trajectory small multiples).
import { PATTERN_COLOURS, add } from "./ui.js";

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
export const LAYOUT = {
  margin: { l: 50, r: 20, t: 10, b: 95 },
  font: { family: "system-ui, sans-serif", size: 12, color: "#1a202c" },
  paper_bgcolor: "#fff", plot_bgcolor: "#fff",
  // Below the time axis' ticks and title (every time axis names the zone).
  legend: { orientation: "h", x: 0, y: -0.32, yanchor: "top" },
};

/** Local hour of a time in a time zone (Intl, no library). */
export function localHour(date, tz) {
  const f = new Intl.DateTimeFormat("en-GB", { timeZone: tz || "UTC", hour: "numeric", hourCycle: "h23" });
  return Number(f.format(date));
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

/**
 * One trajectory as SVG, drawn at `halfSpan` metres around its own centre so
 * every multiple has the same scale; segments coloured by time.
 */
export function trajectorySvg(path, halfSpan, { size = 180, label = "" } = {}) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", `0 0 ${size} ${size}`);
  svg.setAttribute("class", "trajectory");
  svg.setAttribute("role", "img");
  svg.setAttribute("aria-label", label);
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
  for (let i = 1; i < n; i++) {
    const seg = document.createElementNS(ns, "line");
    seg.setAttribute("x1", X(xs[i - 1]).toFixed(1)); seg.setAttribute("y1", Y(ys[i - 1]).toFixed(1));
    seg.setAttribute("x2", X(xs[i]).toFixed(1)); seg.setAttribute("y2", Y(ys[i]).toFixed(1));
    seg.setAttribute("stroke", ramp(i / (n - 1)));
    seg.setAttribute("stroke-width", "2.5"); seg.setAttribute("stroke-linecap", "round");
    add(svg, seg);
  }
  if (n) {
    const start = document.createElementNS(ns, "circle");
    start.setAttribute("cx", X(xs[0])); start.setAttribute("cy", Y(ys[0])); start.setAttribute("r", 4);
    start.setAttribute("fill", "#fff"); start.setAttribute("stroke", ramp(0)); start.setAttribute("stroke-width", 2);
    add(svg, start);
  }
  return svg;
}

export function patternColour(p) { return PATTERN_COLOURS[p] || PATTERN_COLOURS.unknown; }
