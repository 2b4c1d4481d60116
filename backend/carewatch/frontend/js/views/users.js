// Admin: users and roles, relatives linked to patients.
import { api, items } from "../api.js";
import { h, fmtTime, state, loading, toast, put, add } from "../ui.js";
import { formDialog } from "../form-dialog.js";
import { patientName } from "../live.js";
import { errorState } from "../app.js";

const ROLES = ["admin", "nurse", "relative"].map(r => ({ value: r, label: r }));

export async function render(main, { session }) {
  add(main, h("h1", {}, "Users and roles"), loading());
  const body = h("div");
  async function load() {
    let users, patients;
    try {
      [users, patients] = await Promise.all([api.users().then(items), api.patients().then(items)]);
    } catch (e) { put(body, errorState(e, "The user list")); return; }
    const links = new Map();
    await Promise.all(patients.map(async p => {
      try { for (const r of items(await api.relatives(p.id))) { if (!links.has(r.user_id)) links.set(r.user_id, []); links.get(r.user_id).push(p); } } catch { /* shown as none */ }
    }));
    put(body, 
      h("div", { class: "toolbar" }, h("button", { type: "button", onclick: () => addUser() }, "Add a user")),
      users.length ? h("div", { class: "table-wrap" }, h("table", { id: "users-table" },
        h("thead", {}, h("tr", {}, ["User", "Name", "Role", "Patients", "Created", "State", "Actions"].map(c => h("th", { scope: "col" }, c)))),
        h("tbody", {}, users.map(u => h("tr", { dataset: { userId: u.id } },
          h("td", {}, h("strong", {}, u.username)), h("td", {}, u.display_name || "—"), h("td", {}, u.role),
          h("td", {}, u.role === "relative" ? ((links.get(u.id) || []).map(patientName).join(", ") || h("span", { class: "muted" }, "none linked")) : h("span", { class: "muted" }, u.role === "nurse" ? "all" : "all (admin)")),
          h("td", {}, fmtTime(u.created_at)), h("td", {}, u.disabled_at ? `disabled ${fmtTime(u.disabled_at)}` : "active"),
          h("td", {}, h("div", { style: "display:flex;gap:.3rem;flex-wrap:wrap" },
            h("button", { type: "button", class: "small secondary", onclick: () => edit(u) }, "Edit"),
            u.role === "relative" ? h("button", { type: "button", class: "small secondary", onclick: () => link(u, patients) }, "Link patient") : null,
            u.id !== session.user.id ? h("button", { type: "button", class: "small secondary", onclick: () => act(() => api.updateUser(u.id, { disabled: !u.disabled_at }), u.disabled_at ? "User enabled" : "User disabled") }, u.disabled_at ? "Enable" : "Disable") : null)))))))
        : state("empty", "No users"));
  }
  const act = async (fn, ok) => { try { await fn(); toast(ok, "ok"); await load(); } catch (e) { toast(e.message, "error", 8000); } };
  // A form stays open until the server accepts it (each problem beside its field); then the list is reloaded.
  async function saved(form, ok) {
    if (await formDialog(form) === null) return;
    toast(ok, "ok");
    await load();
  }
  const displayName = value => ({ name: "display_name", label: "Name (optional, shown instead of the user name)", words: "The name", value });
  async function addUser() {
    await saved({
      title: "Add a user", submitLabel: "Add",
      fields: [
        { name: "username", label: "User name", words: "The user name", required: true, autocomplete: "off", hint: "Letters A–Z, digits and . _ @ - (no spaces)." },
        displayName(""),
        { name: "role", label: "Role", type: "select", options: ROLES, value: "nurse" },
        { name: "password", label: "Initial password", words: "The password", type: "password", required: true, requiredText: "Enter an initial password.", hint: "12 characters or more, hard to guess; the user changes it after logging in." },
      ],
      submit: v => api.createUser(v),
    }, "User added");
  }
  async function edit(u) {
    await saved({
      title: `Edit ${u.username}`, submitLabel: "Save",
      fields: [
        displayName(u.display_name),
        { name: "role", label: "Role", type: "select", options: ROLES, value: u.role },
        { name: "password", label: "New password (leave empty to keep)", words: "The new password", type: "password" },
      ],
      submit: v => api.updateUser(u.id, { display_name: v.display_name, role: v.role, ...(v.password ? { password: v.password } : {}) }),
    }, "User saved");
  }
  async function link(u, patients) {
    await saved({
      title: `Link ${u.username} to a patient`, submitLabel: "Link",
      fields: [
        { name: "patient_id", label: "Patient", type: "select", required: true, requiredText: "Add a patient first (under Devices).", options: patients.map(p => ({ value: String(p.id), label: patientName(p) })) },
        { name: "relation", label: "Relation (optional, e.g. daughter)", words: "The relation" },
      ],
      submit: v => api.linkRelative(Number(v.patient_id), u.id, v.relation),
    }, "Linked");
  }
  await load();
  put(main, h("h1", {}, "Users and roles"), body);
}
