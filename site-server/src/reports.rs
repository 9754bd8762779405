//! Shift and day reports from the stored rows: exposure per zone, near misses, worker-hours
//! and the share of the site some robot observed.
//!
//! Definitions (`tests/report_check.py` recomputes every figure from the raw rows with
//! them, independently of this code):
//! - a person update (a `site_tracks` row labelled `person`) counts for the time to its
//!   track's next update in the range, at most `gap_s` (the last update of a track, 0);
//!   worker-hours is the sum over all person updates, exposure of a zone the sum over
//!   those inside its polygon;
//! - a robot's position at an update is its latest frame at or before the update's stamp
//!   and at most `gap_s` older; its velocity the difference to its frame before (at most
//!   `gap_s` earlier; else zero);
//! - a near miss of a (person track, robot) is a run of the track's consecutive updates
//!   closer than `near_miss_m` to the robot, no two more than `gap_s` apart: its start and
//!   end, the closest distance (where and when) and the least time to collision over the
//!   run, `d / c` where `c` is the closing speed from both velocities (only where `c` >
//!   0.05 m/s);
//! - coverage: the site's extent is the bounding box of the plan's and the zones'
//!   vertices, or else of the robots' positions grown by the monitored range, cut in
//!   `cell_m` cells; every `coverage_step_s` from the range's start, a cell is observed if
//!   its centre lies within the monitored range of the latest position (at most 2 s old)
//!   of some robot; `mean_share` averages the observed share over those instants,
//!   `ever_share` is the share observed at least once.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};
use sitetrack_proto::Id;
use sitetrack_site::Zone;

/// Report settings (`[reports]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReportConfig {
    /// A worker closer than this to a robot is a near miss, m (a request may ask another).
    pub near_miss_m: f64,
    /// An update counts for at most this long, and a near miss breaks at a longer gap, s.
    pub gap_s: f64,
    /// Coverage is sampled this often, s.
    pub coverage_step_s: f64,
    /// Coverage cells, m.
    pub coverage_cell_m: f64,
    /// A report covers at most this long, hours (the rows are read into memory).
    pub max_range_hours: f64,
}

impl Default for ReportConfig {
    fn default() -> Self {
        Self { near_miss_m: 1.0, gap_s: 1.0, coverage_step_s: 10.0, coverage_cell_m: 1.0, max_range_hours: 24.0 }
    }
}

/// A person site-track update, as the report reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonUpdate {
    /// Site track.
    pub track_id: u64,
    /// Stamp, ns.
    pub stamp_ns: i64,
    /// Position, m.
    pub position: [f64; 2],
    /// Velocity, m/s.
    pub velocity: [f64; 2],
}

/// A robot's stored position.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotFix {
    /// The robot.
    pub robot_id: Id,
    /// Stamp, ns.
    pub stamp_ns: i64,
    /// Site-frame position, m.
    pub position: [f64; 2],
}

/// A near miss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct NearMiss {
    /// The worker's site track.
    pub track_id: u64,
    /// The robot.
    pub robot_id: String,
    /// First update closer than the threshold, ns.
    pub start_ns: i64,
    /// Last one, ns.
    pub end_ns: i64,
    /// Closest distance, m.
    pub closest_m: f64,
    /// When, ns.
    pub closest_ns: i64,
    /// The worker's position then, m.
    pub x: f64,
    /// The worker's y then, m.
    pub y: f64,
    /// Least time to collision over the near miss, s (none if they never closed in).
    pub min_ttc_s: Option<f64>,
}

/// What a report computes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Figures {
    /// Person-hours tracked.
    pub worker_hours: f64,
    /// Person site tracks with an update in the range.
    pub people: usize,
    /// Seconds of person presence per zone id.
    pub exposure_s: BTreeMap<String, f64>,
    /// Near misses, by start.
    pub near_misses: Vec<NearMiss>,
    /// Observed share averaged over the samples.
    pub mean_share: f64,
    /// Share observed at least once.
    pub ever_share: f64,
    /// Coverage samples.
    pub samples: usize,
    /// Cells of the site's extent.
    pub cells: usize,
    /// The extent, `[x0, y0, x1, y1]` m.
    pub extent: [f64; 4],
}

