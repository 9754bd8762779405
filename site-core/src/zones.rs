//! Zones of a site and their alerts.
//!
//! A [`Zone`] is a polygon in the site frame with a [`ZoneKind`] (exclusion, caution,
//! work area), a dwell time, an optional robot distance and an optional schedule (shifts
//! in the site's local time). [`ZoneMonitor::update`] takes the live site tracks, the
//! robots present and the site's local time, and returns the alerts that started and
//! ended:
//! - `intrusion`: a person inside an exclusion zone for at least its `dwell_s`, until
//!   they are out of it by more than `clear_margin_m` (so a worker on the edge does not
//!   flicker), the track ends, or the zone's shift ends;
//! - `zone_proximity`: a person inside a zone (any kind) that has a `robot_distance_m`,
//!   closer than that to a robot, until the distance rises above it by the proximity
//!   alerts' clear margin, the worker leaves the zone, the robot leaves, or the shift
//!   ends.
//!
//! Outside its shifts a zone raises nothing. A muted zone raises no new alert until the
//! mute ends; alerts already on go on to their end. Plain data in and out.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};
use sitetrack_proto::{Id, Label};

use crate::alerts::{Alert, AlertChange, AlertKind, move_merged};
use crate::fusion::SiteTrack;

/// Zone settings (`[zones]` of the server's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZoneConfig {
    /// The site's time zone, an IANA name (`Europe/Berlin`): zone schedules are in its
    /// local time.
    pub time_zone: String,
    /// A worker inside a zone counts as inside until they are this far out of it, metres.
    pub clear_margin_m: f64,
}

impl Default for ZoneConfig {
    fn default() -> Self {
        Self { time_zone: "UTC".into(), clear_margin_m: 0.3 }
    }
}

/// What a zone is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZoneKind {
    /// No one may stay in it: a person inside for the dwell time raises an intrusion.
    Exclusion,
    /// Take care: raises only robot-proximity alerts (with `robot_distance_m`).
    Caution,
    /// Where work is done: for exposure reports, and robot-proximity alerts.
    WorkArea,
}

impl ZoneKind {
    /// The kind's name, as in the API.
    pub fn as_str(self) -> &'static str {
        match self {
            ZoneKind::Exclusion => "exclusion",
            ZoneKind::Caution => "caution",
            ZoneKind::WorkArea => "work_area",
        }
    }
}

/// A day of the week.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Weekday {
    /// Monday.
    Mon,
    /// Tuesday.
    Tue,
    /// Wednesday.
    Wed,
    /// Thursday.
    Thu,
    /// Friday.
    Fri,
    /// Saturday.
    Sat,
    /// Sunday.
    Sun,
}

impl Weekday {
    const ALL: [Weekday; 7] = [Weekday::Mon, Weekday::Tue, Weekday::Wed, Weekday::Thu, Weekday::Fri, Weekday::Sat, Weekday::Sun];

    /// The day `days` after Monday (0 = Monday, wrapping).
    pub fn from_monday(days: usize) -> Self {
        Self::ALL[days % 7]
    }

    fn before(self) -> Self {
        Self::from_monday(self as usize + 6)
    }
}

/// A time of the site's local clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalTime {
    /// The day.
    pub weekday: Weekday,
    /// Minutes since local midnight, 0..1440.
    pub minute: u16,
}

/// A shift: the zone is active from `start` to `end` (minutes of the local day) on
/// `days` (every day when empty); an `end` at or before `start` runs past midnight into
/// the next day.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shift {
    /// The days the shift starts on; empty: every day.
    pub days: Vec<Weekday>,
    /// Start, minutes since local midnight.
    pub start_min: u16,
    /// End, minutes since local midnight (1440: midnight at the day's end).
    pub end_min: u16,
}

