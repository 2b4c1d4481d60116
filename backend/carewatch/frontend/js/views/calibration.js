// Admin: the six-position calibration wizard of one board, and its calibration history.
//
// Step by step: start a session; for each position (+x … -z) lay the board
// as told, wait for the live indicator to say "still", capture (the server
// takes the board's recent frames and checks they are still; radio frames
// that never arrived are missing samples, and when too few arrived the server
// says why — shown instead of "No frames", which means the board is silent).  When all six
// are in, the page shows a preview of the fit (the same closed-form fit as
// carewatch.signal.calibrate.fit_six_position, from the captured means);
// Accept stores it as a new calibration version (the server fits again and
// keeps its quality figures), Discard abandons the session.
import { BOARD_KINDS } from "./devices.js";
import { api, items } from "../api.js";
import { h, fmtTime, fmtNum, state, loading, toast, put, add } from "../ui.js";
import { errorState, hashParams } from "../app.js";

const ORIENTATIONS = ["+x", "-x", "+y", "-y", "+z", "-z"];
const G = 9.80665;
const STILL_POLL_MS = 1000;
// The indicator judges the same span a capture takes, so "still" means a capture now will be accepted.
const CAPTURE_S = 3;

export async function render(main, { params }) {
  const id = Number(params[0]);
  add(main, loading("Loading board…"));
  let device;
  try { device = await api.device(id); } catch (e) { put(main, errorState(e, "This board")); return; }

  const wizard = h("section", { class: "card", id: "wizard", "aria-labelledby": "h-wizard" });
  const history = h("section", { id: "history", "aria-labelledby": "h-history" });
  put(main, 
    h("p", {}, h("a", { href: "#/admin/devices" }, "← Devices")),
    h("h1", {}, `Calibration of board ${device.serial_number}`),
    h("p", { class: "muted" }, `${BOARD_KINDS[device.kind] || device.kind} · ${fmtNum(device.sampling_hz)} Hz · last frame ${device.last_frame_at ? fmtTime(device.last_frame_at) : "never"}`),
    h("p", { class: "board-measures" }, device.measures),
    device.mount_warning ? h("p", { class: "warn mount-warning", role: "status" }, device.mount_warning) : null,
    h("h2", { id: "h-wizard" }, "Calibrate"), wizard,
    h("h2", { id: "h-history" }, "History"), history);

  let sess = null;
  let stillTimer = null;
  let busy = false;
  let current = null;

  // Where the board is worn chooses the pipeline: a slipper is a foot (stride by stride), clothing a body.
  const wornSel = h("select", { id: "mount" },
    h("option", { value: "foot" }, "in a slipper (foot)"),
    h("option", { value: "body" }, "in clothing (body)"));
  const mountLabel = m => (m === "body" ? "clothing" : "slipper");

  async function loadHistory() {
    put(history, loading());
    try {
      const list = items(await api.calibrations(id)).sort((a, b) => b.version - a.version);
      if (!list.length) { put(history, state("empty", "Not calibrated yet", "The board uses nominal offsets and gains until a calibration is stored.")); return; }
      current = list[0];
      wornSel.value = (current.document && current.document.mount) || "foot";
      put(history, h("div", { class: "table-wrap" }, h("table", { id: "history-table" },
        h("thead", {}, h("tr", {}, ["Version", "Effective from", "Worn", "Method", "Max residual", "Misalignment", "Note", ""].map(c => h("th", { scope: "col" }, c)))),
        h("tbody", {}, list.map(c => h("tr", { dataset: { version: c.version } },
          h("td", {}, `v${c.version}`, c === current ? h("span", { class: "badge status-resolved", style: "margin-left:.4rem" }, "current") : null),
          h("td", {}, fmtTime(c.effective_from)),
          h("td", { class: "worn" }, mountLabel(c.document && c.document.mount)),
          h("td", {}, c.quality && c.quality.mount_changed_from ? `now worn in ${mountLabel(c.document.mount) === "slipper" ? "a slipper" : "clothing"} (v${c.quality.activated_from_version}'s fit)`
            : c.quality && c.quality.activated_from_version ? `rollback to v${c.quality.activated_from_version} (${c.quality.method || "?"})` : (c.quality && c.quality.method) || "—"),
          h("td", {}, c.quality && c.quality.max_residual_mps2 !== undefined ? `${fmtNum(c.quality.max_residual_mps2, 3)} m/s²` : "—"),
          h("td", {}, c.document && c.document.misalignment_rad !== undefined ? `${fmtNum(c.document.misalignment_rad * 180 / Math.PI, 2)}°` : "—"),
          h("td", {}, c.note || ""),
          h("td", {}, c === current ? null : h("button", { type: "button", class: "small secondary", onclick: () => rollback(c) }, `Roll back to v${c.version}`))))))));
    } catch (e) { put(history, errorState(e, "The calibration history")); }
  }

  async function rollback(c) {
    if (!confirm(`Make version ${c.version} current again? (It is stored as a new version; windows from now on use it.)`)) return;
    try { const r = await api.activateCalibration(id, c.version, { note: `rollback to v${c.version}` }); toast(`Version ${r.calibration.version} is current (copy of v${c.version})`, "ok"); await loadHistory(); }
    catch (e) { toast(e.message, "error", 8000); }
  }

  async function saveMount() {
    if (!current) { toast("Calibrate the board first; the calibration stores where it is worn", "error", 8000); return; }
    try {
      // From when the current fit applies: the windows analysed with the other pipeline are done again.
      const r = await api.activateCalibration(id, current.version,
        { mount: wornSel.value, requeue: true, effective_from: current.effective_from,
          note: `worn ${mountLabel(wornSel.value) === "slipper" ? "in a slipper" : "in clothing"}` });
      toast(`Stored as version ${r.calibration.version}; ${r.requeued_windows} windows queued for re-analysis`, "ok");
      await loadHistory();
    } catch (e) { toast(e.message, "error", 8000); }
  }

  // A refused capture says why in words, next to the button, until the next try (a toast alone is gone in 8 s).
  let refusedCapture = null;  // { orientation, text } of the six-position capture last refused
  const stillRefusal = h("p", { class: "error", id: "still-refusal", role: "alert", hidden: true });
  const refusalText = e => (e.problem && e.problem.refusal ? `Refused: ${e.message}` : `Failed: ${e.message}`);

  function stopStill() { if (stillTimer) clearInterval(stillTimer); stillTimer = null; }

  function startPanel() {
    stopStill();
    put(wizard,
      h("div", { class: "toolbar" },
        h("label", {}, "Worn ", wornSel),
        h("button", { type: "button", class: "secondary", id: "save-mount", onclick: saveMount }, "Save where it is worn")),
      h("p", { class: "muted" }, "A slipper board is analysed stride by stride (foot); a board in clothing as a rigid body. Every calibration stored here keeps this choice."),
      h("p", {}, "You need the board on a flat, steady table. The procedure takes each axis up and down in turn (six positions); each is captured from the last seconds of frames the board sent, and must be still."),
      h("button", { type: "button", id: "start-calibration", onclick: start }, "Start calibration"),
      h("h3", {}, "Quick: offsets only, from one still position"),
      h("p", { class: "muted" }, "Lay the board still with a known axis up; the offsets are fitted from its last 3 s of frames and the gains of the current calibration are kept."),
      h("div", { class: "toolbar" },
        h("label", {}, "Axis up", upSel),
        h("button", { type: "button", class: "secondary", id: "still-offsets", onclick: stillOffsets }, "Fit offsets from a still recording")),
      stillRefusal);
  }

  const upSel = h("select", { id: "still-up" }, ORIENTATIONS.map(o => h("option", { value: o, selected: o === "+z" }, o)));

  async function stillOffsets() {
    stillRefusal.hidden = true;
    stillRefusal.textContent = "";
    try {
      const r = await api.stillOffsets(id, { up: upSel.value, seconds: CAPTURE_S, note: `offsets, ${upSel.value} up`, mount: wornSel.value });
      toast(`Stored as version ${r.calibration.version}`, "ok");
      await loadHistory();
    } catch (e) {
      stillRefusal.textContent = `No new version stored. ${refusalText(e)}`;
      stillRefusal.hidden = false;
      toast(`Could not fit offsets: ${e.message}`, "error", 8000);
    }
  }

  async function start() {
    try { sess = await api.startSixPosition(id); setSessionInUrl(sess.id); draw(); } catch (e) { toast(e.message, "error", 8000); }
  }

  function setSessionInUrl(sid) {
    const base = `#/admin/devices/${id}/calibration`;
    history.dataset.session = sid ?? "";
    window.history.replaceState(null, "", sid ? `${base}?session=${sid}` : base);
  }

  function draw() {
    if (!sess) return startPanel();
    if (sess.status !== "open") {
      setSessionInUrl(null);
      sess = null;
      return startPanel();
    }
    const steps = h("ol", { class: "steps", "aria-label": "Positions" }, ORIENTATIONS.map((o, i) => {
      const cap = sess.captures[o];
      const cls = cap && cap.still ? "done" : o === sess.next ? "current" : "";
      return h("li", { class: `step ${cls}`, dataset: { orientation: o }, "aria-current": o === sess.next ? "step" : null },
        h("strong", {}, `${i + 1}. ${o[1]} axis ${o[0] === "+" ? "up" : "down"}`),
        h("div", { class: "muted" }, cap ? (cap.still ? `captured ✓ (${fmtNum(cap.duration_s, 1)} s)` : `not still: ${cap.reason}`) : "to do"));
    }));
    const indicator = h("div", { class: "still-indicator unknown", id: "still-indicator", role: "status", "aria-live": "polite" }, "Checking the board…");
    const gravity = h("p", { class: "muted", id: "gravity" });
    const capture = h("button", { type: "button", id: "capture", disabled: true }, sess.next ? `Capture ${sess.next}` : "Capture");
    const discard = h("button", { type: "button", class: "secondary", id: "discard", onclick: doDiscard }, "Discard");
    put(wizard, h("p", { class: "muted" }, `Session ${sess.id}, started by ${sess.created_by} ${fmtTime(sess.created_at)}`), steps);
    if (sess.next) {
      stopStill();
      add(wizard, h("div", { class: "card", style: "margin-top:1rem" },
        h("h3", { id: "instruction" }, `Step ${ORIENTATIONS.indexOf(sess.next) + 1} of 6 (${sess.next}): ${sess.instruction || sess.next}`),
        h("p", {}, "Keep your hands off the board while it is captured."),
        indicator, gravity,
        refusedCapture && refusedCapture.orientation === sess.next
          ? h("p", { class: "error", id: "capture-refusal", role: "alert" }, refusedCapture.text) : null,
        h("div", { class: "toolbar" }, capture, discard)));
      capture.addEventListener("click", () => doCapture(sess.next, capture));
      // While the board is silent the stillness check can only refuse (a 422 in the console every second):
      // watch the board's newest frame instead (GET /devices/{id}) and ask again once a new one arrived.
      let silentAt;  // the board's last_frame_at when it was found silent (null: never sent); undefined: sending
      const instant = t => (t ? Date.parse(t) : null);
      const poll = async () => {
        if (silentAt !== undefined) {
          try {
            if (instant((await api.device(id)).last_frame_at) === silentAt) return;
          } catch { return; }  // unreachable: the connection indicator says so
          silentAt = undefined;
        }
        try {
          const s = await api.stillness(id, { seconds: CAPTURE_S });
          indicator.className = `still-indicator ${s.still ? "still" : "moving"}`;
          indicator.textContent = s.still ? "Board is still — ready to capture" : `Board is moving (${s.reason || "not still"}) — wait`;
          indicator.dataset.still = s.still ? "1" : "0";
          indicator.dataset.refusal = "";
          gravity.textContent = `Measured: ${perSensor(s.gravity_mps2 || [])} m/s²` + (s.max_spread_mps2 !== null ? ` · spread ${fmtNum(s.max_spread_mps2, 3)} m/s²` : "")
            + (s.coverage !== undefined ? ` · ${fmtNum(s.coverage * 100, 0)} % of the samples arrived` : "")
            + (s.last_frame_at ? ` · last frame ${fmtTime(s.last_frame_at, { intl: { timeStyle: "medium" } })}` : "");
          capture.disabled = busy;
          capture.classList.toggle("secondary", !s.still);
        } catch (e) {
          // The server names why it cannot judge the board (RFC 9457 problem, type …/capture-refused):
          // only "no_frames" and "stale" mean the board is not sending; the others are poor reception.
          const refusal = (e.problem && e.problem.refusal) || "";
          const silent = refusal === "no_frames" || refusal === "stale";
          indicator.className = "still-indicator unknown";
          indicator.dataset.still = "0";
          indicator.dataset.refusal = refusal || "error";
          indicator.textContent = refusal === "stale" ? `No frames from the board for ${fmtNum(e.problem.silent_s)} s — switch it on and check the gateway`
            : refusal === "no_frames" ? "No frames from the board — switch it on and check the gateway"
            : refusal ? `Cannot tell whether the board is still: ${e.message}`
            : `Cannot check the board: ${e.message}`;
          gravity.textContent = "";
          capture.disabled = busy || silent;  // the capture itself says why if it is refused too
          capture.classList.add("secondary");
          if (silent) silentAt = instant(e.problem.last_frame_at);
        }
      };
      poll();
      stillTimer = setInterval(poll, STILL_POLL_MS);
    } else {
      stopStill();
      add(wizard, preview(sess), h("div", { class: "toolbar" },
        h("label", { style: "flex-direction:row;align-items:center;gap:.4rem" }, h("input", { type: "checkbox", id: "requeue" }), "Re-analyse windows recorded from now on"),
        h("input", { type: "text", id: "cal-note", placeholder: "Note (optional)", "aria-label": "Note" }),
        h("button", { type: "button", id: "accept", onclick: doAccept }, "Accept — store as new version"), discard));
    }
  }

  async function doCapture(orientation, btn) {
    busy = true; btn.disabled = true; btn.textContent = "Capturing…";
    refusedCapture = null;
    try {
      sess = await api.capture(id, sess.id, orientation, { seconds: CAPTURE_S });
      const cap = sess.captures[orientation];
      if (cap && !cap.still) toast(`${orientation} was not still (${cap.reason}); capture it again`, "error", 8000);
      else toast(`${orientation} captured`, "ok");
    } catch (e) {
      refusedCapture = { orientation, text: `${orientation} not captured. ${refusalText(e)}` };
      toast(e.problem && e.problem.refusal ? `Capture refused: ${e.message}` : `Capture failed: ${e.message}`, "error", 8000);
    }
    busy = false;
    draw();
  }

  async function doAccept() {
    const btn = document.getElementById("accept");
    btn.disabled = true;
    try {
      const r = await api.fit(id, sess.id, { note: document.getElementById("cal-note").value || null, requeue: document.getElementById("requeue").checked, mount: wornSel.value });
      const q = r.calibration.quality || {};
      sess = null;
      setSessionInUrl(null);
      put(wizard, h("div", { id: "accepted", role: "status" },
        h("p", {}, h("strong", {}, `Stored as version ${r.calibration.version}`), ` — max residual ${fmtNum(q.max_residual_mps2, 3)} m/s²`, r.requeued_windows ? `, ${r.requeued_windows} windows queued for re-analysis` : ""),
        docTable(r.calibration.document)), h("button", { type: "button", class: "secondary", onclick: startPanel }, "Calibrate again"));
      await loadHistory();
    } catch (e) { toast(`Fit failed: ${e.message}`, "error", 8000); btn.disabled = false; }
  }

  async function doDiscard() {
    if (!sess) return;
    try { await api.discard(id, sess.id); toast("Calibration discarded", "ok"); } catch (e) { toast(e.message, "error"); }
    sess = null; setSessionInUrl(null); startPanel();
  }

  const resume = hashParams().get("session");
  if (resume) {
    try { sess = await api.calibrationSession(id, Number(resume)); } catch { sess = null; }
  }
  draw();
  await loadHistory();
  return stopStill;
}

