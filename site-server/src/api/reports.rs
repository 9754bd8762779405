//! `GET /api/v1/reports` (JSON), `/reports.csv` (export) and `/reports.html` (printable,
//! with charts): a shift's or a day's figures, computed by [`crate::reports`] from the
//! stored rows.

use std::fmt::Write as _;

use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::handlers::blocking;
use super::json::ZoneSpecJson;
use super::params::{ApiQuery, parse_range, rfc3339};
use super::{AppState, Problem, ProblemBody};
use crate::reports::{NearMiss, Settings};
use crate::store::AlertQuery;

/// `GET /reports`, `/reports.csv`, `/reports.html`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ReportParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Near-miss distance, m (default `reports.near_miss_m`), 0.1-10.
    pub near_miss_m: Option<String>,
    /// CSV only: `near_misses` (default) or `zones`.
    pub table: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

/// A zone's exposure in a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ZoneExposureJson {
    /// Zone id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// Its kind.
    pub kind: String,
    /// Person-seconds inside it.
    pub exposure_s: f64,
    /// Intrusions that started in the range.
    pub intrusions: u64,
}

/// The share of the site some robot observed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CoverageJson {
    /// Observed share averaged over the samples, 0-1.
    pub mean_share: f64,
    /// Share observed at least once, 0-1.
    pub ever_share: f64,
    /// Sampling instants.
    pub samples: usize,
    /// Cells of the site's extent.
    pub cells: usize,
    /// Cell size, m.
    pub cell_m: f64,
    /// A robot observes this far, m (`http.monitored_range_m`).
    pub range_m: f64,
    /// The site's extent `[x0, y0, x1, y1]`, m.
    pub extent: [f64; 4],
}

/// Alerts that started in the range.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct AlertCountsJson {
    /// Proximity alerts.
    pub proximity: u64,
    /// Intrusions.
    pub intrusion: u64,
    /// Zone-proximity alerts.
    pub zone_proximity: u64,
    /// Of them, acknowledged (or resolved).
    pub acknowledged: u64,
    /// Of them, resolved.
    pub resolved: u64,
}

/// A shift or day report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ReportJson {
    /// The site.
    pub site_id: String,
    /// Start, RFC 3339.
    pub from: String,
    /// End, RFC 3339.
    pub to: String,
    /// Start, ns.
    pub from_ns: i64,
    /// End, ns.
    pub to_ns: i64,
    /// The near-miss distance used, m.
    pub near_miss_m: f64,
    /// Person-hours tracked.
    pub worker_hours: f64,
    /// Person site tracks seen.
    pub people: usize,
    /// Person updates the figures come from.
    pub updates: usize,
    /// Exposure per zone.
    pub zones: Vec<ZoneExposureJson>,
    /// Near misses, by start.
    #[schema(value_type = Vec<Object>)]
    pub near_misses: Vec<NearMiss>,
    /// Coverage.
    pub coverage: CoverageJson,
    /// Alerts.
    pub alerts: AlertCountsJson,
}

