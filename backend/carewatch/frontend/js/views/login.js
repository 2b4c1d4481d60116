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
  form.addEventListener("submit", async ev => {
    ev.preventDefault();
    submit.disabled = true;
    error.textContent = "";
    try {
      window.carewatchTiming = { loginSubmit: performance.now() };
      const r = await api.login(user.value.trim(), pass.value);
      window.carewatchTiming.loginResponse = performance.now();
      const me = r && (r.user || (r.role ? r : null)) ? (r.user || r) : await api.me().then(m => m.user || m);
      await loggedIn(me);
    } catch (e) {
      error.textContent = e.status === 0 ? "The server is unreachable. Try again in a moment."
        : e.status === 429 ? "Too many attempts. Wait a few minutes and try again."
          : e.status === 401 || e.status === 400 || e.status === 422 ? "User name or password is wrong."
            : e.message;
      submit.disabled = false;
      pass.select();
    }
  });
  add(main, h("section", { class: "login card" }, h("h1", {}, "CareWatch"), h("p", { class: "muted" }, "Log in to see your patients."), form));
  user.focus();
}