function perSensor(g) {
  const parts = [];
  for (let i = 0; i < g.length; i += 3) parts.push(`sensor ${i / 3 + 1} (${g.slice(i, i + 3).map(v => fmtNum(v, 2)).join(", ")})`);
  return parts.join(" · ");
}

/** The closed-form six-position fit (same as the server's) for the preview before Accept. */
export function fitPreview(captures) {
  const n = captures["+x"].mean_counts.length;
  const nSensors = n / 3;
  const zero = [], gain = [];
  for (let c = 0; c < n; c++) {
    const axis = "xyz"[c % 3];
    const up = captures[`+${axis}`].mean_counts[c], down = captures[`-${axis}`].mean_counts[c];
    zero.push((up + down) / 2);
    gain.push((up - down) / (2 * G));
  }
  const acc = o => {
    const m = captures[o].mean_counts.map((v, c) => (v - zero[c]) / gain[c]);
    return Array.from({ length: nSensors }, (_, s) => m.slice(3 * s, 3 * s + 3));
  };
  let misalignment = 0;
  if (nSensors === 2) {
    let re = 0, im = 0;
    for (const o of ["+x", "-x", "+y", "-y"]) {
      const a = acc(o);
      const d = Math.atan2(a[0][1], a[0][0]) - Math.atan2(a[1][1], a[1][0]);
      re += Math.cos(d); im += Math.sin(d);
    }
    misalignment = Math.atan2(im, re);
  }
  const residuals = {};
  let worst = 0;
  for (const o of ORIENTATIONS) {
    const a = acc(o), axis = "xyz".indexOf(o[1]);
    residuals[o] = a.map(v => {
      const mag = Math.hypot(...v) - G;
      const off = Math.hypot(...v.filter((_, i) => i !== axis));
      worst = Math.max(worst, Math.abs(mag));
      return { magnitude_error_mps2: mag, off_axis_mps2: off };
    });
  }
  return { zero, gain, misalignment, residuals, worst, nSensors };
}

