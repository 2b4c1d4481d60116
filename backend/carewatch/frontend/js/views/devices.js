// Admin: boards, their counters and assignments; patients; links to the calibration wizard.
import { api, items } from "../api.js";
import { h, fmtTime, fmtAgo, fmtNum, state, loading, toast, put, add } from "../ui.js";
import { browserZone, formDialog } from "../form-dialog.js";
import { patientName } from "../live.js";
import { errorState } from "../app.js";

// The board kinds of carewatch.signal.boards, in carers' words.
export const BOARD_KINDS = {
  imu: "IMU slipper board (accelerometer + gyroscope)",
  pair: "Two accelerometers (the paper's board)",
  single: "One accelerometer",
};

// The API's limits (devices/schemas.py): a radio ID is 32 bits; the pair's sensors lie 1 cm … 1 m apart.
const RADIO_ID_MAX = 2 ** 32 - 1;
const SEPARATION = {
  name: "separation_m", label: "Sensor separation, m (optional)", words: "The sensor separation", type: "number",
  min: 0.01, max: 1, step: 0.001, hint: "How far apart the two accelerometers are, 0.01–1 m: 0.1 is 10 cm.",
};

/** The patient form's fields, filled from `p`: the time zone is picked from the IANA list (type a city). */
function patientFields(p) {
  return [
    { name: "display_name", label: "Name", words: "The name", value: p.display_name, required: true, requiredText: "Enter the patient's name." },
    { name: "room", label: "Room (optional)", value: p.room },
    { name: "timezone", label: "Time zone", words: "The time zone", type: "zone", value: p.timezone, required: true, requiredText: "Choose the patient's time zone (type a city, e.g. Berlin).", hint: "Type a city or a region and pick the zone from the list." },
  ];
}