/// `HH:MM` (24 h, `24:00` allowed) to minutes since midnight.
pub fn parse_clock(text: &str) -> Option<u16> {
    let (h, m) = text.split_once(':')?;
    if h.len() != 2 || m.len() != 2 {
        return None;
    }
    let (h, m): (u16, u16) = (h.parse().ok()?, m.parse().ok()?);
    (m < 60 && (h < 24 || (h == 24 && m == 0))).then_some(h * 60 + m)
}

impl Shift {
    /// A shift from its days and `HH:MM` times.
    pub fn parse(days: Vec<Weekday>, start: &str, end: &str) -> Result<Self, String> {
        let start_min = parse_clock(start).ok_or_else(|| format!("shift start {start:?} is not HH:MM (00:00-23:59)"))?;
        let end_min = parse_clock(end).ok_or_else(|| format!("shift end {end:?} is not HH:MM (00:00-24:00)"))?;
        if start_min >= 1440 {
            return Err("a shift starts before 24:00".into());
        }
        if start_min == end_min {
            return Err(format!("shift {start}-{end} is empty (for all day, 00:00-24:00)"));
        }
        Ok(Self { days, start_min, end_min })
    }

    fn on(&self, day: Weekday) -> bool {
        self.days.is_empty() || self.days.contains(&day)
    }

    /// Whether `t` falls in the shift.
    pub fn covers(&self, t: LocalTime) -> bool {
        if self.start_min < self.end_min {
            self.on(t.weekday) && (self.start_min..self.end_min).contains(&t.minute)
        } else {
            (self.on(t.weekday) && t.minute >= self.start_min) || (self.on(t.weekday.before()) && t.minute < self.end_min)
        }
    }
}

/// Most vertices a zone's polygon may have.
pub const MAX_ZONE_VERTICES: usize = 1000;

/// A zone, checked by [`Zone::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// Its id.
    pub id: Id,
    /// Its name, for people.
    pub name: String,
    /// What it is for.
    pub kind: ZoneKind,
    /// Its outline in the site frame (metres), at least 3 vertices, not repeating the
    /// first at the end.
    pub polygon: Vec<[f64; 2]>,
    /// An exclusion zone raises an intrusion after a person is inside this long, s.
    pub dwell_s: f64,
    /// A person inside closer than this to a robot raises a zone-proximity alert, m.
    pub robot_distance_m: Option<f64>,
    /// When it is active; empty: always.
    pub schedule: Vec<Shift>,
    bounds: [f64; 4],
}

impl Zone {
    /// Checks a zone: a name of 1-100 characters, a polygon of 3 to
    /// [`MAX_ZONE_VERTICES`] finite vertices within 100 km of the origin enclosing some
    /// area (a closing vertex equal to the first is dropped), a dwell time of 0-86,400 s,
    /// a robot distance in (0, 100] m, at most 20 shifts.
    pub fn new(
        id: Id,
        name: &str,
        kind: ZoneKind,
        mut polygon: Vec<[f64; 2]>,
        dwell_s: f64,
        robot_distance_m: Option<f64>,
        schedule: Vec<Shift>,
    ) -> Result<Self, String> {
        let name = name.trim();
        if name.is_empty() || name.chars().count() > 100 || name.chars().any(char::is_control) {
            return Err("name must be 1-100 characters, no control characters".into());
        }
        if polygon.len() > 3 && polygon.first() == polygon.last() {
            polygon.pop();
        }
        if polygon.len() < 3 || polygon.len() > MAX_ZONE_VERTICES {
            return Err(format!("polygon must have 3-{MAX_ZONE_VERTICES} vertices, has {}", polygon.len()));
        }
        if let Some(p) = polygon.iter().find(|p| !p.iter().all(|c| c.is_finite() && c.abs() <= 100_000.0)) {
            return Err(format!("vertex {p:?} is not a finite site coordinate within 100 km"));
        }
        let area2: f64 = polygon.iter().zip(polygon.iter().cycle().skip(1)).map(|(a, b)| a[0] * b[1] - b[0] * a[1]).sum();
        if area2.abs() < 2e-4 {
            return Err("polygon encloses no area (under 1 dm^2)".into());
        }
        if !(dwell_s.is_finite() && (0.0..=86_400.0).contains(&dwell_s)) {
            return Err("dwell_s must be 0-86400".into());
        }
        if robot_distance_m.is_some_and(|d| !(d.is_finite() && d > 0.0 && d <= 100.0)) {
            return Err("robot_distance_m must be in (0, 100]".into());
        }
        if schedule.len() > 20 {
            return Err("at most 20 shifts".into());
        }
        let mut bounds = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for p in &polygon {
            bounds = [bounds[0].min(p[0]), bounds[1].min(p[1]), bounds[2].max(p[0]), bounds[3].max(p[1])];
        }
        Ok(Self { id, name: name.to_string(), kind, polygon, dwell_s, robot_distance_m, schedule, bounds })
    }

