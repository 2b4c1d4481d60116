// The staff's alarm controls: in the top bar the sound state with "Mute for
// 5 / 15 / 30 min" (a mute is itself shown: "Sound muted until 22:45 —
// Unmute") and the alarm settings; below the banner, the one-click prompt that
// lets the browser play the alarm, and a one-line question about desktop
// notifications: asked once per browser (an answer or "Not now" is remembered;
// Alarm settings can still turn them on).
import { h, clear, fmtClock, put } from "./ui.js";
import {
  audioState, muteFor, mutedUntil, onSoundChange, playTone, repeatSeconds, setRepeatSeconds, unlockAudio, unmute,
  MUTE_CHOICES_MIN, REPEAT_CHOICES_S,
} from "./alarm-sound.js";

const NOTIFY_ASKED_KEY = "carewatch.alarm.notifyAsked";  // localStorage: remembered across sessions
const notifyAsked = () => localStorage.getItem(NOTIFY_ASKED_KEY) === "1";
const rememberAsked = () => localStorage.setItem(NOTIFY_ASKED_KEY, "1");
let shown = false;
let signature = null;

export function showAlarmControls() {
  shown = true;
  signature = null;
  refreshAlarmControls();
}

export function hideAlarmControls() {
  shown = false;
  signature = null;
  for (const id of ["alarm-control", "alarm-prompt"]) {
    const el = document.getElementById(id);
    clear(el);
    el.hidden = true;
  }
}

// Any click or key on the page may start the audio (browsers allow it from a user gesture).
for (const type of ["pointerdown", "keydown"]) {
  document.addEventListener(type, () => { if (shown && audioState() !== "running") unlockAudio(); }, { capture: true });
}
onSoundChange(() => refreshAlarmControls());

const notifications = () => ("Notification" in window ? Notification.permission : "unsupported");

/** Redraw only when something shown changed, so focus stays on the control being used. */
export function refreshAlarmControls() {
  if (!shown) return;
  const until = mutedUntil();
  const next = [until && until.getTime(), audioState(), repeatSeconds(), notifications(), notifyAsked()].join("|");
  if (next === signature) return;
  signature = next;
  drawControl(until);
  drawPrompt();
}

/** A selector that finds the same control again after a redraw (keyboard users keep their place). */
function focusKey(el) {
  if (el.id) return `#${el.id}`;
  if (el.dataset.muteMinutes) return `[data-mute-minutes="${el.dataset.muteMinutes}"]`;
  if (el.dataset.action) return `[data-action="${el.dataset.action}"]`;
  return null;
}

function drawControl(until) {
  const box = document.getElementById("alarm-control");
  const settingsOpen = Boolean(box.querySelector("details[open]"));
  const focused = box.contains(document.activeElement) ? focusKey(document.activeElement) : null;
  const blocked = audioState() !== "running";
  const state = until
    ? h("span", { id: "alarm-state", class: "alarm-state is-muted", dataset: { muted: "1" } },
      `Sound muted until ${fmtClock(until)} — `,
      h("button", { type: "button", id: "unmute", class: "small", onclick: unmute }, "Unmute"))
    : h("span", { id: "alarm-state", class: `alarm-state${blocked ? " is-blocked" : ""}`, dataset: { muted: "0" } },
      blocked ? "Sound blocked by the browser" : "Sound on");
  put(box,
    state,
    h("span", { class: "mute-choices", role: "group", "aria-label": "Mute the alarm sound" }, "Mute for",
      MUTE_CHOICES_MIN.map(m => h("button", { type: "button", class: "small secondary", dataset: { muteMinutes: m },
        title: `Mute the alarm sound for ${m} minutes`, onclick: () => muteFor(m) }, `${m} min`))),
    settings(settingsOpen));
  box.hidden = false;
  if (focused) (box.querySelector(focused) || box.querySelector("button")).focus();
}

function settings(open) {
  const current = repeatSeconds();
  const choices = REPEAT_CHOICES_S.includes(current) ? REPEAT_CHOICES_S : [...REPEAT_CHOICES_S, current].sort((a, b) => a - b);
  const repeat = h("select", { id: "alarm-repeat", onchange: ev => setRepeatSeconds(Number(ev.target.value)) },
    choices.map(s => h("option", { value: s, selected: s === current }, s < 60 ? `${s} s` : `${s / 60} min`)));
  return h("details", { class: "alarm-settings", open },
    h("summary", { id: "alarm-settings-toggle" }, "Alarm settings"),
    h("div", { class: "alarm-panel" },
      h("label", {}, "Repeat a critical alarm every", repeat),
      h("p", {}, "A warning sounds once, info alerts make no sound. Settings and mute apply to this browser."),
      notificationSetting(),
      h("button", { type: "button", class: "small secondary", id: "alarm-test", onclick: () => { unlockAudio(); playTone("warning"); } }, "Play a test sound")));
}

function notificationSetting() {
  const state = notifications();
  if (state === "granted") return h("p", { id: "notify-state" }, "Desktop notifications: on");
  if (state === "denied") return h("p", { id: "notify-state" }, "Desktop notifications: blocked (allow them in the browser's site settings)");
  if (state === "unsupported") return h("p", { id: "notify-state" }, "Desktop notifications: not supported by this browser");
  return h("p", { id: "notify-state" }, "Desktop notifications: off ", askButton());
}

function askButton() {
  return h("button", { type: "button", class: "small", dataset: { action: "allow-notifications" }, onclick: async () => {
    rememberAsked();
    try { await Notification.requestPermission(); } catch { /* the answer is read below */ }
    refreshAlarmControls();
  } }, "Allow desktop notifications");
}

function drawPrompt() {
  const box = document.getElementById("alarm-prompt");
  const blocked = audioState() !== "running";
  const askNotify = notifications() === "default" && !notifyAsked();
  if (!blocked && !askNotify) { clear(box); box.hidden = true; return; }
  // One short line each: the prompt must not push the residents' tiles off the screen.
  put(box,
    blocked ? h("div", { class: "prompt-row" },
      h("p", {}, h("strong", {}, "Alarm sound is off until you click. "), "Browsers let a page play sound only after a click on it."),
      h("button", { type: "button", id: "enable-sound", class: "small", onclick: () => unlockAudio() }, "Enable alarm sound")) : null,
    askNotify ? h("div", { class: "prompt-row", id: "notify-prompt" },
      h("p", {}, "Desktop notifications reach you while this tab is in the background."),
      askButton(),
      h("button", { type: "button", class: "secondary small", id: "notify-dismiss", title: "Don't ask again in this browser (Alarm settings can turn them on)",
        onclick: () => { rememberAsked(); refreshAlarmControls(); } }, "Not now")) : null);
  box.hidden = false;
}
