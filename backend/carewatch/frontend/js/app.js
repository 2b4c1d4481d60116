// The dashboard shell: session, role-aware navigation, hash routing, the
// connection indicator and the global new-alert watcher (polling).
import { api, on, items } from "./api.js";
import { h, clear, chime, state, toast, put, add, fmtClock, promptDialog } from "./ui.js";

const POLL_MS = Number(localStorage.getItem("carewatch.pollMs")) || 3000;

export const session = { user: null };

const ROUTES = [
  [/^\/login$/, () => import("./views/login.js"), null],
  [/^\/$/, () => import("./views/overview.js"), ["admin", "nurse", "relative"]],
  [/^\/patients\/(\d+)$/, () => import("./views/patient.js"), ["admin", "nurse", "relative"]],
  [/^\/alerts$/, () => import("./views/alerts.js"), ["admin", "nurse", "relative"]],
  [/^\/admin\/devices$/, () => import("./views/devices.js"), ["admin"]],
  [/^\/admin\/devices\/(\d+)\/calibration$/, () => import("./views/calibration.js"), ["admin"]],
  [/^\/admin\/users$/, () => import("./views/users.js"), ["admin"]],
  [/^\/webhooks$/, () => import("./views/webhooks.js"), ["admin", "relative"]],
];

const NAV = [
  ["#/", "Overview", ["admin", "nurse", "relative"]],
  ["#/alerts", "Alerts", ["admin", "nurse", "relative"]],
  ["#/admin/devices", "Devices", ["admin"]],
  ["#/admin/users", "Users", ["admin"]],
  ["#/webhooks", "Webhooks", ["admin", "relative"]],
];

let cleanup = null;
let renderSeq = 0;

export function navigate(hash) {
  if (location.hash === hash) route(); else location.hash = hash;
}