    fn edges(&self) -> impl Iterator<Item = (&[f64; 2], &[f64; 2])> {
        self.polygon.iter().zip(self.polygon.iter().cycle().skip(1))
    }

    /// Whether `p` is inside (even-odd rule; a point on an edge may fall either way).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let [x0, y0, x1, y1] = self.bounds;
        if !(p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1) {
            return false;
        }
        let mut inside = false;
        for (a, b) in self.edges() {
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance from `p` to the outline, metres.
    pub fn distance_to_edge(&self, p: [f64; 2]) -> f64 {
        self.edges()
            .map(|(a, b)| {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len2 = dx * dx + dy * dy;
                let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
                (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Inside, or (`margin` > 0) out of it by at most `margin`.
    pub fn holds(&self, p: [f64; 2], margin: f64) -> bool {
        let [x0, y0, x1, y1] = self.bounds;
        let near = p[0] >= x0 - margin && p[0] <= x1 + margin && p[1] >= y0 - margin && p[1] <= y1 + margin;
        near && (self.contains(p) || (margin > 0.0 && self.distance_to_edge(p) <= margin))
    }

    /// Whether the zone is active at local time `t` (always, without a schedule).
    pub fn scheduled(&self, t: LocalTime) -> bool {
        self.schedule.is_empty() || self.schedule.iter().any(|s| s.covers(t))
    }
}

/// The reason an alert of a zone ends when its zone's shift ends.
pub const ENDED_OFF_SHIFT: &str = "the zone's shift ended";

/// The reason an alert of a zone ends when the zone is changed or deleted.
pub const ENDED_ZONE_CHANGED: &str = "the zone was changed or deleted";

type AlertKey = (AlertKind, Id, u64, Option<Id>);

/// The zones of a site and their active alerts.
#[derive(Debug, Clone, Default)]
pub struct ZoneMonitor {
    margin_m: f64,
    distance_margin_m: f64,
    zones: Vec<Zone>,
    muted_until: BTreeMap<Id, i64>,
    /// (zone, site track) -> since when the worker is inside, ns.
    inside: BTreeMap<(Id, u64), i64>,
    active: BTreeMap<AlertKey, Alert>,
}

impl ZoneMonitor {
    /// A monitor with no zone; `distance_margin_m`: the proximity alerts' clear margin.
    pub fn new(config: &ZoneConfig, distance_margin_m: f64) -> Self {
        Self { margin_m: config.clear_margin_m, distance_margin_m, ..Self::default() }
    }

    /// The zones.
    pub fn zones(&self) -> &[Zone] {
        &self.zones
    }

    /// Active alerts.
    pub fn active(&self) -> Vec<Alert> {
        self.active.values().cloned().collect()
    }

    /// Replaces the zones. The alerts of a zone that is gone or changed end (with
    /// [`ENDED_ZONE_CHANGED`]), and its dwell clocks start again.
    pub fn set_zones(&mut self, zones: Vec<Zone>, stamp_ns: i64) -> Vec<AlertChange> {
        let kept: BTreeSet<Id> = zones.iter().filter(|z| self.zones.contains(z)).map(|z| z.id.clone()).collect();
        self.zones = zones;
        self.inside.retain(|(z, _), _| kept.contains(z));
        let gone: Vec<AlertKey> = self.active.keys().filter(|k| !kept.contains(&k.1)).cloned().collect();
        self.end(gone, stamp_ns, Some(ENDED_ZONE_CHANGED))
    }

    /// Mutes `zone` until `until_ns` (None: unmutes it).
    pub fn mute(&mut self, zone: &Id, until_ns: Option<i64>) {
        match until_ns {
            Some(u) => self.muted_until.insert(zone.clone(), u),
            None => self.muted_until.remove(zone),
        };
    }

    /// Site track `from` was merged into `into`: its dwell clocks go over to `into` (the
    /// earlier entry kept), its alerts end and go on under `into` (unless `into` has the
    /// same one).
    pub fn merged(&mut self, from: u64, into: u64, stamp_ns: i64) -> Vec<AlertChange> {
        let moved: Vec<((Id, u64), i64)> = self.inside.iter().filter(|((_, t), _)| *t == from).map(|(k, v)| (k.clone(), *v)).collect();
        for ((zone, _), since) in moved {
            self.inside.remove(&(zone.clone(), from));
            let e = self.inside.entry((zone, into)).or_insert(since);
            *e = (*e).min(since);
        }
        let keys: Vec<AlertKey> = self.active.keys().filter(|k| k.2 == from).cloned().collect();
        move_merged(&mut self.active, keys, |k| (k.0, k.1.clone(), into, k.3.clone()), into, stamp_ns)
    }

    /// `tracks`: the live site tracks; `robots`: robots present with their site-frame
    /// positions; `local`: the site's local time at `stamp_ns`.
    pub fn update(&mut self, stamp_ns: i64, local: LocalTime, tracks: &[SiteTrack], robots: &[(Id, [f64; 2])]) -> Vec<AlertChange> {
        let mut changes = Vec::new();
        let mut seen: BTreeSet<AlertKey> = BTreeSet::new();
        let mut present: BTreeSet<(Id, u64)> = BTreeSet::new();
        let mut off_shift: BTreeSet<Id> = BTreeSet::new();
        for zone in &self.zones {
            let scheduled = zone.scheduled(local);
            if !scheduled {
                off_shift.insert(zone.id.clone());
            }
            let muted = self.muted_until.get(&zone.id).is_some_and(|&u| stamp_ns < u);
            for t in tracks.iter().filter(|t| t.label == Label::Person) {
                let p = [t.position.x, t.position.y];
                let key = (zone.id.clone(), t.id);
                let held = match self.inside.get(&key) {
                    Some(_) => zone.holds(p, self.margin_m),
                    None => zone.contains(p),
                };
                if !held {
                    continue;
                }
                let since = *self.inside.entry(key.clone()).or_insert(stamp_ns);
                present.insert(key);
                if !scheduled {
                    continue;
                }
                if zone.kind == ZoneKind::Exclusion {
                    let k = (AlertKind::Intrusion, zone.id.clone(), t.id, None);
                    let due = stamp_ns.saturating_sub(since) as f64 >= zone.dwell_s * 1e9;
                    if self.active.contains_key(&k) {
                        seen.insert(k);
                    } else if due && !muted {
                        let a = Alert {
                            kind: AlertKind::Intrusion,
                            track_id: t.id,
                            robot_id: None,
                            zone_id: Some(zone.id.clone()),
                            started_ns: stamp_ns,
                            ended_ns: None,
                            min_distance_m: None,
                            position: p,
                            end_reason: None,
                        };
                        changes.push(AlertChange::Started(a.clone()));
                        self.active.insert(k.clone(), a);
                        seen.insert(k);
                    }
                }
                let Some(limit) = zone.robot_distance_m else { continue };
                for (robot, r) in robots {
                    let d = (p[0] - r[0]).hypot(p[1] - r[1]);
                    let k = (AlertKind::ZoneProximity, zone.id.clone(), t.id, Some(robot.clone()));
                    match self.active.get_mut(&k) {
                        Some(a) if d <= limit + self.distance_margin_m => {
                            a.came_closer(d, p);
                            seen.insert(k);
                        }
                        Some(_) => {}
                        None if d < limit && !muted => {
                            let a = Alert {
                                kind: AlertKind::ZoneProximity,
                                track_id: t.id,
                                robot_id: Some(robot.clone()),
                                zone_id: Some(zone.id.clone()),
                                started_ns: stamp_ns,
                                ended_ns: None,
                                min_distance_m: Some(d),
                                position: p,
                                end_reason: None,
                            };
                            changes.push(AlertChange::Started(a.clone()));
                            self.active.insert(k.clone(), a);
                            seen.insert(k);
                        }
                        None => {}
                    }
                }
            }
        }
        self.inside.retain(|k, _| present.contains(k));
        let (off, ended): (Vec<AlertKey>, Vec<AlertKey>) =
            self.active.keys().filter(|k| !seen.contains(*k)).cloned().partition(|k| off_shift.contains(&k.1));
        changes.extend(self.end(off, stamp_ns, Some(ENDED_OFF_SHIFT)));
        changes.extend(self.end(ended, stamp_ns, None));
        changes
    }

    fn end(&mut self, keys: Vec<AlertKey>, stamp_ns: i64, reason: Option<&str>) -> Vec<AlertChange> {
        keys.into_iter()
            .filter_map(|k| self.active.remove(&k))
            .map(|mut a| {
                a.ended_ns = Some(stamp_ns);
                a.end_reason = reason.map(str::to_string);
                AlertChange::Ended(a)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::alerts::track_at;

    const S: i64 = 1_000_000_000;

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    fn square(name: &str, kind: ZoneKind, dwell_s: f64, robot_distance_m: Option<f64>, schedule: Vec<Shift>) -> Zone {
        Zone::new(id(name), name, kind, vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]], dwell_s, robot_distance_m, schedule).unwrap()
    }

    const MON_NOON: LocalTime = LocalTime { weekday: Weekday::Mon, minute: 720 };

    fn person(x: f64, y: f64) -> Vec<SiteTrack> {
        vec![track_at(1, [x, y], Label::Person)]
    }

    #[test]
    fn a_zone_is_checked_and_tells_inside_from_outside() {
        let z = square("pit", ZoneKind::Exclusion, 2.0, None, vec![]);
        assert!(z.contains([1.0, 1.0]) && !z.contains([5.0, 1.0]) && !z.contains([-0.1, 2.0]));
        assert!((z.distance_to_edge([5.0, 2.0]) - 1.0).abs() < 1e-12);
        assert!(z.holds([4.2, 2.0], 0.3) && !z.holds([4.4, 2.0], 0.3));
        // A concave (L-shaped) zone: the notch is outside.
        let l = Zone::new(
            id("l"),
            "L",
            ZoneKind::Caution,
            vec![[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 1.0], [1.0, 4.0], [0.0, 4.0], [0.0, 0.0]],
            0.0,
            None,
            vec![],
        )
        .unwrap();
        assert_eq!(l.polygon.len(), 6, "the closing vertex is dropped");
        assert!(l.contains([0.5, 3.0]) && l.contains([3.0, 0.5]) && !l.contains([2.0, 2.0]));
        let bad =
            |p: Vec<[f64; 2]>, dwell: f64, d: Option<f64>| Zone::new(id("x"), "x", ZoneKind::Exclusion, p, dwell, d, vec![]).unwrap_err();
        let sq = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        assert!(bad(vec![[0.0, 0.0], [1.0, 0.0]], 0.0, None).contains("3-1000 vertices"));
        assert!(bad(vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], 0.0, None).contains("no area"));
        assert!(bad(vec![[0.0, 0.0], [f64::NAN, 0.0], [1.0, 1.0]], 0.0, None).contains("finite"));
        assert!(bad(sq.clone(), -1.0, None).contains("dwell_s"));
        assert!(bad(sq.clone(), 1.0, Some(0.0)).contains("robot_distance_m"));
        assert!(Zone::new(id("x"), " ", ZoneKind::Exclusion, sq, 0.0, None, vec![]).unwrap_err().contains("name"));
    }

    #[test]
    fn shifts_cover_their_days_and_run_past_midnight() {
        assert_eq!(parse_clock("07:30"), Some(450));
        assert_eq!(parse_clock("24:00"), Some(1440));
        assert!(parse_clock("24:01").is_none() && parse_clock("7:30").is_none() && parse_clock("07:60").is_none());
        let day = Shift::parse(vec![Weekday::Mon, Weekday::Tue], "07:00", "17:00").unwrap();
        let at = |weekday, h: u16| LocalTime { weekday, minute: h * 60 };
        assert!(day.covers(at(Weekday::Mon, 7)) && day.covers(at(Weekday::Tue, 16)));
        assert!(!day.covers(at(Weekday::Mon, 17)) && !day.covers(at(Weekday::Wed, 12)));
        let night = Shift::parse(vec![Weekday::Sun], "22:00", "06:00").unwrap();
        assert!(night.covers(at(Weekday::Sun, 23)) && night.covers(at(Weekday::Mon, 5)));
        assert!(!night.covers(at(Weekday::Mon, 23)) && !night.covers(at(Weekday::Sun, 5)));
        let all = Shift::parse(vec![], "00:00", "24:00").unwrap();
        assert!(all.covers(at(Weekday::Sat, 0)) && all.covers(LocalTime { weekday: Weekday::Thu, minute: 1439 }));
        assert!(Shift::parse(vec![], "08:00", "08:00").unwrap_err().contains("empty"));
    }

    #[test]
    fn an_intrusion_starts_after_the_dwell_and_ends_past_the_margin() {
        let mut m = ZoneMonitor::new(&ZoneConfig::default(), 0.3);
        assert!(m.set_zones(vec![square("pit", ZoneKind::Exclusion, 2.0, None, vec![])], 0).is_empty());
        assert!(m.update(0, MON_NOON, &person(5.0, 2.0), &[]).is_empty(), "outside");
        assert!(m.update(S, MON_NOON, &person(3.0, 2.0), &[]).is_empty(), "inside, dwell not yet");
        // Another label inside raises nothing.
        assert!(m.update(2 * S, MON_NOON, &[track_at(2, [1.0, 1.0], Label::Unknown)], &[]).is_empty());
        // The person left (the track was gone for a frame): the dwell starts again.
        assert!(m.update(3 * S, MON_NOON, &person(3.0, 2.0), &[]).is_empty());
        let c = m.update(5 * S, MON_NOON, &person(3.5, 2.0), &[]);
        let [AlertChange::Started(a)] = &c[..] else { panic!("{c:?}") };
        assert_eq!((a.kind, a.started_ns, a.zone_id.as_ref(), a.robot_id.as_ref()), (AlertKind::Intrusion, 5 * S, Some(&id("pit")), None));
        assert_eq!(a.id(), "intrusion-1-pit-5000000000");
        // On the edge, within the margin: still the same alert.
        assert!(m.update(6 * S, MON_NOON, &person(4.2, 2.0), &[]).is_empty());
        let c = m.update(7 * S, MON_NOON, &person(4.5, 2.0), &[]);
        assert!(matches!(&c[..], [AlertChange::Ended(a)] if a.ended_ns == Some(7 * S) && a.end_reason.is_none()), "{c:?}");
    }

    #[test]
    fn a_zone_raises_nothing_off_shift_or_muted_and_its_change_ends_its_alerts() {
        let shift = Shift::parse(vec![Weekday::Mon], "07:00", "17:00").unwrap();
        let mut m = ZoneMonitor::new(&ZoneConfig::default(), 0.3);
        m.set_zones(vec![square("pit", ZoneKind::Exclusion, 0.0, None, vec![shift])], 0);
        let evening = LocalTime { weekday: Weekday::Mon, minute: 18 * 60 };
        assert!(m.update(0, evening, &person(1.0, 1.0), &[]).is_empty(), "off shift");
        assert_eq!(m.update(S, MON_NOON, &person(1.0, 1.0), &[]).len(), 1, "on shift");
        let c = m.update(2 * S, evening, &person(1.0, 1.0), &[]);
        assert!(matches!(&c[..], [AlertChange::Ended(a)] if a.end_reason.as_deref() == Some(ENDED_OFF_SHIFT)), "{c:?}");
        // Muted: nothing new until the mute ends, then the worker still inside raises it.
        m.mute(&id("pit"), Some(10 * S));
        assert!(m.update(3 * S, MON_NOON, &person(1.0, 1.0), &[]).is_empty());
        assert_eq!(m.update(10 * S, MON_NOON, &person(1.0, 1.0), &[]).len(), 1);
        // Changing the zone ends its alert; an unchanged zone keeps its alerts.
        let c = m.set_zones(vec![square("pit", ZoneKind::Exclusion, 5.0, None, vec![])], 11 * S);
        assert!(matches!(&c[..], [AlertChange::Ended(a)] if a.end_reason.as_deref() == Some(ENDED_ZONE_CHANGED)), "{c:?}");
        assert!(m.update(12 * S, MON_NOON, &person(1.0, 1.0), &[]).is_empty(), "the new dwell starts now");
        let zones = m.zones().to_vec();
        assert_eq!(m.update(17 * S, MON_NOON, &person(1.0, 1.0), &[]).len(), 1);
        assert!(m.set_zones(zones, 18 * S).is_empty());
        assert_eq!(m.active().len(), 1);
    }

    #[test]
    fn zone_proximity_follows_the_zones_distance_and_a_merge() {
        let mut m = ZoneMonitor::new(&ZoneConfig::default(), 0.3);
        m.set_zones(vec![square("bay", ZoneKind::WorkArea, 0.0, Some(3.0), vec![])], 0);
        let robot = [(id("r1"), [6.0, 2.0])];
        assert!(m.update(0, MON_NOON, &person(2.0, 2.0), &robot).is_empty(), "4 m away");
        let c = m.update(S, MON_NOON, &person(3.5, 2.0), &robot);
        let [AlertChange::Started(a)] = &c[..] else { panic!("{c:?}") };
        assert_eq!((a.kind, a.min_distance_m), (AlertKind::ZoneProximity, Some(2.5)));
        assert_eq!(a.id(), "zone_proximity-1-r1-bay-1000000000");
        // Closer, out of the zone but within the margin: the same alert, closest kept.
        assert!(m.update(2 * S, MON_NOON, &person(4.2, 2.0), &robot).is_empty());
        assert_eq!(m.active()[0].min_distance_m, Some(1.7999999999999998));
        // The site track is merged into 0: the alert goes on under it.
        let c = m.merged(1, 0, 3 * S);
        assert!(matches!(&c[..], [AlertChange::Started(on), AlertChange::Ended(old)] if on.track_id == 0 && old.track_id == 1), "{c:?}");
        let t0 = [track_at(0, [3.0, 2.0], Label::Person)];
        assert!(m.update(4 * S, MON_NOON, &t0, &robot).is_empty());
        // The robot leaves: it ends.
        assert!(matches!(&m.update(5 * S, MON_NOON, &t0, &[])[..], [AlertChange::Ended(_)]));
    }
}
