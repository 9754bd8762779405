//! Alerts, and the proximity monitor: a worker closer to a robot than `distance_m`.
//!
//! Every alert has a [`AlertKind`]: `proximity` (this monitor), `intrusion` and
//! `zone_proximity` ([`crate::zones::ZoneMonitor`]). Its [`Alert::id`] names it for the
//! alert workflow and the webhooks.
//!
//! [`ProximityMonitor::update`] takes the live site tracks and the robots' site-frame
//! positions at a stamp and returns the alerts that started and ended. An alert is one
//! (site track, robot) pair from the stamp the distance first fell below `distance_m`
//! until it rose above `distance_m + clear_margin_m` (the margin keeps a worker standing
//! at the threshold from flickering), the track ended or the robot left. Plain data in
//! and out; the server stores and streams the changes.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sitetrack_proto::{Id, Label};

use crate::fusion::SiteTrack;

/// Proximity-alert settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlertConfig {
    /// A worker closer than this to a robot raises an alert, metres.
    pub distance_m: f64,
    /// The alert ends when the worker is this much farther than `distance_m`, metres.
    pub clear_margin_m: f64,
}

impl Default for AlertConfig {
    fn default() -> Self {
        Self { distance_m: 2.0, clear_margin_m: 0.3 }
    }
}

/// What raised an alert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertKind {
    /// A worker closer to a robot than `alerts.distance_m`.
    Proximity,
    /// A worker inside an exclusion zone for at least its dwell time.
    Intrusion,
    /// A worker inside a zone closer to a robot than the zone's `robot_distance_m`.
    ZoneProximity,
}

impl AlertKind {
    /// Every kind.
    pub const ALL: [AlertKind; 3] = [AlertKind::Proximity, AlertKind::Intrusion, AlertKind::ZoneProximity];

    /// The kind's name, as in the API and the store.
    pub fn as_str(self) -> &'static str {
        match self {
            AlertKind::Proximity => "proximity",
            AlertKind::Intrusion => "intrusion",
            AlertKind::ZoneProximity => "zone_proximity",
        }
    }

    /// A name back to the kind.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

/// One alert.
#[derive(Debug, Clone, PartialEq)]
pub struct Alert {
    /// What raised it.
    pub kind: AlertKind,
    /// Site track in the alert.
    pub track_id: u64,
    /// Robot in the alert (none for an intrusion).
    pub robot_id: Option<Id>,
    /// Zone of the alert (intrusion and zone proximity).
    pub zone_id: Option<Id>,
    /// When it started, ns since the UNIX epoch.
    pub started_ns: i64,
    /// None while the alert is active.
    pub ended_ns: Option<i64>,
    /// Closest distance to the robot so far, metres (none for an intrusion).
    pub min_distance_m: Option<f64>,
    /// Worker position (site frame) at the closest distance (an intrusion: where the
    /// worker was when it was raised).
    pub position: [f64; 2],
    /// Why it ended, when not seen to end (e.g. closed at a server start after a crash).
    pub end_reason: Option<String>,
}

impl Alert {
    /// The alert's id: kind, site track, robot or zone, start (ns). Stable for the
    /// alert's life, unique in a site, `[a-z0-9_-]` only.
    pub fn id(&self) -> String {
        let of = match (&self.robot_id, &self.zone_id) {
            (Some(r), Some(z)) => format!("{r}-{z}"),
            (Some(r), None) => r.to_string(),
            (None, Some(z)) => z.to_string(),
            (None, None) => String::new(),
        };
        format!("{}-{}-{}-{}", self.kind.as_str(), self.track_id, of, self.started_ns)
    }
}

/// What an update changed.
#[derive(Debug, Clone, PartialEq)]
pub enum AlertChange {
    /// An alert began.
    Started(Alert),
    /// An alert ended.
    Ended(Alert),
}

/// The active alerts of a site.
#[derive(Debug, Clone, Default)]
pub struct ProximityMonitor {
    config: AlertConfig,
    active: BTreeMap<(u64, Id), Alert>,
}

impl ProximityMonitor {
    /// A monitor with no alert.
    pub fn new(config: AlertConfig) -> Self {
        Self { config, active: BTreeMap::new() }
    }