/// Settings of one computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Near-miss distance, m.
    pub near_miss_m: f64,
    /// Longest update interval, s.
    pub gap_s: f64,
    /// Coverage sampling period, s.
    pub step_s: f64,
    /// Coverage cell, m.
    pub cell_m: f64,
    /// A robot watches this far, m.
    pub range_m: f64,
}

/// The robots' positions and velocities at `stamp_ns` (per robot: its latest fix at most
/// `max_age_ns` old).
fn robots_at<'a>(
    fixes: &'a BTreeMap<&'a Id, Vec<&'a RobotFix>>,
    stamp_ns: i64,
    max_age_ns: i64,
    gap_ns: i64,
) -> Vec<(&'a Id, [f64; 2], [f64; 2])> {
    let mut out = Vec::new();
    for (robot, f) in fixes {
        let k = f.partition_point(|x| x.stamp_ns <= stamp_ns);
        if k == 0 {
            continue;
        }
        let now = f[k - 1];
        if stamp_ns - now.stamp_ns > max_age_ns {
            continue;
        }
        let mut v = [0.0, 0.0];
        if k >= 2 {
            let before = f[k - 2];
            let dt = now.stamp_ns - before.stamp_ns;
            if dt > 0 && dt <= gap_ns {
                let s = 1e9 / dt as f64;
                v = [(now.position[0] - before.position[0]) * s, (now.position[1] - before.position[1]) * s];
            }
        }
        out.push((*robot, now.position, v));
    }
    out
}

/// The figures of `[from_ns, to_ns]` from the rows. `updates` sorted by track then stamp,
/// `fixes` by robot then stamp; `plan_points` the plan's vertices.
pub fn compute(
    from_ns: i64,
    to_ns: i64,
    updates: &[PersonUpdate],
    fixes: &[RobotFix],
    zones: &[Zone],
    plan_points: &[[f64; 2]],
    s: Settings,
) -> Figures {
    let gap_ns = (s.gap_s * 1e9) as i64;
    let mut by_robot: BTreeMap<&Id, Vec<&RobotFix>> = BTreeMap::new();
    for f in fixes {
        by_robot.entry(&f.robot_id).or_default().push(f);
    }
    let mut fig = Figures::default();
    let mut people = BTreeSet::new();
    // Open near misses per robot of the current track.
    let mut open: BTreeMap<&Id, NearMiss> = BTreeMap::new();
    for (i, u) in updates.iter().enumerate() {
        people.insert(u.track_id);
        let next = updates.get(i + 1).filter(|n| n.track_id == u.track_id);
        let dt_s = next.map_or(0.0, |n| ((n.stamp_ns - u.stamp_ns).min(gap_ns)) as f64 * 1e-9);
        fig.worker_hours += dt_s / 3600.0;
        for z in zones.iter().filter(|z| z.contains(u.position)) {
            *fig.exposure_s.entry(z.id.to_string()).or_default() += dt_s;
        }
        let new_track = i == 0 || updates[i - 1].track_id != u.track_id || u.stamp_ns - updates[i - 1].stamp_ns > gap_ns;
        if new_track {
            fig.near_misses.extend(std::mem::take(&mut open).into_values());
        }
        let mut near_now = BTreeSet::new();
        for (robot, r, rv) in robots_at(&by_robot, u.stamp_ns, gap_ns, gap_ns) {
            let p = [u.position[0] - r[0], u.position[1] - r[1]];
            let d = p[0].hypot(p[1]);
            if d.is_nan() || d >= s.near_miss_m {
                continue;
            }
            near_now.insert(robot);
            let v = [u.velocity[0] - rv[0], u.velocity[1] - rv[1]];
            let closing = if d > 0.0 { -(p[0] * v[0] + p[1] * v[1]) / d } else { 0.0 };
            let ttc = (closing > 0.05).then(|| d / closing);
            let m = open.entry(robot).or_insert_with(|| NearMiss {
                track_id: u.track_id,
                robot_id: robot.to_string(),
                start_ns: u.stamp_ns,
                end_ns: u.stamp_ns,
                closest_m: d,
                closest_ns: u.stamp_ns,
                x: u.position[0],
                y: u.position[1],
                min_ttc_s: None,
            });
            m.end_ns = u.stamp_ns;
            if d < m.closest_m {
                (m.closest_m, m.closest_ns, m.x, m.y) = (d, u.stamp_ns, u.position[0], u.position[1]);
            }
            if let Some(t) = ttc {
                m.min_ttc_s = Some(m.min_ttc_s.map_or(t, |o: f64| o.min(t)));
            }
        }
        let left: Vec<&Id> = open.keys().filter(|r| !near_now.contains(*r)).copied().collect();
        for r in left {
            if let Some(m) = open.remove(r) {
                fig.near_misses.push(m);
            }
        }
    }
    fig.near_misses.extend(open.into_values());
    fig.near_misses.sort_by(|a, b| (a.start_ns, a.track_id, &a.robot_id).cmp(&(b.start_ns, b.track_id, &b.robot_id)));
    fig.people = people.len();
    coverage(&mut fig, from_ns, to_ns, &by_robot, zones, plan_points, s);
    fig
}

