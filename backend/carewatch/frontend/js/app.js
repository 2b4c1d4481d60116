// The dashboard shell: session, role-aware navigation, hash routing, the
// connection indicator; the annunciator (annunciator.js) polls the alerts.
import { api, items, mayHaveSession, on } from "./api.js";
import { h, clear, state, toast, put, add, fmtClock, promptDialog } from "./ui.js";
import { startAnnunciator, stopAnnunciator } from "./annunciator.js";
import { commonZone, hideZoneNote, setScreenZone, setSiteZone, showZoneNote } from "./zone.js";

export const session = { user: null };

const ROUTES = [
  [/^\/login$/, () => import("./views/login.js"), null],
  [/^\/$/, () => import("./views/overview.js"), ["admin", "nurse", "relative"]],
  [/^\/patients\/(\d+)$/, () => import("./views/patient.js"), ["admin", "nurse", "relative"]],
  [/^\/alerts$/, () => import("./views/alerts.js"), ["admin", "nurse", "relative"]],
  [/^\/admin\/devices$/, () => import("./views/devices.js"), ["admin"]],
  [/^\/admin\/devices\/(\d+)\/calibration$/, () => import("./views/calibration.js"), ["admin"]],
  [/^\/admin\/users$/, () => import("./views/users.js"), ["admin"]],
  [/^\/webhooks$/, () => import("./views/webhooks.js"), ["admin", "nurse", "relative"]],
];

const NAV = [
  ["#/", "Overview", ["admin", "nurse", "relative"]],
  ["#/alerts", "Alerts", ["admin", "nurse", "relative"]],
  ["#/admin/devices", "Devices", ["admin"]],
  ["#/admin/users", "Users", ["admin"]],
  ["#/webhooks", "Notifications", ["admin", "nurse", "relative"]],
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
  window.carewatchRouteAt = performance.now();  // where `carewatch bench dashboard` measures a view from
  const p = path();
  if (cleanup) { try { cleanup(); } catch { /* view already gone */ } cleanup = null; }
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
  setScreenZone(null);  // the site's zone until the view names its own (a patient page: the patient's)
  if (session.user) showZoneNote(); else hideZoneNote();
  for (const [re, load, roles] of ROUTES) {
    const m = p.match(re);
    if (!m) continue;
    if (roles && !roles.includes(session.user.role)) {
      put(main, state("error", "Not available", "Your account cannot open this page.", h("a", { href: "#/" }, "Back to the overview")));
      return;
    }
    const [mod] = await Promise.all([load(), session.user ? learnSiteZone() : null]);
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

let siteZoneKnown = null;

/** The zone most of the user's patients are in, once per session (in parallel with the first view's code). */
function learnSiteZone() {
  if (!siteZoneKnown) {
    siteZoneKnown = api.patients().then(r => { setSiteZone(commonZone(items(r))); setScreenZone(null); })
      .catch(() => { siteZoneKnown = null; });
  }
  return siteZoneKnown;
}

function forgetSiteZone() {
  siteZoneKnown = null;
  setSiteZone(null);
  hideZoneNote();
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
  stopAnnunciator();
  forgetSiteZone();
  renderNav();
  sessionStorage.setItem("carewatch.after", location.hash || "#/");
  sessionStorage.setItem("carewatch.expired", "1");
  location.hash = "#/login";
});

export async function loggedIn(user) {
  session.user = user;
  startAnnunciator(user);
  const after = sessionStorage.getItem("carewatch.after");
  sessionStorage.removeItem("carewatch.after");
  navigate(after && after !== "#/login" ? after : "#/");
}

// --- start -----------------------------------------------------------------------------------

let wired = false;

function wire() {
  if (wired) return;
  wired = true;
  document.getElementById("logout").addEventListener("click", async () => {
    try { await api.logout(); } catch { /* logged out anyway */ }
    session.user = null;
    stopAnnunciator();
    forgetSiteZone();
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
  const header = document.querySelector(".topbar");
  const menu = document.getElementById("menu-button");
  const setMenu = open => { header.classList.toggle("menu-open", open); menu.setAttribute("aria-expanded", String(open)); };
  menu.addEventListener("click", () => setMenu(!header.classList.contains("menu-open")));
  window.addEventListener("hashchange", () => setMenu(false));
  window.addEventListener("hashchange", route);
}

async function start() {
  wire();
  if (!mayHaveSession()) { session.user = null; route(); return; }
  // A page opened at a view (a bookmark, an e-mail's link) fetches the view's modules while /auth/me answers,
  // not after it.  (Not plotly.js: its evaluation would hold the main thread before the view has asked for
  // its data; the view loads it once its requests are on their way.)
  const view = ROUTES.find(([re]) => re.test(path()));
  if (view && view[2]) view[1]().catch(() => { /* route() says what failed */ });
  try {
    const me = await api.me();
    session.user = me.user || me;
    startAnnunciator(session.user);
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