function preview(sess) {
  const f = fitPreview(sess.captures);
  const names = Array.from({ length: f.zero.length }, (_, c) => `sensor ${Math.floor(c / 3) + 1} ${"xyz"[c % 3]}`);
  const bad = f.gain.some(g => g <= 0);
  return h("div", { id: "fit-preview" },
    h("h3", {}, "Fitted offsets and gains (preview)"),
    bad ? h("p", { class: "error-text", role: "alert" }, "A channel reads less with its axis up than down: axis labels or wiring swapped. Discard and check the board.") : null,
    h("div", { class: "table-wrap" }, h("table", {},
      h("thead", {}, h("tr", {}, ["Channel", "Offset (counts)", "Gain (counts per m/s²)"].map(c => h("th", { scope: "col" }, c)))),
      h("tbody", {}, names.map((nm, c) => h("tr", {}, h("td", {}, nm), h("td", {}, fmtNum(f.zero[c], 2)), h("td", {}, fmtNum(f.gain[c], 3))))))),
    h("h3", {}, "Residuals per position"),
    h("div", { class: "table-wrap" }, h("table", { id: "residuals" },
      h("thead", {}, h("tr", {}, h("th", {}, "Position"), Array.from({ length: f.nSensors }, (_, s) => [h("th", {}, `sensor ${s + 1}: |a| − g`), h("th", {}, `sensor ${s + 1}: off-axis`)]))),
      h("tbody", {}, ORIENTATIONS.map(o => h("tr", {}, h("td", {}, o), f.residuals[o].map(r => [h("td", {}, `${fmtNum(r.magnitude_error_mps2, 3)} m/s²`), h("td", {}, `${fmtNum(r.off_axis_mps2, 3)} m/s²`)])))))),
    h("dl", { class: "kv" },
      h("dt", {}, "Largest |a| − g"), h("dd", { id: "max-residual" }, `${fmtNum(f.worst, 3)} m/s²`, f.worst > 0.2 ? h("span", { class: "error-text" }, " — large: was the table level and the board still?") : ""),
      f.nSensors === 2 ? [h("dt", {}, "Misalignment of sensor 2"), h("dd", { id: "misalignment" }, `${fmtNum(f.misalignment * 180 / Math.PI, 2)}°`)] : null));
}

function docTable(doc) {
  if (!doc) return null;
  return h("dl", { class: "kv" },
    h("dt", {}, "Offsets (counts)"), h("dd", {}, (doc.zero_counts || []).map(v => fmtNum(v, 1)).join(", ")),
    h("dt", {}, "Gains (counts per m/s²)"), h("dd", {}, (doc.counts_per_mps2 || []).map(v => fmtNum(v, 3)).join(", ")),
    h("dt", {}, "Misalignment"), h("dd", {}, `${fmtNum((doc.misalignment_rad || 0) * 180 / Math.PI, 2)}°`));
}