async fn report(s: &AppState, q: &ReportParams) -> Result<ReportJson, Problem> {
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let cfg = s.limits.reports.clone();
    if (to_ns - from_ns) as f64 > cfg.max_range_hours * 3600e9 {
        return Err(Problem::bad_request(format!("a report covers at most {} hours (reports.max_range_hours)", cfg.max_range_hours)));
    }
    let near_miss_m = match q.near_miss_m.as_deref() {
        None => cfg.near_miss_m,
        Some(t) => t
            .parse::<f64>()
            .ok()
            .filter(|v| (0.1..=10.0).contains(v))
            .ok_or_else(|| Problem::bad_request(format!("near_miss_m={t:?} must be 0.1-10")))?,
    };
    let settings = Settings {
        near_miss_m,
        gap_s: cfg.gap_s,
        step_s: cfg.coverage_step_s,
        cell_m: cfg.coverage_cell_m,
        range_m: s.limits.monitored_range_m,
    };
    let gap_ns = (cfg.gap_s * 1e9) as i64;
    let (updates, fixes, zone_records, plan, alerts) = blocking(s, move |store| {
        Ok((
            store.person_updates(from_ns, to_ns)?,
            store.robot_fixes(from_ns.saturating_sub(gap_ns.max(2_000_000_000)), to_ns)?,
            store.zones()?,
            store.plan()?,
            store.alerts(&AlertQuery::range(from_ns, to_ns, usize::MAX))?,
        ))
    })
    .await?;
    let mut plan_points = Vec::new();
    if let Some(p) = plan.and_then(|p| serde_json::from_str::<serde_json::Value>(&p.geojson).ok()) {
        crate::reports::geojson_points(&p, &mut plan_points);
    }
    let zones = super::supervision::zones_of(&zone_records);
    let figures = crate::reports::compute(from_ns, to_ns, &updates, &fixes, &zones, &plan_points, settings);
    let started: Vec<_> = alerts.iter().filter(|a| a.alert.started_ns >= from_ns).collect();
    let mut counts = AlertCountsJson::default();
    for a in &started {
        match a.alert.kind {
            sitetrack_site::AlertKind::Proximity => counts.proximity += 1,
            sitetrack_site::AlertKind::Intrusion => counts.intrusion += 1,
            sitetrack_site::AlertKind::ZoneProximity => counts.zone_proximity += 1,
        }
        counts.acknowledged += u64::from(a.acknowledged.is_some() || a.resolved.is_some());
        counts.resolved += u64::from(a.resolved.is_some());
    }
    let zones = zone_records
        .iter()
        .map(|r| {
            let spec: Option<ZoneSpecJson> = serde_json::from_str(&r.spec).ok();
            ZoneExposureJson {
                id: r.id.to_string(),
                name: spec.as_ref().map_or_else(|| r.id.to_string(), |z| z.name.clone()),
                kind: spec.map_or("unknown", |z| z.kind.as_str()).to_string(),
                exposure_s: figures.exposure_s.get(r.id.as_str()).copied().unwrap_or(0.0),
                intrusions: started
                    .iter()
                    .filter(|a| a.alert.kind == sitetrack_site::AlertKind::Intrusion && a.alert.zone_id.as_ref() == Some(&r.id))
                    .count() as u64,
            }
        })
        .collect();
    Ok(ReportJson {
        site_id: s.site_id.to_string(),
        from: rfc3339(from_ns),
        to: rfc3339(to_ns),
        from_ns,
        to_ns,
        near_miss_m,
        worker_hours: figures.worker_hours,
        people: figures.people,
        updates: updates.len(),
        zones,
        near_misses: figures.near_misses,
        coverage: CoverageJson {
            mean_share: figures.mean_share,
            ever_share: figures.ever_share,
            samples: figures.samples,
            cells: figures.cells,
            cell_m: settings.cell_m,
            range_m: settings.range_m,
            extent: figures.extent,
        },
        alerts: counts,
    })
}

