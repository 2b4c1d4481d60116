// The alarm sound: Web Audio tones (no sound file to load), the per-browser
// settings (how often a critical alarm repeats, muted until when) and a record
// of what was played — window.__carewatchAlarm and body[data-alarm-plays] —
// so a test can tell that the sound was requested.

const REPEAT_KEY = "carewatch.alarm.repeatS";
const MUTE_KEY = "carewatch.alarm.mutedUntil";
export const DEFAULT_REPEAT_S = 30;
export const REPEAT_CHOICES_S = [10, 30, 60, 120];
export const MUTE_CHOICES_MIN = [5, 15, 30];

// [frequency Hz, start s, length s]: critical is three fast high pulses, warning two lower ones.
const TONES = {
  critical: [[988, 0, 0.18], [988, 0.25, 0.18], [988, 0.5, 0.18], [740, 0.85, 0.3]],
  warning: [[660, 0, 0.25], [523, 0.35, 0.35]],
};

export const played = { plays: 0, lastSeverity: null, lastAt: null, audio: "unavailable" };
window.__carewatchAlarm = played;

let ctx = null;
const listeners = [];

/** Called whenever the sound state changes: muted, unmuted, interval, audio allowed or blocked. */
export function onSoundChange(fn) { listeners.push(fn); }

function changed() {
  played.audio = audioState();
  for (const fn of listeners) fn();
}

// Another tab of this browser changed the settings: they are per browser, so follow.
window.addEventListener("storage", ev => { if (ev.key === REPEAT_KEY || ev.key === MUTE_KEY) changed(); });

let siteRepeatS = DEFAULT_REPEAT_S;

/** The site's default (GET /site alarm_repeat_s); a browser's own choice still wins. */
export function setSiteRepeatSeconds(s) {
  if (s > 0) siteRepeatS = s;
  changed();
}

export function repeatSeconds() {
  const s = Number(localStorage.getItem(REPEAT_KEY));
  return s > 0 ? s : siteRepeatS;
}

export function setRepeatSeconds(s) {
  localStorage.setItem(REPEAT_KEY, String(s));
  changed();
}

/** The end of the mute as a Date, or null when the sound is on. */
export function mutedUntil() {
  const until = Number(localStorage.getItem(MUTE_KEY));
  return until > Date.now() ? new Date(until) : null;
}

export function muteFor(minutes) {
  localStorage.setItem(MUTE_KEY, String(Date.now() + minutes * 60000));
  changed();
}

export function unmute() {
  localStorage.removeItem(MUTE_KEY);
  changed();
}

/** "running" (sound can play), "suspended" (the browser waits for a click), "unavailable". */
export function audioState() {
  return ctx ? ctx.state : "unavailable";
}

/**
 * Create or resume the audio context.  Browsers start it suspended until the
 * user has interacted with the page; called from a click it is allowed.
 */
export function unlockAudio() {
  try {
    if (!ctx) {
      ctx = new (window.AudioContext || window.webkitAudioContext)();
      ctx.addEventListener("statechange", changed);
    }
    if (ctx.state === "suspended") ctx.resume().catch(() => { /* still blocked: the prompt stays */ });
  } catch {
    ctx = null;  // no audio device: the banner and the title remain
  }
  changed();
}

/** Play the tone of a severity now; false when the browser does not let the page play sound. */
export function playTone(severity) {
  if (audioState() !== "running" || !TONES[severity]) return false;
  const t0 = ctx.currentTime + 0.02;
  for (const [freq, start, length] of TONES[severity]) {
    const osc = ctx.createOscillator();
    const gain = ctx.createGain();
    osc.type = severity === "critical" ? "square" : "sine";
    osc.frequency.value = freq;
    gain.gain.setValueAtTime(0.0001, t0 + start);
    gain.gain.exponentialRampToValueAtTime(0.25, t0 + start + 0.02);
    gain.gain.exponentialRampToValueAtTime(0.0001, t0 + start + length);
    osc.connect(gain).connect(ctx.destination);
    osc.start(t0 + start);
    osc.stop(t0 + start + length + 0.02);
  }
  played.plays += 1;
  played.lastSeverity = severity;
  played.lastAt = new Date().toISOString();
  document.body.dataset.alarmPlays = String(played.plays);
  document.body.dataset.alarmLastSeverity = severity;
  return true;
}
