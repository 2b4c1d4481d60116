// ESLint (flat config) for the dashboard: plain ES modules in
// backend/carewatch/frontend/js, served as static files, no build step.
// Run: scripts/lint-js.sh  (or: npx eslint backend/carewatch/frontend/js)
import js from "@eslint/js";
import globals from "globals";

export default [
  {
    files: ["backend/carewatch/frontend/js/**/*.js"],
    languageOptions: {
      ecmaVersion: 2022,
      sourceType: "module",
      // Browser only. plotly.js is injected on first use by charts.js and is
      // always reached as window.Plotly, so it is deliberately not a global.
      globals: { ...globals.browser },
    },
    linterOptions: {
      reportUnusedDisableDirectives: "error",
    },
    rules: {
      ...js.configs.recommended.rules,
      // A medical dashboard must not fail silently: no coercion surprises,
      // no accidental globals, no swallowed values.
      eqeqeq: ["error", "always"],
      "no-var": "error",
      "prefer-const": "error",
      "no-implicit-globals": "error",
      // caughtErrors "all" (the default): a deliberately ignored error is
      // written `catch { /* why */ }`, so an unused `catch (e)` stands out.
      "no-unused-vars": ["error", { args: "after-used", caughtErrors: "all" }],
      "no-shadow": "error",
      "no-throw-literal": "error",
      "no-promise-executor-return": "error",
      // Not enabled: require-atomic-updates. On this code it reports DOM
      // dataset writes after an await (patient.js) and `sess = null` after an
      // awaited request (calibration.js), which are not races; even with
      // allowProperties it keeps flagging plain resets, so it would need
      // disables rather than fixes.
    },
  },
];