export async function render(main) {
  add(main, h("h1", {}, "Devices and patients"), loading());
  const body = h("div");
  async function load() {
    let devices, patients;
    try {
      [devices, patients] = await Promise.all([api.devices().then(items), api.patients().then(items)]);
    } catch (e) {
      put(body, errorState(e, "The device list"));
      return;
    }
    const names = new Map(patients.map(p => [p.id, patientName(p)]));
    const table = h("table", { id: "devices-table" },
      h("thead", {}, h("tr", {}, ["Board", "Radio id", "Kind and what it measures", "Last frame", "Frames", "Missing / CRC errors", "Worn by", "Actions"].map(c => h("th", { scope: "col" }, c)))),
      h("tbody", {}, devices.map(d => h("tr", { dataset: { deviceId: d.id } },
        h("td", {}, h("strong", {}, d.serial_number)),
        h("td", {}, d.radio_id),
        h("td", {}, h("strong", {}, BOARD_KINDS[d.kind] || d.kind),
          d.separation_m ? ` · ${Number((d.separation_m * 100).toFixed(1)).toLocaleString()} cm apart` : "",
          h("div", { class: "muted board-measures" }, d.measures),
          d.mount_warning ? h("div", { class: "warn mount-warning", role: "status" }, d.mount_warning) : null),
        h("td", {}, d.last_frame_at ? `${fmtTime(d.last_frame_at)} (${fmtAgo(d.last_frame_at)})` : "never"),
        h("td", {}, fmtNum(d.frames_stored)),
        h("td", {}, `${fmtNum(d.frames_missing)} in ${d.gaps} gaps / ${fmtNum(d.crc_errors)}`),
        h("td", {}, d.assignment ? h("a", { href: `#/patients/${d.assignment.patient_id}` }, names.get(d.assignment.patient_id) || `patient ${d.assignment.patient_id}`) : h("span", { class: "muted" }, "unassigned"),
          d.assignment ? h("div", { class: "muted" }, `since ${fmtTime(d.assignment.start_at)}`) : null),
        h("td", {}, h("div", { class: "actions", style: "display:flex;gap:.3rem;flex-wrap:wrap" },
          h("a", { class: "button small", href: `#/admin/devices/${d.id}/calibration` }, "Calibrate"),
          h("button", { type: "button", class: "small secondary", onclick: () => assign(d, patients) }, d.assignment ? "Reassign" : "Assign"),
          d.assignment ? h("button", { type: "button", class: "small secondary", onclick: () => unassign(d) }, "Unassign") : null,
          h("button", { type: "button", class: "small secondary", onclick: () => newKey(d) }, "New API key")))))));
    const ptable = h("table", { id: "patients-table" },
      h("thead", {}, h("tr", {}, ["Patient", "Room", "Time zone", "Devices"].map(c => h("th", { scope: "col" }, c)), h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions")))),
      h("tbody", {}, patients.map(p => h("tr", {},
        h("td", {}, h("a", { href: `#/patients/${p.id}` }, patientName(p))), h("td", {}, p.room || "—"), h("td", {}, p.timezone),
        h("td", {}, (p.status && p.status.devices || []).join(", ") || h("span", { class: "muted" }, "none")),
        h("td", {}, h("button", { type: "button", class: "small secondary", onclick: () => editPatient(p) }, "Edit"))))));
    put(body, 
      h("div", { class: "toolbar" }, h("button", { type: "button", onclick: addDevice }, "Register a board"), h("button", { type: "button", class: "secondary", onclick: addPatient }, "Add a patient")),
      h("h2", {}, "Boards"), devices.length ? h("div", { class: "table-wrap" }, table) : state("empty", "No boards registered yet", "Register a board with its serial number and radio id."),
      h("h2", {}, "Patients"), patients.length ? h("div", { class: "table-wrap" }, ptable) : state("empty", "No patients yet"));
  }
  const act = async (fn, ok) => { try { const r = await fn(); if (ok) toast(ok, "ok"); await load(); return r; } catch (e) { toast(e.message, "error", 8000); return null; } };
  // A form stays open until the server accepts it; then the lists are reloaded and a toast says what was done.
  async function saved(form, ok) {
    const r = await formDialog(form);
    if (r === null) return null;
    toast(ok, "ok");
    await load();
    return r;
  }
  async function assign(d, patients) {
    await saved({
      title: `Assign ${d.serial_number}`, submitLabel: "Assign",
      fields: [{ name: "patient_id", label: "Patient", type: "select", required: true, requiredText: "Add a patient first: there is nobody to give the board to.", options: patients.map(p => ({ value: String(p.id), label: patientName(p) })) }],
      submit: v => api.assign(d.id, { patient_id: Number(v.patient_id) }),
    }, "Board assigned");
  }
  async function unassign(d) { await act(() => api.unassign(d.id), "Assignment ended"); }
  async function newKey(d) {
    const r = await saved({
      title: `New API key for ${d.serial_number}`, submitLabel: "Create",
      fields: [{ name: "label", label: "Label (optional, e.g. the gateway it goes to)" }],
      submit: v => api.createDeviceKey(d.id, v.label),
    }, "API key created");
    if (r) showSecret("API key created", "Configure it in the gateway; it is shown only now.", r.secret);
  }
  async function addDevice() {
    await saved({
      title: "Register a board", submitLabel: "Register",
      fields: [
        { name: "serial_number", label: "Serial number", words: "The serial number", required: true, requiredText: "Enter the serial number printed on the board." },
        { name: "radio_id", label: "Radio ID", type: "number", integer: true, min: 0, max: RADIO_ID_MAX, required: true, requiredText: "Enter the board's radio ID (0 or more).", hint: "The number the board sends in every radio frame." },
        { name: "kind", label: "Kind", type: "select", options: Object.entries(BOARD_KINDS).map(([value, label]) => ({ value, label })), value: "imu" },
        { ...SEPARATION, shownWhen: v => v.kind === "pair" },
      ],
      submit: v => api.createDevice({ serial_number: v.serial_number, radio_id: v.radio_id, kind: v.kind, separation_m: v.separation_m ?? null }),
    }, "Board registered");
  }
  async function addPatient() {
    await saved({ title: "Add a patient", submitLabel: "Add", fields: patientFields({ timezone: browserZone() }), submit: v => api.createPatient(v) }, "Patient added");
  }
  async function editPatient(p) {
    await saved({ title: `Edit ${patientName(p)}`, submitLabel: "Save", fields: patientFields(p), submit: v => api.updatePatient(p.id, v) }, "Patient saved");
  }
  await load();
  put(main, h("h1", {}, "Devices and patients"), body);
}

export function showSecret(title, note, secret) {
  const dlg = h("dialog", { class: "dialog", "aria-label": title },
    h("h2", {}, title), h("p", {}, note), h("p", { class: "secret", id: "secret" }, secret),
    h("div", { class: "dialog-actions" },
      h("button", { type: "button", class: "secondary", onclick: () => navigator.clipboard?.writeText(secret).then(() => toast("Copied", "ok")) }, "Copy"),
      h("button", { type: "button", onclick: () => dlg.close() }, "Done")));
  dlg.addEventListener("close", () => dlg.remove());
  document.body.append(dlg);
  dlg.showModal();
}
