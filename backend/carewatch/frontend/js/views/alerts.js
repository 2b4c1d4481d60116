// All alerts across patients: filter, sort, bulk acknowledge, audit trail.
import { api, items } from "../api.js";
import { h, clear, state, loading, toast, severityBadge, promptDialog, SEVERITY_ORDER, put, add } from "../ui.js";
import { alertButtons, alertDetails, alertLook, alertOutcome, alertStatusBadge, canAct } from "../alert-actions.js";
import { alertHeadline, alertTime, kindLabel, openTimes } from "../alert-text.js";
import { patientName, roomWords } from "../live.js";
import { errorState } from "../app.js";
import { alertsSignature } from "../annunciator.js";

const STATUS_FILTERS = [["open", "open (unacknowledged)"], ["acknowledged", "acknowledged"], ["unresolved", "unresolved"], ["resolved", "resolved"], ["all", "all"]];

export async function render(main, { session, query }) {
  add(main, h("h1", {}, "Alerts"), loading("Loading alerts…"));
  let names = new Map();
  try {
    names = new Map(items(await api.patients()).map(p => [p.id, patientName(p)]));
  } catch (e) {
    put(main, h("h1", {}, "Alerts"), errorState(e, "The alert list"));
    return;
  }
  const f = {
    status: h("select", { "aria-label": "Status", id: "f-status" }, STATUS_FILTERS.map(([v, label]) => h("option", { value: v, selected: v === (query.get("status") || "open") }, label))),
    severity: h("select", { "aria-label": "Severity", id: "f-severity" }, h("option", { value: "" }, "any severity"), ["critical", "warning", "info"].map(v => h("option", { value: v }, v))),
    kind: h("select", { "aria-label": "Kind", id: "f-kind" }, h("option", { value: "" }, "any kind")),
    patient: h("select", { "aria-label": "Patient", id: "f-patient" }, h("option", { value: "" }, "all patients"), [...names].map(([id, n]) => h("option", { value: id }, n))),
  };
  const sort = { key: "severity", dir: -1 };
  const selectAll = h("input", { type: "checkbox", "aria-label": "Select all shown alerts" });
  const bulk = h("button", { type: "button", id: "bulk-ack", disabled: true }, "Acknowledge selected");
  const count = h("span", { class: "muted", role: "status" });
  const tbody = h("tbody");
  const table = h("table", { id: "alerts-table" }, h("thead", {}, h("tr", {},
    canAct(session) ? h("th", { scope: "col" }, selectAll) : null,
    ...[["severity", "Severity"], ["status", "Status"], ["patient", "Patient"], ["kind", "Kind"], ["summary", "What"], ["start_at", "Since"]].map(([k, label]) =>
      h("th", { scope: "col", "aria-sort": "none", dataset: { key: k } }, h("button", { type: "button", class: "sort", onclick: () => { sort.dir = sort.key === k ? -sort.dir : -1; sort.key = k; draw(); } }, label))),
    h("th", { scope: "col" }, "Actions"))), tbody);
  const body = h("div", { class: "table-wrap" }, table);
  put(main, h("h1", {}, "Alerts"),
    h("div", { class: "toolbar" }, Object.values(f).map(el => h("label", {}, el.getAttribute("aria-label"), el)), canAct(session) ? bulk : null, count),
    body);

  let all = [];
  let known = new Set();
  const selected = new Set();

  async function load() {
    const st = f.status.value;
    const params = { patient_id: f.patient.value || null, severity: f.severity.value || null, limit: 1000 };
    if (["open", "acknowledged", "resolved"].includes(st)) params.status = st;
    try {
      let list = items(await api.alerts(params));
      if (st === "unresolved") list = list.filter(a => a.status !== "resolved");
      if (f.severity.value) list = list.filter(a => a.severity === f.severity.value);
      const fresh = new Set(list.filter(a => known.size && !known.has(a.id)).map(a => a.id));
      known = new Set(list.map(a => a.id));
      all = list;
      const kinds = [...new Set(list.map(a => a.kind))].sort();
      const cur = f.kind.value;
      put(f.kind, h("option", { value: "" }, "any kind"), kinds.map(k => h("option", { value: k, selected: k === cur }, kindLabel(k))));
      draw(fresh);
    } catch (e) {
      put(tbody, h("tr", {}, h("td", { colspan: 8 }, errorState(e, "The alert list"))));
    }
  }

  function value(a, k) {
    if (k === "severity") return SEVERITY_ORDER[a.severity] || 0;
    if (k === "status") return ["open", "acknowledged", "resolved"].indexOf(a.status);
    if (k === "patient") return names.get(a.patient_id) || "";
    if (k === "start_at") return new Date(a.start_at).getTime();
    return a[k] || "";
  }

  function draw(fresh = new Set()) {
    const list = all.filter(a => !f.kind.value || a.kind === f.kind.value).sort((a, b) => {
      const va = value(a, sort.key), vb = value(b, sort.key);
      return (va < vb ? -1 : va > vb ? 1 : 0) * sort.dir || new Date(b.start_at) - new Date(a.start_at);
    });
    for (const th of table.querySelectorAll("th[data-key]")) th.setAttribute("aria-sort", th.dataset.key === sort.key ? (sort.dir > 0 ? "ascending" : "descending") : "none");
    for (const id of [...selected]) if (!list.some(a => a.id === id && a.status === "open")) selected.delete(id);
    clear(tbody);
    const unanswered = list.filter(a => a.status === "open").length;
    const acked = list.filter(a => a.status === "acknowledged").length;
    count.textContent = `${list.length} alert${list.length === 1 ? "" : "s"}` + (unanswered || acked ? `: ${unanswered} open · ${acked} acknowledged` : "");
    if (!list.length) {
      add(tbody, h("tr", {}, h("td", { colspan: 8 }, state("empty", "No alerts match", f.status.value === "open" ? "Nothing needs attention right now." : "Change the filters to see more."))));
    }
    for (const a of list) {
      const box = h("input", { type: "checkbox", "aria-label": `Select alert ${a.id}`, checked: selected.has(a.id), disabled: a.status !== "open",
        onchange: ev => { ev.target.checked ? selected.add(a.id) : selected.delete(a.id); bulk.disabled = !selected.size; } });
      add(tbody, h("tr", { class: `${alertLook(a)}${fresh.has(a.id) ? " is-new" : ""}`, dataset: { alertId: a.id, status: a.status } },
        canAct(session) ? h("td", {}, box) : null,
        h("td", {}, severityBadge(a.severity)),
        h("td", {}, alertStatusBadge(a)),
        h("td", {}, h("a", { href: `#/patients/${a.patient_id}` }, names.get(a.patient_id) || `Patient ${a.patient_id}`), a.patient_room ? h("div", { class: "muted" }, roomWords(a.patient_room, "room")) : null),
        h("td", {}, kindLabel(a.kind)),
        h("td", {}, h("div", { class: "alert-headline" }, alertHeadline(a)), alertOutcome(a), alertDetails(a)),
        h("td", {}, alertTime(a.start_at, a), h("div", { class: "muted" }, openTimes(a))),
        h("td", {}, alertButtons(a, session, load))));
    }
    bulk.disabled = !selected.size;
    selectAll.checked = false;
  }

  selectAll.addEventListener("change", () => {
    for (const a of all) if (a.status === "open" && (!f.kind.value || a.kind === f.kind.value)) selectAll.checked ? selected.add(a.id) : selected.delete(a.id);
    draw();
  });
  bulk.addEventListener("click", async () => {
    const ids = [...selected];
    const v = await promptDialog(`Acknowledge ${ids.length} alert${ids.length === 1 ? "" : "s"}`, [{ name: "note", label: "Note (optional, for all)", type: "textarea" }], "Acknowledge all");
    if (!v) return;
    bulk.disabled = true;
    let failed = 0;
    await Promise.all(ids.map(id => api.acknowledge(id, v.note).catch(() => { failed++; })));
    selected.clear();
    toast(failed ? `${ids.length - failed} acknowledged, ${failed} failed` : `${ids.length} alerts acknowledged`, failed ? "error" : "ok");
    await load();
  });
  for (const el of [f.status, f.severity, f.patient]) el.addEventListener("change", load);
  f.kind.addEventListener("change", () => draw());
  await load();
  let sig = null;
  const onAlerts = ev => { const s = alertsSignature(ev.detail); if (sig !== null && s !== sig) load(); sig = s; };
  window.addEventListener("carewatch:alerts", onAlerts);
  return () => window.removeEventListener("carewatch:alerts", onAlerts);
}
