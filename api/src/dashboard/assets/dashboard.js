// dyad's dashboard: the pages read without this script; it only keeps runs that are queued or
// running up to date, by asking the API every two seconds, and swaps in a run's finished row
// (with its rMSE) from the page as the server renders it then.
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

document.addEventListener("DOMContentLoaded", () => {
  if (document.querySelector("tr[data-run][data-state='queued'], tr[data-run][data-state='running']")) {
    window.setTimeout(poll, POLL_MS);
  }
});
