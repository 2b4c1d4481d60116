// Wall-clock times in the patient's time zone for charts and ranges.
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

/** The patient's wall clock at an instant, as plotly's naive date string. */
export function wallTime(ms, tz) {
  const p = wallParts(ms instanceof Date ? ms.getTime() : ms, tz);
  return `${p.year}-${p.month}-${p.day} ${p.hour}:${p.minute}:${p.second}`;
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

/** Axis title naming the zone, e.g. "time (Europe/Berlin)". */
export function zoneAxisTitle(tz, what = "time") { return `${what} (${tz})`; }
