// Webhook subscriptions (admin: all; relative: their own) with delivery logs.
import { api, items } from "../api.js";
import { h, clear, fmtTime, fmtNum, state, loading, toast, promptDialog, statusBadge, put, add } from "../ui.js";
import { patientName } from "../live.js";
import { errorState } from "../app.js";
import { showSecret } from "./devices.js";

const KINDS = ["fall", "wandering", "inactivity", "night_activity", "unusual_activity", "sensor_offline"];

export async function render(main, { session }) {
  add(main, h("h1", {}, "Webhook subscriptions"), loading());
  const body = h("div");
  let patients = [];
  async function load() {
    let subs;
    try {
      [subs, patients] = await Promise.all([api.webhooks().then(items), api.patients().then(items)]);
    } catch (e) { put(body, errorState(e, "The subscriptions")); return; }
    const names = new Map(patients.map(p => [p.id, patientName(p)]));
    put(body, 
      h("p", { class: "muted" }, "An endpoint receives the alerts of one patient, signed per the Standard Webhooks specification (headers webhook-id, webhook-timestamp, webhook-signature). The signing secret is shown once when you create the subscription. Try it with ", h("code", {}, "carewatch webhook-listen --secret …"), "."),
      h("div", { class: "toolbar" }, h("button", { type: "button", onclick: addSubscription, disabled: !patients.length }, "Add a subscription")),
      subs.length ? h("div", { class: "grid", id: "webhook-list" }, subs.map(s => card(s, names)))
        : state("empty", "No subscriptions yet", patients.length ? "Add an endpoint to be told about alerts." : "No patients are linked to your account."));
  }
  function card(s, names) {
    const log = h("div", { class: "table-wrap" });
    const details = h("details", {}, h("summary", {}, "Delivery log"), log);
    details.addEventListener("toggle", async () => {
      if (!details.open) return;
      put(log, loading());
      try {
        const ds = items(await api.deliveries(s.id));
        put(log, ds.length ? h("table", {}, h("thead", {}, h("tr", {}, ["Created", "Event", "Status", "Attempts", "Last HTTP status", "Attempt log"].map(c => h("th", {}, c)))),
          h("tbody", {}, ds.map(d => h("tr", {}, h("td", {}, fmtTime(d.created_at)), h("td", {}, d.event_type), h("td", {}, statusBadge(d.status)),
            h("td", {}, d.attempts), h("td", {}, d.last_status_code ?? "—"),
            h("td", {}, h("ol", { class: "audit" }, (d.log || []).map(a => h("li", {}, `${fmtTime(a.started_at)}: ${a.status_code ?? a.error ?? "?"} in ${fmtNum(a.latency_ms)} ms${a.response_head ? ` — ${a.response_head.slice(0, 80)}` : ""}`))))))))
          : state("empty", "No deliveries yet", "Use “Send test” to try the endpoint."));
      } catch (e) { put(log, errorState(e, "The delivery log")); }
    });
    return h("div", { class: "card", dataset: { subscriptionId: s.id } },
      h("h3", {}, s.url),
      h("dl", { class: "kv" },
        h("dt", {}, "Patient"), h("dd", {}, names.get(s.patient_id) || `patient ${s.patient_id}`),
        h("dt", {}, "Kinds"), h("dd", {}, s.kinds.length ? s.kinds.join(", ") : "all"),
        h("dt", {}, "Minimum severity"), h("dd", {}, s.min_severity),
        h("dt", {}, "Description"), h("dd", {}, s.description || "—"),
        h("dt", {}, "State"), h("dd", {}, s.disabled_at ? `disabled ${fmtTime(s.disabled_at)}: ${s.disabled_reason || ""}` : s.failing_since ? `failing since ${fmtTime(s.failing_since)}` : "active"),
        h("dt", {}, "Secret"), h("dd", {}, !s.secret_rotated_at ? "as created"
          : `rotated ${fmtTime(s.secret_rotated_at)}${s.previous_secret_expires_at && new Date(s.previous_secret_expires_at) > new Date() ? `; the old one also signs until ${fmtTime(s.previous_secret_expires_at)}` : ""}`)),
      h("div", { class: "toolbar" },
        h("button", { type: "button", class: "small", onclick: async () => { try { await api.testWebhook(s.id); toast("Test message queued", "ok"); } catch (e) { toast(e.message, "error"); } } }, "Send test"),
        h("button", { type: "button", class: "small secondary", onclick: () => rotate(s) }, "Rotate secret"),
        h("button", { type: "button", class: "small danger", onclick: async () => { if (!confirm(`Delete the subscription to ${s.url}?`)) return; try { await api.deleteWebhook(s.id); toast("Deleted", "ok"); load(); } catch (e) { toast(e.message, "error"); } } }, "Delete")),
      details);
  }
  async function rotate(s) {
    const v = await promptDialog(`New signing secret for ${s.url}`, [
      { name: "overlap_hours", label: "Keep signing with the old secret too for", type: "select", value: "24",
        options: [["0", "no time: replace it now"], ["1", "1 hour"], ["24", "24 hours"], ["168", "7 days"]].map(([value, label]) => ({ value, label })) }], "Rotate");
    if (!v) return;
    try {
      const r = await api.rotateWebhookSecret(s.id, Number(v.overlap_hours));
      showSecret("Secret rotated", "The new signing secret is shown only now. Give it to the receiver; until then the old one keeps working for the time you chose.", r.secret);
      await load();
    } catch (e) { toast(e.message, "error", 8000); }
  }
  async function addSubscription() {
    const v = await promptDialog("Add a webhook subscription", [
      { name: "patient_id", label: "Patient", type: "select", options: patients.map(p => ({ value: String(p.id), label: patientName(p) })) },
      { name: "url", label: "Endpoint URL (https://…)", type: "url", required: true },
      { name: "kinds", label: `Kinds (comma separated, empty = all: ${KINDS.join(", ")})` },
      { name: "min_severity", label: "Minimum severity", type: "select", options: ["info", "warning", "critical"].map(x => ({ value: x, label: x })), value: "warning" },
      { name: "description", label: "Description" }], "Create");
    if (!v) return;
    const kinds = v.kinds.split(",").map(x => x.trim()).filter(Boolean);
    try {
      const r = await api.createWebhook(Number(v.patient_id), { url: v.url, kinds, min_severity: v.min_severity, description: v.description });
      showSecret("Subscription created", "The signing secret is shown only now. Keep it with the receiver.", r.secret);
      await load();
    } catch (e) { toast(e.message, "error", 8000); }
  }
  await load();
  put(main, h("h1", {}, session.user.role === "relative" ? "My webhook subscriptions" : "Webhook subscriptions"), body);
}