function path() {
  const p = location.hash.replace(/^#/, "") || "/";
  return p.split("?")[0];
}

export function hashParams() {
  const q = location.hash.split("?")[1] || "";
  return new URLSearchParams(q);
}

function renderNav() {
  const header = document.querySelector(".topbar");
  const nav = document.getElementById("nav");
  clear(nav);
  if (!session.user) { header.hidden = true; return; }
  header.hidden = false;
  const role = session.user.role;
  const here = "#" + path();
  for (const [href, label, roles] of NAV) {
    if (!roles.includes(role)) continue;
    const current = href === "#/" ? here === "#/" || here.startsWith("#/patients") : here.startsWith(href);
    add(nav, h("a", { href, "aria-current": current ? "page" : null }, role === "relative" && href === "#/" ? "My patients" : label));
  }
  document.getElementById("whoami").textContent = `${session.user.display_name || session.user.username} (${role})`;
}

async function route() {
  const seq = ++renderSeq;
  const p = path();
  if (cleanup) { try { cleanup(); } catch (_) { /* view already gone */ } cleanup = null; }
  const main = document.getElementById("main");
  delete main.dataset.ready;
  delete main.dataset.renderMs;
  delete main.dataset.readyAt;
  if (!session.user && p !== "/login") {
    sessionStorage.setItem("carewatch.after", location.hash || "#/");
    location.hash = "#/login";
    return;
  }
  renderNav();
  for (const [re, load, roles] of ROUTES) {
    const m = p.match(re);
    if (!m) continue;
    if (roles && !roles.includes(session.user.role)) {
      put(main, state("error", "Not available", "Your account cannot open this page.", h("a", { href: "#/" }, "Back to the overview")));
      return;
    }
    const mod = await load();
    if (seq !== renderSeq) return;
    clear(main);
    main.focus({ preventScroll: true });
    try {
      cleanup = (await mod.render(main, { params: m.slice(1), session, query: hashParams() })) || null;
    } catch (e) {
      if (seq !== renderSeq) return;
      put(main, errorState(e));
    }
    return;
  }
  put(main, state("empty", "Page not found", null, h("a", { href: "#/" }, "Back to the overview")));
}

/** An error as a clear state: unreachable / expired / not found / other. */
export function errorState(e, what = "This page") {
  if (e && e.status === 0) return state("error", "Server unreachable", "The CareWatch server did not answer. The page retries automatically.");
  if (e && e.status === 401) return state("error", "Session expired", "Please log in again.", h("a", { href: "#/login" }, "Log in"));
  if (e && e.status === 404) return state("error", "Not found", `${what} does not exist or you have no access to it.`, h("a", { href: "#/" }, "Back to the overview"));
  if (e && e.status === 403) return state("error", "Not allowed", "Your account cannot do this.");
  return state("error", "Something went wrong", (e && e.message) || String(e));
}

// --- connection state ----------------------------------------------------------------------

let unreachable = false;
let lastContact = null;
on("unreachable", () => {
  unreachable = true;
  const el = document.getElementById("conn");
  el.textContent = `Server unreachable — retrying${lastContact ? `; shown data is from ${fmtClock(lastContact)} or older` : ""}`;
  el.className = "conn down";
  document.body.classList.add("offline");
});
on("reachable", () => {
  lastContact = new Date();
  if (!unreachable) return;
  unreachable = false;
  document.body.classList.remove("offline");
  const el = document.getElementById("conn");
  el.textContent = "";
  el.className = "conn";
  toast("Connection restored", "ok");
});
on("unauthorized", () => {
  if (!session.user) return;
  session.user = null;
  stopWatcher();
  renderNav();
  sessionStorage.setItem("carewatch.after", location.hash || "#/");
  sessionStorage.setItem("carewatch.expired", "1");
  location.hash = "#/login";
});

// --- new-alert watcher ---------------------------------------------------------------------

let known = null;
let watcher = null;

export function soundEnabled() { return localStorage.getItem("carewatch.sound") === "1"; }

async function pollAlerts() {
  try {
    const list = items(await api.alerts({ status: "open", limit: 500 }));
    const ids = new Set(list.map(a => a.id));
    if (known) {
      const fresh = list.filter(a => !known.has(a.id));
      if (fresh.length) announce(fresh);
    }
    known = ids;
    window.dispatchEvent(new CustomEvent("carewatch:alerts", { detail: list }));
  } catch (_) { /* the connection indicator shows it */ }
}

const patientNames = new Map();

/** Views that load the patient list share the names (the alert banner names the patient). */
export function rememberPatients(list) {
  for (const p of list) patientNames.set(p.id, p.display_name);
}

async function announce(fresh) {
  const banner = document.getElementById("alert-banner");
  const worst = fresh.slice().sort((a, b) => rank(b.severity) - rank(a.severity))[0];
  if (!patientNames.has(worst.patient_id)) {
    try { rememberPatients(items(await api.patients())); } catch (_) { /* the id will do */ }
  }
  const who = patientNames.get(worst.patient_id) || `patient ${worst.patient_id}`;
  put(banner, 
    h("span", {}, `New ${worst.severity} alert: ${worst.summary || worst.kind} — ${who}`, fresh.length > 1 ? ` (+${fresh.length - 1} more)` : ""),
    h("a", { href: `#/patients/${worst.patient_id}`, class: "button small secondary" }, "Open patient"),
    h("a", { href: "#/alerts", class: "button small secondary" }, "All alerts"),
    h("button", { type: "button", class: "small", onclick: () => { banner.hidden = true; } }, "Dismiss"));
  banner.hidden = false;
  banner.dataset.alertId = worst.id;
  if (soundEnabled()) chime();
}

function rank(s) { return { critical: 3, warning: 2, info: 1 }[s] || 0; }

function startWatcher() {
  stopWatcher();
  known = null;
  pollAlerts();
  watcher = setInterval(pollAlerts, POLL_MS);
}
function stopWatcher() { if (watcher) clearInterval(watcher); watcher = null; }

export async function loggedIn(user) {
  session.user = user;
  startWatcher();
  const after = sessionStorage.getItem("carewatch.after");
  sessionStorage.removeItem("carewatch.after");
  navigate(after && after !== "#/login" ? after : "#/");
}

// --- start -----------------------------------------------------------------------------------

let wired = false;

function wire() {
  if (wired) return;
  wired = true;
  const sound = document.getElementById("sound");
  sound.checked = soundEnabled();
  sound.addEventListener("change", () => {
    localStorage.setItem("carewatch.sound", sound.checked ? "1" : "0");
    if (sound.checked) chime();
  });
  document.getElementById("logout").addEventListener("click", async () => {
    try { await api.logout(); } catch (_) { /* logged out anyway */ }
    session.user = null;
    stopWatcher();
    document.getElementById("alert-banner").hidden = true;
    renderNav();
    location.hash = "#/login";
  });
  document.getElementById("password-change").addEventListener("click", async () => {
    const v = await promptDialog("Change your password", [
      { name: "current", label: "Current password", type: "password", required: true },
      { name: "next", label: "New password (12+ characters, hard to guess)", type: "password", required: true }], "Change");
    if (!v) return;
    try {
      await api.changePassword(v.current, v.next);
      toast("Password changed; your other sessions were logged out", "ok");
    } catch (e) {
      toast(e.status === 403 ? "The current password is wrong" : `Could not change the password: ${e.message}`, "error", 8000);
    }
  });
  window.addEventListener("hashchange", route);
}

async function start() {
  wire();
  try {
    const me = await api.me();
    session.user = me.user || me;
    startWatcher();
  } catch (e) {
    session.user = null;
    if (e.status === 0) {
      put(document.getElementById("main"), errorState(e));
      setTimeout(start, 5000);
      return;
    }
  }
  route();
}

start();