    /// Active alerts, by track then robot.
    pub fn active(&self) -> Vec<Alert> {
        self.active.values().cloned().collect()
    }

    /// Site track `from` was merged into `into` (one worker): its alerts end, with the
    /// reason, and go on under `into` from when they started (unless `into` has its own
    /// with that robot), so the worker's alert follows the surviving id.
    pub fn merged(&mut self, from: u64, into: u64, stamp_ns: i64) -> Vec<AlertChange> {
        let keys: Vec<(u64, Id)> = self.active.keys().filter(|(t, _)| *t == from).cloned().collect();
        move_merged(&mut self.active, keys, |k| (into, k.1.clone()), into, stamp_ns)
    }

    /// `tracks`: the live site tracks; `robots`: robots present now with their site-frame
    /// position. Only person tracks raise alerts.
    pub fn update(&mut self, stamp_ns: i64, tracks: &[SiteTrack], robots: &[(Id, [f64; 2])]) -> Vec<AlertChange> {
        let mut changes = Vec::new();
        let clear = self.config.distance_m + self.config.clear_margin_m;
        let mut seen = Vec::new();
        for t in tracks.iter().filter(|t| t.label == Label::Person) {
            for (robot, p) in robots {
                let (dx, dy) = (t.position.x - p[0], t.position.y - p[1]);
                // Farther than the clear distance: no alert starts, an active one ends
                // (it is not seen), so neither the key nor the distance is needed. (Most
                // pairs of a large site; this keeps the per-frame check cheap.)
                let d2 = dx * dx + dy * dy;
                if d2.is_nan() || d2 > clear * clear {
                    continue;
                }
                let d = dx.hypot(dy);
                let key = (t.id, robot.clone());
                match self.active.get_mut(&key) {
                    Some(a) if d <= clear => {
                        a.came_closer(d, [t.position.x, t.position.y]);
                        seen.push(key);
                    }
                    Some(_) => {}
                    None if d < self.config.distance_m => {
                        let alert = Alert {
                            kind: AlertKind::Proximity,
                            track_id: t.id,
                            robot_id: Some(robot.clone()),
                            zone_id: None,
                            started_ns: stamp_ns,
                            ended_ns: None,
                            min_distance_m: Some(d),
                            position: [t.position.x, t.position.y],
                            end_reason: None,
                        };
                        changes.push(AlertChange::Started(alert.clone()));
                        self.active.insert(key.clone(), alert);
                        seen.push(key);
                    }
                    None => {}
                }
            }
        }
        let ended: Vec<(u64, Id)> = self.active.keys().filter(|k| !seen.contains(k)).cloned().collect();
        for k in ended {
            if let Some(mut a) = self.active.remove(&k) {
                a.ended_ns = Some(stamp_ns);
                changes.push(AlertChange::Ended(a));
            }
        }
        changes
    }
}

/// The active alerts under `keys` (of a site track merged into `into`) end, with the
/// reason, and go on under `into` (key `rekey(k)`) from when they started, unless `into`
/// has that alert already.
pub(crate) fn move_merged<K: Ord>(
    active: &mut BTreeMap<K, Alert>,
    keys: Vec<K>,
    rekey: impl Fn(&K) -> K,
    into: u64,
    stamp_ns: i64,
) -> Vec<AlertChange> {
    let mut changes = Vec::new();
    for k in keys {
        let Some(mut a) = active.remove(&k) else { continue };
        if let std::collections::btree_map::Entry::Vacant(slot) = active.entry(rekey(&k)) {
            let go_on = Alert { track_id: into, ..a.clone() };
            changes.push(AlertChange::Started(go_on.clone()));
            slot.insert(go_on);
        }
        a.ended_ns = Some(stamp_ns);
        a.end_reason = Some(format!("merged into site track {into}"));
        changes.push(AlertChange::Ended(a));
    }
    changes
}

impl Alert {
    /// Keeps the closest distance `d` and where the worker was then.
    pub(crate) fn came_closer(&mut self, d: f64, position: [f64; 2]) {
        if self.min_distance_m.is_none_or(|m| d < m) {
            self.min_distance_m = Some(d);
            self.position = position;
        }
    }
}

