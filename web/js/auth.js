// The API token: asked for once per browser tab, kept in sessionStorage (gone when the
// tab closes), sent as `Authorization: Bearer` on every request. Never put in a URL.
// A 401 forgets it and asks again.

import { $ } from "./state.js";

const KEY = "sitetrack.token";
let waiting = null;

export function token() {
  return sessionStorage.getItem(KEY);
}

export function authHeaders() {
  const t = token();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

// Resolves once a token is known, showing the login dialog if none is.
export function ensureToken(message) {
  if (token()) return Promise.resolve(token());
  if (waiting) return waiting;
  const dialog = $("login");
  $("login-message").textContent = message || "This site needs an API token (site-server token create, or the demo's admin.token).";
  waiting = new Promise((resolve) => {
    $("login-form").addEventListener("submit", function onSubmit(e) {
      e.preventDefault();
      const value = $("login-token").value.trim();
      if (!value) return;
      sessionStorage.setItem(KEY, value);
      $("login-form").removeEventListener("submit", onSubmit);
      dialog.close();
      waiting = null;
      resolve(value);
    });
  });
  if (!dialog.open) dialog.showModal();
  return waiting;
}

// The server refused the token: forget it and ask again.
export function rejected(status) {
  sessionStorage.removeItem(KEY);
  return ensureToken(status === 403 ? "That token lacks the scope this needs; give another." : "That token was refused; give another.");
}
