// Wall-clock times in the patient's time zone for charts and ranges, and the
// one time-zone rule of the dashboard: every time on a screen reads in that
// screen's zone — the patient's on a patient page, otherwise the zone most of
// the patients are in (the site's) — named once, in one form, by the zone note
// under the top bar ("Times in Europe/Berlin (CET)"); a time in any other zone
// says so ("22:07 in UTC").  Never the browser's zone unlabelled.
//
// plotly.js draws date axes in the browser's zone and knows no other, so the
// charts are given naive "YYYY-MM-DD HH:MM:SS" strings of the patient's wall
// clock: every instant is formatted on its own, which keeps DST changes right.

const formatters = new Map();

function formatter(tz) {
  if (!formatters.has(tz)) {
    formatters.set(tz, new Intl.DateTimeFormat("en-CA", {
      timeZone: tz, hourCycle: "h23", year: "numeric", month: "2-digit", day: "2-digit",
      hour: "2-digit", minute: "2-digit", second: "2-digit",
    }));
  }
  return formatters.get(tz);
}

function wallParts(ms, tz) {
  const p = {};
  for (const { type, value } of formatter(tz).formatToParts(new Date(ms))) p[type] = value;
  return p;
}

// A zone's offset from UTC changes only at instants on the 15-minute grid (every offset in the tz database since
// 1970 is a whole number of quarter hours, and so are its changes), so one formatToParts per quarter hour gives the
// offset of every instant in it: a chart's thousands of points cost a few dozen Intl calls, not thousands.
const QUARTER = 900000;
const offsets = new Map();

function quarterOffset(ms, tz) {
  const key = `${tz}/${Math.floor(ms / QUARTER)}`;
  let offset = offsets.get(key);
  if (offset === undefined) {
    if (offsets.size > 20000) offsets.clear();
    offset = zoneOffsetMs(Math.floor(ms / QUARTER) * QUARTER, tz);
    offsets.set(key, offset);
  }
  return offset;
}

/** The patient's wall clock at an instant, as plotly's naive date string ("YYYY-MM-DD HH:MM:SS"). */
export function wallTime(ms, tz) {
  const t = ms instanceof Date ? ms.getTime() : ms;
  const wall = new Date(Math.floor(t / 1000) * 1000 + quarterOffset(t, tz));
  if (!(wall.getUTCFullYear() >= 1000 && wall.getUTCFullYear() <= 9999)) {  // toISOString's years: formatted by Intl
    const p = wallParts(t, tz);
    return `${p.year}-${p.month}-${p.day} ${p.hour}:${p.minute}:${p.second}`;
  }
  return wall.toISOString().slice(0, 19).replace("T", " ");
}

/** How far the zone's wall clock is ahead of UTC at an instant (ms). */
export function zoneOffsetMs(ms, tz) {
  const p = wallParts(ms, tz);
  const asUtc = Date.UTC(+p.year, +p.month - 1, +p.day, +p.hour, +p.minute, +p.second);
  return asUtc - Math.floor(ms / 1000) * 1000;
}

/** The instant (ms) a wall-clock time "YYYY-MM-DDTHH:MM" has in the zone. */
export function instantOf(wall, tz) {
  const [date, time = "00:00"] = wall.split(/[T ]/);
  const [y, mo, d] = date.split("-").map(Number);
  const [hh, mm] = time.split(":").map(Number);
  const naive = Date.UTC(y, mo - 1, d, hh, mm);
  // Two passes: the offset at the guess may differ from the offset at the answer near a DST change.
  let ms = naive - zoneOffsetMs(naive, tz);
  ms = naive - zoneOffsetMs(ms, tz);
  return ms;
}

/** The shift running at `now`: {start, end} (ms) from the site's local "HH:MM" start times. */
export function currentShift(shiftStarts, tz, now = Date.now()) {
  const today = wallTime(now, tz).slice(0, 10);
  const days = [-1, 0, 1].map(k => wallTime(instantOf(`${today}T12:00`, tz) + k * 86400000, tz).slice(0, 10));
  const starts = days.flatMap(day => shiftStarts.map(s => instantOf(`${day}T${s}`, tz))).sort((a, b) => a - b);
  const i = starts.findLastIndex(s => s <= now);
  return { start: starts[i], end: starts[i + 1] };
}

const BROWSER_ZONE = new Intl.DateTimeFormat().resolvedOptions().timeZone || "UTC";
let siteZone = null;
let screenZone = null;

const known = new Map();  // zone name → itself, or UTC when the browser does not know it

/** An IANA zone the browser knows, else UTC (a zone the browser lacks must not throw in every formatter). */
export function knownZone(tz) {
  if (!tz) return "UTC";
  if (!known.has(tz)) {
    let zone = "UTC";
    try { new Intl.DateTimeFormat("en-GB", { timeZone: tz }); zone = tz; } catch { /* not a zone this browser knows */ }
    known.set(tz, zone);
  }
  return known.get(tz);
}

/** The zone's one written form: "Europe/Berlin (CET)", "UTC" (its abbreviation at `at`, in one locale for everyone). */
export function zoneLabel(tz, at = Date.now()) {
  const zone = knownZone(tz);
  const abbr = new Intl.DateTimeFormat("en-GB", { timeZone: zone, timeZoneName: "short" })
    .formatToParts(new Date(at)).find(p => p.type === "timeZoneName")?.value;
  return !abbr || abbr === zone ? zone : `${zone} (${abbr})`;
}

/** The zone most of these patients are in (the first listed on a tie); null for none. */
export function commonZone(patients) {
  const n = new Map();
  for (const p of patients) { const z = knownZone(p.timezone); n.set(z, (n.get(z) || 0) + 1); }
  let best = null;
  for (const [z, k] of n) if (best === null || k > n.get(best)) best = z;
  return best;
}

/** The site's zone: most of the patients the user can see are in it (until known: the browser's). */
export function setSiteZone(tz) {
  const before = currentZone();
  siteZone = tz ? knownZone(tz) : null;
  if (currentZone() !== before) zoneChanged();
}

/** The zone the current screen's times read in: set by the view (a patient page: the patient's), else the site's. */
export function setScreenZone(tz) {
  const before = currentZone();
  screenZone = tz ? knownZone(tz) : null;
  drawZoneNote();
  if (currentZone() !== before) zoneChanged();
}

/** Tell what is drawn outside the views (the banner) that its times now read in another zone. */
function zoneChanged() { window.dispatchEvent(new CustomEvent("carewatch:zone", { detail: currentZone() })); }

export function currentZone() { return screenZone || siteZone || BROWSER_ZONE; }

/** The one line that names the screen's zone, just above the page (drawn again when the screen's zone changes). */
export function drawZoneNote() {
  let note = document.getElementById("zone-note");
  const main = document.getElementById("main");
  if (!note && main) {
    note = document.createElement("aside");  // a landmark of its own, beside the page's main
    note.id = "zone-note";
    note.className = "zone-note";
    note.setAttribute("aria-label", "Time zone");
    main.before(note);
  }
  if (note) note.textContent = `Times in ${zoneLabel(currentZone())}`;
  return note;
}

export function hideZoneNote() {
  const note = document.getElementById("zone-note");
  if (note) note.hidden = true;
}

export function showZoneNote() {
  const note = drawZoneNote();
  if (note) note.hidden = false;
}