#[utoipa::path(get, path = "/api/v1/reports", params(ReportParams),
    responses((status = 200, body = ReportJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// A shift's or day's report: exposure per zone, near misses, worker-hours, coverage,
/// alerts (definitions in the server's README).
pub(super) async fn report_json(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<ReportParams>,
) -> Result<Json<ReportJson>, Problem> {
    Ok(Json(report(&s.for_site(&principal, q.site.as_deref()).await?, &q).await?))
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.3}"))
}

#[utoipa::path(get, path = "/api/v1/reports.csv", params(ReportParams),
    responses((status = 200, description = "the report's near misses (table=near_misses) or zones (table=zones) as CSV", content_type = "text/csv"),
        (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// The report's near misses or zone exposures as CSV (`export`), for spreadsheets.
pub(super) async fn report_csv(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<ReportParams>,
) -> Result<Response, Problem> {
    let table = q.table.clone().unwrap_or_else(|| "near_misses".into());
    if table != "near_misses" && table != "zones" {
        return Err(Problem::bad_request(format!("table={table:?} is not near_misses or zones")));
    }
    let r = report(&s.for_site(&principal, q.site.as_deref()).await?, &q).await?;
    let mut out = String::new();
    if table == "zones" {
        out.push_str("zone_id,name,kind,exposure_s,intrusions\n");
        for z in &r.zones {
            let _ = writeln!(out, "{},{},{},{:.3},{}", z.id, csv_text(&z.name), z.kind, z.exposure_s, z.intrusions);
        }
    } else {
        out.push_str("track_id,robot_id,start,end,closest_m,closest_at,x,y,min_ttc_s\n");
        for m in &r.near_misses {
            let _ = writeln!(
                out,
                "{},{},{},{},{:.3},{},{:.3},{:.3},{}",
                m.track_id,
                m.robot_id,
                rfc3339(m.start_ns),
                rfc3339(m.end_ns),
                m.closest_m,
                rfc3339(m.closest_ns),
                m.x,
                m.y,
                opt(m.min_ttc_s)
            );
        }
    }
    let name = format!("attachment; filename=\"report-{table}.csv\"");
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8".to_string()), (header::CONTENT_DISPOSITION, name)], out).into_response())
}

/// A CSV field: quoted when it holds a comma, quote or line break; a leading `=`, `+`, `-`
/// or `@` is prefixed with `'` so a spreadsheet does not run it as a formula.
fn csv_text(s: &str) -> String {
    let s = if s.starts_with(['=', '+', '-', '@']) { format!("'{s}") } else { s.to_string() };
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A horizontal bar chart (inline SVG) of `(label, value)`.
fn bars(rows: &[(String, f64)], unit: &str) -> String {
    let max = rows.iter().map(|r| r.1).fold(0.0, f64::max).max(1e-9);
    let mut svg = format!("<svg class=\"chart\" width=\"640\" height=\"{}\" role=\"img\">", 24 * rows.len().max(1) + 4);
    for (k, (label, v)) in rows.iter().enumerate() {
        let y = 4 + 24 * k;
        let w = (v / max * 380.0).max(1.0);
        let _ = write!(
            svg,
            "<text x=\"0\" y=\"{}\" font-size=\"12\">{}</text><rect x=\"170\" y=\"{y}\" width=\"{w:.1}\" height=\"18\" fill=\"#4f6a8f\"/>\
             <text x=\"{:.1}\" y=\"{}\" font-size=\"12\">{v:.1} {unit}</text>",
            y + 14,
            esc(label),
            176.0 + w,
            y + 14
        );
    }
    svg.push_str("</svg>");
    svg
}

#[utoipa::path(get, path = "/api/v1/reports.html", params(ReportParams),
    responses((status = 200, description = "the report as a printable HTML page with charts", content_type = "text/html"),
        (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// The report as a printable page (the browser prints it to PDF): figures, charts of
/// exposure per zone and near misses per hour, the near-miss table.
pub(super) async fn report_html(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<ReportParams>,
) -> Result<Response, Problem> {
    let r = report(&s.for_site(&principal, q.site.as_deref()).await?, &q).await?;
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>sitetrack report {site} {from}</title>\
         <style>body{{font:13px/1.4 system-ui,sans-serif;margin:2em;color:#111}}table{{border-collapse:collapse;margin:.6em 0}}\
         td,th{{border:1px solid #bbb;padding:2px 8px;text-align:left}}h1{{font-size:20px}}h2{{font-size:15px;margin-top:1.4em}}\
         @media print{{.noprint{{display:none}}}}</style></head><body>\
         <h1>Site {site}: safety report</h1><p>{from} to {to}</p>\
         <button class=\"noprint\" onclick=\"print()\">Print / PDF</button>\
         <table id=\"figures\"><tr><th>worker-hours tracked</th><td>{wh:.2}</td></tr><tr><th>people tracked</th><td>{people}</td></tr>\
         <tr><th>near misses (under {nm} m)</th><td>{nmc}</td></tr>\
         <tr><th>site observed (mean / at least once)</th><td>{mean:.1} % / {ever:.1} %</td></tr>\
         <tr><th>alerts: proximity / intrusion / zone proximity</th><td>{ap} / {ai} / {az}</td></tr>\
         <tr><th>alerts acknowledged / resolved</th><td>{aa} / {ar}</td></tr></table>",
        site = esc(&r.site_id),
        from = esc(&r.from),
        to = esc(&r.to),
        wh = r.worker_hours,
        people = r.people,
        nm = r.near_miss_m,
        nmc = r.near_misses.len(),
        mean = r.coverage.mean_share * 100.0,
        ever = r.coverage.ever_share * 100.0,
        ap = r.alerts.proximity,
        ai = r.alerts.intrusion,
        az = r.alerts.zone_proximity,
        aa = r.alerts.acknowledged,
        ar = r.alerts.resolved,
    );
    h.push_str("<h2>Exposure per zone</h2>");
    h.push_str(&bars(&r.zones.iter().map(|z| (format!("{} ({})", z.name, z.kind), z.exposure_s / 60.0)).collect::<Vec<_>>(), "min"));
    h.push_str("<h2>Near misses per hour</h2>");
    let mut per_hour: std::collections::BTreeMap<String, f64> = std::collections::BTreeMap::new();
    for m in &r.near_misses {
        let hour = rfc3339(m.start_ns.div_euclid(3_600_000_000_000) * 3_600_000_000_000);
        *per_hour.entry(hour.get(..16).unwrap_or(&hour).to_string()).or_default() += 1.0;
    }
    h.push_str(&bars(&per_hour.into_iter().collect::<Vec<_>>(), ""));
    h.push_str("<h2>Near misses</h2><table id=\"near-misses\"><tr><th>worker</th><th>robot</th><th>start</th><th>closest (m)</th><th>least time to collision (s)</th><th>where (m)</th></tr>");
    for m in &r.near_misses {
        let _ = write!(
            h,
            "<tr data-track=\"{}\"><td>#{}</td><td>{}</td><td>{}</td><td>{:.2}</td><td>{}</td><td>{:.1}, {:.1}</td></tr>",
            m.track_id,
            m.track_id,
            esc(&m.robot_id),
            esc(&rfc3339(m.start_ns)),
            m.closest_m,
            m.min_ttc_s.map_or("-".to_string(), |t| format!("{t:.1}")),
            m.x,
            m.y
        );
    }
    h.push_str("</table></body></html>");
    Ok(([(header::CONTENT_TYPE, "text/html; charset=utf-8"), (header::CACHE_CONTROL, "no-store")], h).into_response())
}
