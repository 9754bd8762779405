// CSV export and the printable report of a time range (local times in the inputs). A bound the user has not
// edited follows the clock: "from" 15 minutes ago, "to" now, recomputed when the link is
// used, so a page left open exports what happened since it was loaded. The link's href
// names the export; a click fetches it with the token (a link cannot carry a header).

import { $ } from "./state.js";
import * as api from "./api.js";

const edited = { "export-from": false, "export-to": false };

function toLocalInput(ms) {
  const d = new Date(ms - new Date(ms).getTimezoneOffset() * 60000);
  return d.toISOString().slice(0, 19);
}

function refreshDefaults() {
  if (!edited["export-from"]) $("export-from").value = toLocalInput(Date.now() - 15 * 60000);
  if (!edited["export-to"]) $("export-to").value = toLocalInput(Date.now());
}

export function updateExport() {
  refreshDefaults();
  const from = new Date($("export-from").value), to = new Date($("export-to").value);
  const q = new URLSearchParams();
  if (!isNaN(from)) q.set("from", from.toISOString());
  // An untouched "to" is now; a second's slack keeps the newest update in.
  if (!isNaN(to)) q.set("to", new Date(to.getTime() + (edited["export-to"] ? 0 : 1000)).toISOString());
  if ($("filter-label").value) q.set("label", $("filter-label").value);
  if ($("filter-robot").value) q.set("robot", $("filter-robot").value);
  $("export").href = api.csvUrl(q);
}

/// The range of the inputs as query parameters (untouched bounds: the last 15 min to now).
function rangeQuery() {
  refreshDefaults();
  const from = new Date($("export-from").value), to = new Date($("export-to").value);
  const q = new URLSearchParams();
  if (!isNaN(from)) q.set("from", from.toISOString());
  if (!isNaN(to)) q.set("to", new Date(to.getTime() + (edited["export-to"] ? 0 : 1000)).toISOString());
  return q;
}

/// The printable report of the range (near misses under the chosen distance), fetched
/// with the token and opened in a new window, where the browser prints it to PDF.
async function openReport() {
  const q = rangeQuery();
  const near = Number($("report-near").value);
  if (near > 0) q.set("near_miss_m", String(near));
  const status = $("report-status");
  try {
    const res = await api.authFetch(`/api/v1/reports.html?${q}`);
    if (!res.ok) throw new Error(`${res.status} ${(await res.json().catch(() => ({}))).detail || res.statusText}`);
    const url = URL.createObjectURL(new Blob([await res.text()], { type: "text/html" }));
    window.open(url, "_blank");
    setTimeout(() => URL.revokeObjectURL(url), 60000);
    status.textContent = "";
  } catch (err) {
    status.textContent = `report: ${err.message}`;
  }
}

export function bindExport() {
  $("report").addEventListener("click", openReport);
  for (const id of ["export-from", "export-to"]) {
    $(id).addEventListener("change", () => { edited[id] = $(id).value !== ""; updateExport(); });
  }
  for (const id of ["filter-label", "filter-robot"]) $(id).addEventListener("change", updateExport);
  // Bring the untouched bounds to now, then download with the token.
  $("export").addEventListener("click", (e) => {
    e.preventDefault();
    updateExport();
    api.download($("export").getAttribute("href"), "site-tracks.csv").catch((err) => {
      $("export").title = `export failed: ${err.message}`;
      console.warn(`CSV export: ${err.message}`);
    });
  });
  updateExport();
}