fn coverage(
    fig: &mut Figures,
    from_ns: i64,
    to_ns: i64,
    by_robot: &BTreeMap<&Id, Vec<&RobotFix>>,
    zones: &[Zone],
    plan_points: &[[f64; 2]],
    s: Settings,
) {
    let mut pts: Vec<[f64; 2]> = plan_points.iter().copied().chain(zones.iter().flat_map(|z| z.polygon.iter().copied())).collect();
    let mut grow = 0.0;
    if pts.is_empty() {
        pts = by_robot.values().flatten().map(|f| f.position).collect();
        grow = s.range_m;
    }
    if pts.is_empty() {
        return;
    }
    let mut e = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in &pts {
        e = [e[0].min(p[0]), e[1].min(p[1]), e[2].max(p[0]), e[3].max(p[1])];
    }
    let e = [e[0] - grow, e[1] - grow, e[2] + grow, e[3] + grow];
    let nx = (((e[2] - e[0]) / s.cell_m).ceil() as usize).max(1);
    let ny = (((e[3] - e[1]) / s.cell_m).ceil() as usize).max(1);
    if nx.saturating_mul(ny) > 4_000_000 {
        return; // a site over 4 km^2 at this cell size: no coverage figure
    }
    fig.extent = e;
    fig.cells = nx * ny;
    let mut ever = vec![false; nx * ny];
    let mut seen = vec![false; nx * ny];
    let step_ns = ((s.step_s * 1e9) as i64).max(1);
    let mut total = 0.0;
    let mut t = from_ns;
    while t <= to_ns {
        seen.fill(false);
        for (_, r, _) in robots_at(by_robot, t, 2_000_000_000, 0) {
            let ix0 = (((r[0] - s.range_m - e[0]) / s.cell_m).floor().max(0.0)) as usize;
            let iy0 = (((r[1] - s.range_m - e[1]) / s.cell_m).floor().max(0.0)) as usize;
            let ix1 = ((((r[0] + s.range_m - e[0]) / s.cell_m).ceil()).max(0.0) as usize).min(nx);
            let iy1 = ((((r[1] + s.range_m - e[1]) / s.cell_m).ceil()).max(0.0) as usize).min(ny);
            for iy in iy0..iy1 {
                for ix in ix0..ix1 {
                    let c = [e[0] + (ix as f64 + 0.5) * s.cell_m, e[1] + (iy as f64 + 0.5) * s.cell_m];
                    if (c[0] - r[0]).hypot(c[1] - r[1]) <= s.range_m {
                        seen[iy * nx + ix] = true;
                    }
                }
            }
        }
        let n = seen.iter().filter(|&&b| b).count();
        total += n as f64 / (nx * ny) as f64;
        for (a, b) in ever.iter_mut().zip(&seen) {
            *a |= *b;
        }
        fig.samples += 1;
        t = t.saturating_add(step_ns);
    }
    fig.mean_share = if fig.samples > 0 { total / fig.samples as f64 } else { 0.0 };
    fig.ever_share = ever.iter().filter(|&&b| b).count() as f64 / (nx * ny) as f64;
}