/// A still site track at `p` (for tests of the monitors).
#[cfg(test)]
pub(crate) fn track_at(id: u64, p: [f64; 2], label: Label) -> SiteTrack {
    use nalgebra::{Matrix2, Vector2};
    SiteTrack {
        id,
        stamp_ns: 0,
        first_seen_ns: 0,
        position: Vector2::new(p[0], p[1]),
        velocity: Vector2::zeros(),
        covariance: Matrix2::identity() * 0.01,
        label,
        confidence: 1.0,
        state: sitetrack_proto::MotionState::Moving,
        half_width: 0.25,
        robots: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn worker(id: u64, x: f64, label: Label) -> SiteTrack {
        track_at(id, [x, 0.0], label)
    }

    #[test]
    fn a_merged_tracks_alert_goes_on_under_the_surviving_id() {
        let mut m = ProximityMonitor::new(AlertConfig::default());
        let r = Id::parse("r1").unwrap();
        let robots = [(r.clone(), [0.0, 0.0])];
        m.update(1, &[worker(7, 1.5, Label::Person)], &robots);
        let c = m.merged(7, 3, 5);
        let [AlertChange::Started(on), AlertChange::Ended(old)] = &c[..] else { panic!("{c:?}") };
        assert_eq!((on.track_id, on.started_ns, on.ended_ns), (3, 1, None));
        assert_eq!((old.track_id, old.ended_ns), (7, Some(5)));
        assert_eq!(old.end_reason.as_deref(), Some("merged into site track 3"));
        // The worker, now track 3, is still near: the same alert, nothing new.
        assert!(m.update(6, &[worker(3, 1.4, Label::Person)], &robots).is_empty());
        assert_eq!(m.active().len(), 1);
    }

    #[test]
    fn an_alert_starts_below_the_distance_and_ends_past_the_margin() {
        let mut m = ProximityMonitor::new(AlertConfig::default());
        let r = Id::parse("r1").unwrap();
        let robots = [(r.clone(), [0.0, 0.0])];
        assert!(m.update(0, &[worker(1, 3.0, Label::Person)], &robots).is_empty());
        let c = m.update(1, &[worker(1, 1.5, Label::Person)], &robots);
        assert!(matches!(&c[..], [AlertChange::Started(a)] if a.track_id == 1 && a.started_ns == 1));
        // Between the distance and the margin: still the same alert, closest kept.
        assert!(m.update(2, &[worker(1, 1.2, Label::Person)], &robots).is_empty());
        assert!(m.update(3, &[worker(1, 2.2, Label::Person)], &robots).is_empty());
        assert_eq!(m.active().len(), 1);
        let c = m.update(4, &[worker(1, 2.5, Label::Person)], &robots);
        let [AlertChange::Ended(a)] = &c[..] else { panic!("{c:?}") };
        assert_eq!((a.ended_ns, a.min_distance_m), (Some(4), Some(1.2)));
        assert_eq!(a.id(), "proximity-1-r1-1");
    }

    #[test]
    fn only_people_raise_alerts_and_a_track_or_robot_leaving_ends_them() {
        let mut m = ProximityMonitor::new(AlertConfig::default());
        let r = Id::parse("r1").unwrap();
        assert!(m.update(0, &[worker(1, 0.5, Label::Unknown)], &[(r.clone(), [0.0, 0.0])]).is_empty());
        assert_eq!(m.update(1, &[worker(2, 0.5, Label::Person)], &[(r.clone(), [0.0, 0.0])]).len(), 1);
        let c = m.update(2, &[worker(2, 0.5, Label::Person)], &[]);
        assert!(matches!(&c[..], [AlertChange::Ended(_)]), "the robot left");
        assert_eq!(m.update(3, &[worker(2, 0.5, Label::Person)], &[(r.clone(), [0.0, 0.0])]).len(), 1);
        assert!(matches!(&m.update(4, &[], &[(r, [0.0, 0.0])])[..], [AlertChange::Ended(_)]), "the track ended");
    }
}
