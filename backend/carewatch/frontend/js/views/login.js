import { api } from "../api.js";
import { h, add } from "../ui.js";
import { loggedIn, session, navigate } from "../app.js";

export async function render(main) {
  if (session.user) { navigate("#/"); return; }
  const expired = sessionStorage.getItem("carewatch.expired");
  sessionStorage.removeItem("carewatch.expired");
  const error = h("p", { class: "error-text", role: "alert", id: "login-error" }, expired ? "Your session expired. Please log in again." : "");
  const user = h("input", { name: "username", id: "username", autocomplete: "username", required: true, autofocus: true });
  const pass = h("input", { name: "password", id: "password", type: "password", autocomplete: "current-password", required: true });
  const submit = h("button", { type: "submit" }, "Log in");
  const form = h("form", { "aria-describedby": "login-error" },
    h("label", { for: "username" }, "User name", user),
    h("label", { for: "password" }, "Password", pass),
    submit, error);
  let countdown = null;
  /**
   * The throttle's real wait (the problem's retry_after_s, as its Retry-After), counted down once a second.
   * A screen reader hears the first and the last sentence, not every second in between.
   */
  function throttled(retryAfterS) {
    if (!Number.isFinite(retryAfterS) || retryAfterS <= 0) { error.textContent = "Too many attempts: wait a moment and try again."; return; }
    const until = Date.now() + retryAfterS * 1000;
    const tick = first => {
      const left = Math.ceil((until - Date.now()) / 1000);
      if (left <= 0) { error.removeAttribute("aria-live"); error.textContent = "You can try again now."; countdown = null; return; }
      if (!first) error.setAttribute("aria-live", "off");
      error.textContent = `Too many attempts: try again in ${waitWords(left)}.`;
      countdown = setTimeout(tick, until - Date.now() - (left - 1) * 1000, false);
    };
    error.removeAttribute("aria-live");
    tick(true);
  }
  form.addEventListener("submit", async ev => {
    ev.preventDefault();
    clearTimeout(countdown);
    error.removeAttribute("aria-live");
    submit.disabled = true;
    error.textContent = "";
    try {
      window.carewatchTiming = { loginSubmit: performance.now() };
      const r = await api.login(user.value.trim(), pass.value);
      window.carewatchTiming.loginResponse = performance.now();
      const me = r && (r.user || (r.role ? r : null)) ? (r.user || r) : await api.me().then(m => m.user || m);
      await loggedIn(me);
    } catch (e) {
      if (e.status === 429) throttled(Number(e.problem.retry_after_s));
      else {
        error.textContent = e.status === 0 ? "The server is unreachable. Try again in a moment."
          : e.status === 401 || e.status === 400 || e.status === 422 ? "User name or password is wrong."
            : e.message;
      }
      submit.disabled = false;
      pass.select();
    }
  });
  add(main, h("section", { class: "login card" }, h("h1", {}, "CareWatch"), h("p", { class: "muted" }, "Log in to see your patients."), form));
  user.focus();
}

/** "3 seconds", "1 second", "2 minutes and 5 seconds". */
export function waitWords(seconds) {
  const unit = (n, word) => `${n} ${word}${n === 1 ? "" : "s"}`;
  if (seconds < 60) return unit(seconds, "second");
  const m = Math.floor(seconds / 60), r = seconds % 60;
  return r ? `${unit(m, "minute")} and ${unit(r, "second")}` : unit(m, "minute");
}