/// Every position of a GeoJSON geometry tree.
pub fn geojson_points(v: &serde_json::Value, out: &mut Vec<[f64; 2]>) {
    match v {
        serde_json::Value::Array(a) if a.len() >= 2 && a[0].is_number() && a[1].is_number() => {
            if let (Some(x), Some(y)) = (a[0].as_f64(), a[1].as_f64()) {
                out.push([x, y]);
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| geojson_points(x, out)),
        serde_json::Value::Object(o) => {
            if let Some(c) = o.get("coordinates") {
                geojson_points(c, out);
            }
            if let Some(f) = o.get("features") {
                geojson_points(f, out);
            }
            if let Some(g) = o.get("geometry") {
                geojson_points(g, out);
            }
            if let Some(g) = o.get("geometries") {
                geojson_points(g, out);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 1_000_000_000;

    fn settings() -> Settings {
        Settings { near_miss_m: 1.0, gap_s: 1.0, step_s: 10.0, cell_m: 1.0, range_m: 2.0 }
    }

    #[test]
    fn a_worker_walking_past_a_still_robot_is_one_near_miss_with_its_closest_approach_and_ttc() {
        let id = Id::parse("r1").unwrap();
        let fixes: Vec<RobotFix> = (0..=10).map(|k| RobotFix { robot_id: id.clone(), stamp_ns: k * S, position: [0.0, 0.0] }).collect();
        // Along y = 0.5 from x = -3 to 3 at 1 m/s, an update every 0.5 s.
        let updates: Vec<PersonUpdate> = (0..=12)
            .map(|k| PersonUpdate { track_id: 4, stamp_ns: k * S / 2, position: [-3.0 + 0.5 * k as f64, 0.5], velocity: [1.0, 0.0] })
            .collect();
        let zone = Zone::new(
            Id::parse("z").unwrap(),
            "z",
            sitetrack_site::ZoneKind::WorkArea,
            vec![[0.25, 0.0], [5.0, 0.0], [5.0, 5.0], [0.25, 5.0]],
            0.0,
            None,
            vec![],
        )
        .unwrap();
        let f = compute(0, 10 * S, &updates, &fixes, &[zone], &[], settings());
        assert!((f.worker_hours - 6.0 / 3600.0).abs() < 1e-12, "{}", f.worker_hours);
        assert_eq!(f.people, 1);
        // Inside x > 0 from k = 7 (x = 0.5) to k = 12: 5 intervals of 0.5 s (the last 0).
        assert!((f.exposure_s["z"] - 2.5).abs() < 1e-9, "{:?}", f.exposure_s);
        let [m] = &f.near_misses[..] else { panic!("{:?}", f.near_misses) };
        // Closer than 1 m for |x| < 0.866: x = -0.5, 0, 0.5 (k = 5, 6, 7).
        assert_eq!((m.start_ns, m.end_ns, m.closest_ns), (5 * S / 2, 7 * S / 2, 3 * S));
        assert!((m.closest_m - 0.5).abs() < 1e-12);
        // At x = -0.5: d = 0.707, closing speed 0.707 m/s: 1 s.
        assert!((m.min_ttc_s.unwrap() - 1.0).abs() < 1e-9, "{m:?}");
        // Coverage over the zone's 4.75 x 5 m (25 cells): the robot at the origin watches
        // the 3 whose centres lie within 2 m.
        assert_eq!(f.cells, 25);
        assert_eq!(f.samples, 2);
        assert!((f.mean_share - 3.0 / 25.0).abs() < 1e-12 && (f.ever_share - 3.0 / 25.0).abs() < 1e-12, "{f:?}");
    }
}
