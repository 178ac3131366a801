// dyad's dashboard: the pages read without this script. It keeps runs that are queued or
// running up to date, by asking the API every two seconds, and swaps in a run's finished row
// (with its rMSE) from the page as the server renders it then; and it makes the pages' writes
// (forms with data-api-method) as the API's own calls, with the token typed once a browser
// session (sessionStorage) as the bearer header, showing the API's message when it refuses.
"use strict";

const POLL_MS = 2000;
const LIVE = new Set(["queued", "running"]);

function duration(seconds) {
  if (seconds === null || seconds === undefined || !isFinite(seconds) || seconds < 0) return "–";
  const s = Math.round(seconds);
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${s % 60} s`;
  return `${Math.floor(s / 3600)} h ${Math.floor((s % 3600) / 60)} min`;
}

async function refresh(row) {
  const reply = await fetch(`/api/v1/runs/${row.dataset.run}`, { headers: { Accept: "application/json" } });
  if (!reply.ok) return;
  const run = await reply.json();
  row.dataset.state = run.state;
  const state = row.querySelector("td.state span");
  state.textContent = run.state;
  state.className = `state ${run.state}`;
  row.querySelector("td.duration").textContent = duration(run.seconds);
  row.querySelector("td.jobs-executed").textContent = run.jobs.executed;
  row.querySelector("td.jobs-cached").textContent = run.jobs.cached;
  if (LIVE.has(run.state)) return;
  // Finished: the server's row, rMSE included (where the page still lists the run).
  const page = await fetch(window.location.href);
  if (!page.ok) return;
  const doc = new DOMParser().parseFromString(await page.text(), "text/html");
  const fresh = doc.getElementById(row.id);
  if (fresh) row.replaceWith(fresh);
}

function poll() {
  const rows = document.querySelectorAll("tr[data-run]");
  const live = Array.from(rows).filter((r) => LIVE.has(r.dataset.state));
  Promise.allSettled(live.map(refresh)).finally(() => {
    if (document.querySelector("tr[data-run][data-state='queued'], tr[data-run][data-state='running']")) {
      window.setTimeout(poll, POLL_MS);
    }
  });
}

const TOKEN_KEY = "dyad.token";

function token() {
  return window.sessionStorage.getItem(TOKEN_KEY);
}

// The token also rides as a session cookie (gone with the browser session) so that a server
// which needs a token for reads too can serve the pages; writes need the header.
function setToken(value) {
  if (value) {
    window.sessionStorage.setItem(TOKEN_KEY, value);
    document.cookie = `dyad_token=${encodeURIComponent(value)}; path=/; SameSite=Strict`;
  } else {
    window.sessionStorage.removeItem(TOKEN_KEY);
    document.cookie = "dyad_token=; path=/; SameSite=Strict; max-age=0";
  }
  showToken();
}

function showToken() {
  const form = document.getElementById("token-form");
  if (!form) return;
  const set = Boolean(token());
  form.hidden = false;
  document.getElementById("token-set").hidden = !set;
  document.getElementById("token-unset").hidden = set;
  document.getElementById("token-use").hidden = set;
  document.getElementById("token-forget").hidden = !set;
}

function tokenForm() {
  const form = document.getElementById("token-form");
  if (!form) return;
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const input = document.getElementById("token");
    setToken(input.value.trim());
    input.value = "";
  });
  document.getElementById("token-forget").addEventListener("click", () => setToken(null));
  showToken();
}

// `lstm.epochs = 2` lines as the API's overrides; a line that is not one names its number.
function overrides(text) {
  const out = {};
  text.split("\n").forEach((line, i) => {
    const l = line.trim();
    if (!l || l.startsWith("#")) return;
    const at = l.indexOf("=");
    const key = at > 0 ? l.slice(0, at).trim() : "";
    if (!key) throw new Error(`line ${i + 1} (${JSON.stringify(l)}): write one key = value a line, e.g. lstm.epochs = 2`);
    const raw = l.slice(at + 1).trim();
    try {
      out[key] = JSON.parse(raw);
    } catch {
      out[key] = raw.replace(/^'(.*)'$/, "$1");
    }
  });
  return out;
}

// The field a refusal belongs to: the one listing its error code, else the form itself.
function place(form, code) {
  for (const f of form.querySelectorAll("[data-errors]")) {
    if (f.dataset.errors.split(" ").includes(code)) return f;
  }
  return null;
}

function clearErrors(form) {
  form.querySelectorAll(".field-error[data-from-api]").forEach((e) => e.remove());
  form.querySelectorAll("[aria-invalid]").forEach((e) => {
    e.removeAttribute("aria-invalid");
    if (e.dataset.describedBy !== undefined) e.setAttribute("aria-describedby", e.dataset.describedBy);
  });
  form.querySelector(".form-error").textContent = "";
  form.querySelector(".form-status").textContent = "";
}

function showError(form, field, message) {
  if (!field) {
    form.querySelector(".form-error").textContent = message;
    return;
  }
  const p = document.createElement("p");
  p.className = "error field-error";
  p.id = `${field.id}-error`;
  p.dataset.fromApi = "";
  p.setAttribute("role", "alert");
  p.textContent = message;
  field.setAttribute("aria-invalid", "true");
  // The field's hint stays read with it, the message after it.
  if (field.dataset.describedBy === undefined) field.dataset.describedBy = field.getAttribute("aria-describedby") || "";
  field.setAttribute("aria-describedby", `${field.dataset.describedBy} ${p.id}`.trim());
  field.closest(".field").appendChild(p);
}

async function send(form) {
  clearErrors(form);
  let path = form.dataset.apiPath;
  const body = {};
  try {
    for (const f of form.querySelectorAll("[data-path]")) {
      path = path.replace(`{${f.dataset.path}}`, encodeURIComponent(f.value.trim()));
    }
    for (const f of form.querySelectorAll("[data-field]")) {
      const kind = f.dataset.json;
      if (kind === "overrides") {
        try {
          body[f.dataset.field] = overrides(f.value);
        } catch (e) {
          showError(form, f, e.message);
          return;
        }
      } else {
        body[f.dataset.field] = kind === "number" ? Number(f.value) : f.value.trim();
      }
    }
  } catch (e) {
    showError(form, null, e.message);
    return;
  }
  const headers = { "Content-Type": "application/json", Accept: "application/json" };
  if (token()) headers.Authorization = `Bearer ${token()}`;
  form.querySelector(".form-status").textContent = "Sending…";
  let reply;
  try {
    reply = await fetch(path, { method: form.dataset.apiMethod, headers, body: JSON.stringify(body) });
  } catch (e) {
    form.querySelector(".form-status").textContent = "";
    showError(form, null, `the server did not answer: ${e.message}`);
    return;
  }
  const answer = await reply.json().catch(() => ({}));
  form.querySelector(".form-status").textContent = "";
  if (!reply.ok) {
    let message = answer.message || `the server answered ${reply.status}`;
    if (reply.status === 401) message += token() ? " (the token in use is not accepted: forget it and type the right one at the top of the page)" : " (type the API token at the top of the page)";
    showError(form, place(form, answer.error_code), message);
    return;
  }
  form.querySelector(".form-status").textContent = "Done.";
  // A queued run opens its page; anything else shows the page as it is now.
  if (form.id === "queue" && answer.sweep) window.location.assign(`/sweeps/${answer.sweep.id}`);
  else if (form.id === "queue" && answer.id) window.location.assign(`/runs/${answer.id}`);
  else window.location.reload();
}

function writeForms() {
  document.querySelectorAll("form[data-api-method]").forEach((form) => {
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      send(form);
    });
  });
}

document.addEventListener("DOMContentLoaded", () => {
  tokenForm();
  writeForms();
  if (document.querySelector("tr[data-run][data-state='queued'], tr[data-run][data-state='running']")) {
    window.setTimeout(poll, POLL_MS);
  }
});
