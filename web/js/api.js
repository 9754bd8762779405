// The REST API: every request checks its status, and a problem+json error becomes an
// Error with the server's detail.

export async function getJson(url) {
  const res = await fetch(url);
  if (!res.ok) {
    let detail = res.statusText;
    try {
      const p = await res.json();
      if (p && p.detail) detail = p.detail;
    } catch (_) { /* not JSON: keep the status text */ }
    throw new Error(`${res.status} ${detail}`);
  }
  return res.json();
}

const q = encodeURIComponent;

export const health = () => getJson("/api/v1/health");
export const historyPage = (from, to, cursor) =>
  getJson(`/api/v1/tracks?from=${q(from)}&to=${q(to)}&limit=5000` + (cursor ? `&cursor=${q(cursor)}` : ""));
export const heatmap = (from, to) => getJson(`/api/v1/heatmap?from=${q(from)}&to=${q(to)}&cell_m=0.5&label=person`);
export const alertsSince = (from) => getJson(`/api/v1/alerts?from=${q(from)}&limit=100`);
export const csvUrl = (params) => `/api/v1/tracks.csv?${params}`;
