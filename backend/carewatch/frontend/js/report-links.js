// Links to a patient's clinical report (a server page laid out for A4, and its PDF) for the last seven days.
import { api } from "./api.js";
import { h } from "./ui.js";
import { wallTime } from "./zone.js";

const DAY = 86400000;

export function reportLinks(patient) {
  const tz = patient.timezone || "UTC";
  const now = Date.now();
  const period = { from: wallTime(now - 6 * DAY, tz).slice(0, 10), to: wallTime(now, tz).slice(0, 10) };
  return h("p", { class: "toolbar report-links" },
    h("a", { class: "button small secondary", id: "report-link", href: api.report(patient.id, { ...period, format: "html" }), target: "_blank", rel: "noopener" }, "Clinical report (last 7 days)"),
    h("a", { class: "button small secondary", href: api.report(patient.id, { ...period, format: "pdf" }), download: "" }, "PDF"));
}
