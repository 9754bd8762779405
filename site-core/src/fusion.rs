//! Cross-robot fusion in the site frame.
//!
//! Every robot reports its own tracks with its own ids. A site track binds at most one
//! track of each robot. For a frame of robot `r`:
//! 0. `r`'s superseded tracks (below) are filed under the site track of their
//!    replacement and feed nothing, until `r`'s LiDAR measures one at least `release_m`
//!    from that site track where another robot's track of it sees someone (a second
//!    worker, not a stale copy): it is then matched anew;
//! 1. `r`'s tracks already bound keep their site track, unless they drifted more than
//!    `split_m` from what the other robots see (then they are unbound; with
//!    `split_by_sensed`, a track a sensor supports is compared only with what the other
//!    robots' sensors support, not with a position they only predict); `r`'s bindings
//!    whose track is gone from the frame are dropped;
//!    Then, if one of `r`'s measured tracks lies more than `rebind_m` from what its site
//!    track's other robots measure, `r`'s bound tracks are reassigned together (optimal
//!    assignment, each kept binding at `rebind_m` less than its distance) to the site
//!    tracks whose other robots see them nearest: two workers close together whose
//!    tracks were bound crosswise (each site track between the two) get their own. `r`'s
//!    other measured tracks (unbound, or bound where no other robot measures the worker)
//!    may take a bound track's site track there too, if young (`rebind_new_ms`) or
//!    against two or more other robots; the track they displace is matched anew. The
//!    reassignment is refused when the site tracks' velocities from before their
//!    workers met (remembered while no other site track lay within `motion_clear_m`)
//!    fit `r`'s present bindings better by `rebind_motion_margin_mps`: of two robots
//!    that disagree after two workers passed, the one whose track turned round swapped.
//!    With `rebind_to_predicted`, a site track whose other robots only predict the
//!    worker (they coast him) is a place to rebind to, at their prediction;
//! 2. the unbound tracks are matched to site tracks that have no track of `r`, by an
//!    optimal assignment (Hungarian) on the distance after predicting every estimate to
//!    the frame's stamp, gated by `gate_m`, by the Mahalanobis distance with both
//!    covariances (`gate_sigmas`, `gate_floor_m`) and by label compatibility, at the cost
//!    of the squared Mahalanobis distance (with `match_on_path`, a site track no sensor
//!    supported for `unsupported_ms` is met at its point nearest the track between where
//!    a sensor last placed it and its prediction: a lost walker may have stopped on the
//!    way). A LiDAR-measured
//!    track may also take a site track where `r` only coasts another track (no LiDAR
//!    or camera support; a worker held still on a camera box is seen): the robot found the worker again under a new id before dropping the old
//!    one, which is then *superseded*;
//!    Before that, a track of `r` that comes back under an id it had within `resume_ms`
//!    (a robot that re-acquires a worker gives him his old track id) takes back the site
//!    track it fed, without the gate: still coasting, or ended (its id comes back), unless
//!    another track of `r` took that one meanwhile or the other robots on it see the
//!    worker more than `split_m` away (with `resume_keeps_person`, a track that left as a
//!    person and is back unlabelled, its id handed to a new object, leaves the person's
//!    record in place and writes none over it; unless `resume_unlabelled_as_person`, one
//!    that left unlabelled and is back a person resumes nothing);
//! 3. what stays unmatched starts a new site track with the next id (the server resumes
//!    from the highest stored one), or, with `reacquire_ended`, a person's track takes
//!    back the id of the nearest person's site track that ended within `resume_ms` within
//!    reach (`gate_m` plus `coast_speed_mps` times the time since its last estimate, at
//!    most `coast_reach_max_m`): that site track lives again (a worker one robot lost and
//!    another found after the coast);
//! 4. contributions older than `max_age_ms` than the newest stamp of the site are
//!    dropped; a site track left with none coasts, unseen, and may be taken up again in
//!    step 2 (from its last estimate, a person's gate widening at `coast_speed_mps` up to
//!    `coast_reach_max_m`) for `coast_ms`, then ends; one that its robots only
//!    predict (no contribution supported by LiDAR or camera) for longer than
//!    `unsupported_ms` is fed and stored but not shown live (`tracks`) until a sensor
//!    supports it again; nor is one that one robot alone feeds while
//!    `contradict_robots` other robots (fresh, within `contradict_range_m`; positions
//!    from `robot_at`) feed no site track within `contradict_clear_m` of it, or that
//!    k <= `contradict_feeders` robots feed while k times as many others do so;
//! 5. the site track's position is the covariance-weighted (information-form) mean of
//!    its contributions predicted to the newest of their stamps:
//!    `x = (sum P_i^-1)^-1 sum P_i^-1 x_i`; velocity the same way. Its covariance, as the
//!    robots' estimates of one worker share errors (the same body, the same moment), is
//!    by covariance intersection (`combine`): `P = (sum w_i P_i^-1)^-1`, `sum w_i = 1`,
//!    never tighter than the estimates support however many robots there are. Only
//!    contributions the LiDAR supported this frame take part when there are any: a
//!    position a robot holds on camera evidence alone (a worker it believes stopped) is
//!    a guess with a small covariance, and another robot's measurement beats it. Its
//!    label is a person when at least `person_min_share` of its contributions are
//!    person tracks (else the best of the other labels);
//!    5b. (before 5 and 6) two site tracks within `regroup_m`, one of them touched by the
//!    frame, each measured by `regroup_min_robots` robots' LiDAR, whose measured tracks
//!    (each moved `regroup_view_bias_m` away from its robot: a LiDAR sees the near side of
//!    a body) split along their main axis into two groups other than their bindings, tight
//!    (`regroup_share`, `regroup_gain`) and `regroup_sep_m` apart, are regrouped: each
//!    group goes to the site track whose velocity from before the workers met fits its
//!    tracks' (by `regroup_motion_margin_mps`), else the one most of its tracks fed; a
//!    robot's coasted track goes to the other. Two workers side by side whose robots'
//!    tracks were bound crosswise;
//! 6. two site tracks that stay within `merge_m` of each other for `merge_after_ms`, and
//!    whose measured tracks do not fall in two such groups where they are, and
//!    that no robot sees in both (disjoint robots, a robot coasting one of its two
//!    tracks without LiDAR or camera support, or one whose contribution to either lies more than `merge_outlier_m` from
//!    what that track's other robots measure: its track drifted off), and that fewer
//!    than `apart_robots` robots keep a track in both (coasting one: they saw two
//!    workers, who walk through each other), or fewer than feed only one of them, and
//!    that no robot keeps apart with two tracks older than `rebind_new_ms` that a sensor
//!    supported within `sensed_hold_ms` (where each site track has robots of its own,
//!    or no fewer such robots than robots feeding only one of them), are one worker:
//!    the younger (higher id) is merged into the older (a site track revived in step 3
//!    on position alone into one live before it), its contributions move over (a
//!    robot on both keeps its measured track, the other is superseded), its id ends and
//!    is reported as merged.
//!
//! Plain data in, plain data out; stamps come with the observations.

use nalgebra::{Matrix2, Vector2};
use sitetrack_perception::{CostMatrix, solve_assignment};
use sitetrack_proto::{Id, Label, MotionState};

use crate::config::{Combine, SiteFusionConfig};

/// One robot's track in one frame, in the site frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Contribution {
    /// The robot.
    pub robot: Id,
    /// Its track id.
    pub track_id: u64,
    /// The frame's stamp, ns.
    pub stamp_ns: i64,
    /// Site-frame position, metres.
    pub position: Vector2<f64>,
    /// Site-frame velocity, m/s.
    pub velocity: Vector2<f64>,
    /// Position covariance, m^2 (symmetric).
    pub covariance: Matrix2<f64>,
    /// Label of the robot's track.
    pub label: Label,
    /// Its label confidence.
    pub confidence: f32,
    /// Moving or stationary.
    pub state: MotionState,
    /// Half-width, metres.
    pub half_width: f64,
    /// A LiDAR object supported it this frame.
    pub lidar: bool,
    /// A camera box supported it this frame.
    pub camera: bool,
}

impl Contribution {
    /// A sensor supported it this frame: the LiDAR, or a camera box (a worker the robot
    /// holds still on camera evidence is seen, not coasted).
    fn sensed(&self) -> bool {
        self.lidar || self.camera
    }

    fn predicted(&self, stamp_ns: i64) -> Vector2<f64> {
        let dt = stamp_ns.saturating_sub(self.stamp_ns) as f64 * 1e-9;
        self.position + self.velocity * dt
    }
}

/// A fused site-level track.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteTrack {
    /// Site track id: stable while the track lives, never given to another worker (an
    /// ended one may live again for the same worker: `resume_ms`, `reacquire_ended`).
    pub id: u64,
    /// Stamp the fused estimate refers to (the newest contribution's).
    pub stamp_ns: i64,
    /// When the track started, ns.
    pub first_seen_ns: i64,
    /// Fused site-frame position, metres.
    pub position: Vector2<f64>,
    /// Fused site-frame velocity, m/s.
    pub velocity: Vector2<f64>,
    /// Fused position covariance, m^2.
    pub covariance: Matrix2<f64>,
    /// The label the contributions agree on.
    pub label: Label,
    /// Its confidence.
    pub confidence: f32,
    /// Moving or stationary.
    pub state: MotionState,
    /// Half-width, metres.
    pub half_width: f64,
    /// Robots whose tracks are fused into this one, sorted.
    pub robots: Vec<Id>,
}

impl SiteTrack {
    /// A site track made of one contribution alone, first seen at `first_seen_ns`.
    pub fn of_one(id: u64, first_seen_ns: i64, c: &Contribution) -> Self {
        Self {
            id,
            stamp_ns: c.stamp_ns,
            first_seen_ns,
            position: c.position,
            velocity: c.velocity,
            covariance: c.covariance,
            label: c.label,
            confidence: c.confidence,
            state: c.state,
            half_width: c.half_width,
            robots: vec![c.robot.clone()],
        }
    }
}

#[derive(Debug, Clone)]
struct Entry {
    track: SiteTrack,
    contributions: Vec<Contribution>,
    /// The newest stamp of a contribution a sensor supported (LiDAR or camera).
    supported_ns: i64,
    /// The fused position when its newest contribution was last a sensed one: where a
    /// sensor last placed the worker.
    supported_at: Option<Vector2<f64>>,
    /// Stamp of the contribution it was made (or revived) with.
    live_since_ns: i64,
    /// Revived by `reacquire_ended` (on position alone): it yields a merge to a site
    /// track live before it, whatever their ids.
    reacquired: bool,
    /// Its velocity and stamp when last no other live site track lay within
    /// `motion_clear_m` (`rebind_motion_margin_mps`).
    motion: Option<(Vector2<f64>, i64)>,
}

impl Entry {
    fn new(track: SiteTrack, first: Contribution) -> Self {
        let live_since_ns = first.stamp_ns;
        Entry {
            track,
            contributions: vec![first],
            supported_ns: i64::MIN,
            supported_at: None,
            live_since_ns,
            reacquired: false,
            motion: None,
        }
    }

    /// Where step 2 matches a track against this site track: its estimate `p` at the
    /// frame's stamp or, with `on_path` and no sensor support for longer than
    /// `unsupported_ns`, the point nearest `o` between where a sensor last placed it and
    /// `p` (its robots, or the site, predicted a worker they had lost walking on; he may
    /// have stopped anywhere on the way).
    fn matched_at(&self, p: Vector2<f64>, o: Vector2<f64>, stamp_ns: i64, on_path: bool, unsupported_ns: i64) -> Vector2<f64> {
        match self.supported_at {
            Some(a) if on_path && stamp_ns.saturating_sub(self.supported_ns) > unsupported_ns => nearest_on_segment(a, p, o),
            _ => p,
        }
    }
}

/// The point of the segment `a`-`b` nearest `o`.
fn nearest_on_segment(a: Vector2<f64>, b: Vector2<f64>, o: Vector2<f64>) -> Vector2<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    // A point (or NaN, which then fails the gate): its one end.
    if len2.is_nan() || len2 <= 1e-12 {
        return a;
    }
    a + ab * ((o - a).dot(&ab) / len2).clamp(0.0, 1.0)
}

/// What one frame did to the site tracks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FusionOutput {
    /// Site tracks the frame updated or started, after fusion.
    pub updated: Vec<SiteTrack>,
    /// For each observation of the frame, in order, the site track it went to.
    pub assignment: Vec<u64>,
    /// Site tracks that ended (merged ones too).
    pub ended: Vec<u64>,
    /// Site tracks merged into another: `(merged, into)`.
    pub merged: Vec<(u64, u64)>,
}

/// The fusion state of one site.
#[derive(Debug, Clone)]
pub struct SiteFusion {
    config: SiteFusionConfig,
    entries: Vec<Entry>,
    next_id: u64,
    clock_ns: i64,
    /// Pairs of site tracks (lower id first) within `merge_m` since this stamp.
    close_since: std::collections::HashMap<(u64, u64), i64>,
    /// Robot tracks replaced by another track of the same robot on the same worker (the
    /// robot coasted the old one while it found him again under a new id): they feed
    /// nothing and are filed under the site track of their replacement.
    superseded: std::collections::HashMap<(Id, u64), u64>,
    /// Where each superseded track's robot last measured it with its LiDAR, and when.
    superseded_seen: std::collections::HashMap<(Id, u64), (Vector2<f64>, i64)>,
    /// Robot tracks that left the frame: the site track each fed, the stamp of its last
    /// contribution and whether the robot called it a person then, kept `resume_ms`.
    left: std::collections::HashMap<(Id, u64), (u64, i64, bool)>,
    /// Site tracks that ended without a merge, kept `resume_ms` after their last estimate
    /// for a robot track that comes back.
    ended_tracks: std::collections::HashMap<u64, SiteTrack>,
    /// Each robot's site-frame position at the stamp of its newest frame.
    robot_positions: std::collections::HashMap<Id, (i64, Vector2<f64>)>,
    /// Each robot's tracks in its newest frame: the stamp each first came in and the
    /// newest stamp a sensor supported it (kept when `rebind_new_ms` or `sensed_hold_ms`
    /// is on).
    track_times: std::collections::HashMap<Id, Vec<TrackTimes>>,
}

/// When one robot track first came in and when a sensor last supported it.
#[derive(Debug, Clone, Copy)]
struct TrackTimes {
    track_id: u64,
    first_ns: i64,
    sensed_ns: i64,
}

impl TrackTimes {
    /// In the robot's frames for at most `young_ns` at `stamp_ns` (`rebind_new_ms`).
    fn young(&self, stamp_ns: i64, young_ns: i64) -> bool {
        stamp_ns.saturating_sub(self.first_ns) <= young_ns
    }
}

fn labels_compatible(a: Label, b: Label) -> bool {
    a == b || a == Label::Unknown || b == Label::Unknown
}

impl SiteFusion {
    /// The id the next new site track gets.
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// Gives out a new site-track id (for a track that never fused live).
    pub fn allocate_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id = self.next_id.saturating_add(1);
        id
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &SiteFusionConfig {
        &self.config
    }

    /// Site track ids start at `next_id`.
    pub fn new(config: SiteFusionConfig, next_id: u64) -> Self {
        Self {
            config,
            entries: Vec::new(),
            next_id: next_id.max(1),
            clock_ns: i64::MIN,
            close_since: Default::default(),
            superseded: Default::default(),
            superseded_seen: Default::default(),
            left: Default::default(),
            ended_tracks: Default::default(),
            robot_positions: Default::default(),
            track_times: Default::default(),
        }
    }

    /// `robot` stood at `position` (site frame) at `stamp_ns`: where it could see a
    /// worker (`contradict_robots`). The newest stamp wins.
    pub fn robot_at(&mut self, robot: &Id, stamp_ns: i64, position: Vector2<f64>) {
        if !(position.x.is_finite() && position.y.is_finite()) {
            return;
        }
        let e = self.robot_positions.entry(robot.clone()).or_insert((stamp_ns, position));
        if stamp_ns >= e.0 {
            *e = (stamp_ns, position);
        }
    }

    /// Whether the site track of `e`, fed by k robots (at most `contradict_feeders`), is
    /// contradicted: at least k times `contradict_robots` other robots, fresh and within
    /// `contradict_range_m` of it, feed no site track within `contradict_clear_m` of it.
    fn contradicted(&self, e: &Entry) -> bool {
        let c = &self.config;
        // A robot feeds a site track once: its contributions are its robots.
        let feeders = e.contributions.len();
        if c.contradict_robots == 0 || feeders == 0 || feeders > c.contradict_feeders.max(1) as usize {
            return false;
        }
        let feeds = |robot: &Id| e.contributions.iter().any(|k| &k.robot == robot);
        let p = e.track.position;
        let fresh_from = self.clock_ns.saturating_sub(self.max_age_ns());
        let sees_someone = |robot: &Id| {
            self.entries
                .iter()
                .any(|o| (o.track.position - p).norm() <= c.contradict_clear_m && o.contributions.iter().any(|k| &k.robot == robot))
        };
        let against = self
            .robot_positions
            .iter()
            .filter(|(robot, (stamp, at))| {
                !feeds(robot) && *stamp >= fresh_from && (at - p).norm() <= c.contradict_range_m && !sees_someone(robot)
            })
            .count();
        against >= c.contradict_robots as usize * feeders
    }

    /// Whether the site track of `e` is outvoted (`contradict_shadow_m`): more robots than
    /// feed it, at least `contradict_robots`, fresh and within `contradict_range_m` of it,
    /// feed one other site track within `contradict_clear_m` of it and not it, while it does
    /// not lie in that one's shadow from where they stand. They would see a second worker
    /// there and see one: `e` is its robots' second view of him.
    fn outvoted(&self, e: &Entry) -> bool {
        let c = &self.config;
        if c.contradict_robots == 0 || c.contradict_shadow_m <= 0.0 || e.contributions.is_empty() {
            return false;
        }
        let feeds = |o: &Entry, robot: &Id| o.contributions.iter().any(|k| &k.robot == robot);
        let p = e.track.position;
        // A robot feeds a site track once: its contributions are its robots.
        let need = (c.contradict_robots as usize).max(e.contributions.len() + 1);
        let fresh_from = self.clock_ns.saturating_sub(self.max_age_ns());
        self.entries.iter().any(|o| {
            if o.track.id == e.track.id || o.contributions.len() < need || (o.track.position - p).norm() > c.contradict_clear_m {
                return false;
            }
            let front = o.track.position;
            let against = o
                .contributions
                .iter()
                .filter(|k| !feeds(e, &k.robot))
                .filter(|k| {
                    self.robot_positions.get(&k.robot).is_some_and(|(stamp, at)| {
                        *stamp >= fresh_from && (at - p).norm() <= c.contradict_range_m && !in_shadow(*at, front, p, c.contradict_shadow_m)
                    })
                })
                .count();
            against >= need
        })
    }

    /// Is a frame stamped `stamp_ns` too old to fuse live?
    pub fn is_stale(&self, stamp_ns: i64) -> bool {
        self.clock_ns != i64::MIN && stamp_ns < self.clock_ns - self.max_age_ns()
    }

    fn max_age_ns(&self) -> i64 {
        crate::nanos(self.config.max_age())
    }

    /// How long a site track may go without a sensor's support and still be shown, ns.
    fn unsupported_ns(&self) -> i64 {
        crate::nanos(std::time::Duration::from_millis(self.config.unsupported_ms))
    }

    /// The robots' contributions to site track `id` (empty when it has none or is gone).
    pub fn contributions(&self, id: u64) -> &[Contribution] {
        self.entries.iter().find(|e| e.track.id == id).map_or(&[], |e| &e.contributions)
    }

    /// The live site tracks (those a robot feeds), by id.
    pub fn tracks(&self) -> Vec<SiteTrack> {
        let mut v: Vec<SiteTrack> = self.entries.iter().filter(|e| self.shown(e)).map(|e| e.track.clone()).collect();
        v.sort_by_key(|t| t.id);
        v
    }

    /// How many site tracks [`SiteFusion::tracks`] shows.
    pub fn live_count(&self) -> usize {
        self.entries.iter().filter(|e| self.shown(e)).count()
    }

    /// Whether a site track is shown live: fed, supported lately, and neither contradicted
    /// nor outvoted.
    fn shown(&self, e: &Entry) -> bool {
        let unsupported_ns = self.unsupported_ns();
        !e.contributions.is_empty()
            && (self.config.unsupported_ms == 0 || e.track.stamp_ns.saturating_sub(e.supported_ns) <= unsupported_ns)
            && !self.contradicted(e)
            && !self.outvoted(e)
    }

    /// `robot` started a new run: its track ids start over, so none of its old tracks is
    /// superseded any more.
    pub fn new_run(&mut self, robot: &Id) {
        self.superseded.retain(|(r, _), _| r != robot);
        self.left.retain(|(r, _), _| r != robot);
    }

    /// Ends every contribution of `robot` (it went offline); the site tracks it alone
    /// fed end at once, as do those coasting.
    pub fn drop_robot(&mut self, robot: &Id) -> Vec<u64> {
        self.robot_positions.remove(robot);
        for e in &mut self.entries {
            e.contributions.retain(|c| &c.robot != robot);
        }
        self.superseded.retain(|(r, _), _| r != robot);
        self.left.retain(|(r, _), _| r != robot);
        self.finish_empty(i64::MAX)
    }

    /// Ends the site tracks no robot feeds whose last estimate is older than `keep_from_ns`.
    fn finish_empty(&mut self, keep_from_ns: i64) -> Vec<u64> {
        let done = |e: &Entry| e.contributions.is_empty() && e.track.stamp_ns < keep_from_ns;
        let ended: Vec<u64> = self.entries.iter().filter(|e| done(e)).map(|e| e.track.id).collect();
        if self.config.resume_ms > 0 {
            for e in self.entries.iter().filter(|e| done(e)) {
                self.ended_tracks.insert(e.track.id, e.track.clone());
            }
        }
        self.entries.retain(|e| !done(e));
        if !ended.is_empty() {
            self.close_since.retain(|(a, b), _| !ended.contains(a) && !ended.contains(b));
            self.superseded.retain(|_, s| !ended.contains(s));
        }
        ended
    }

    /// The cost of pairing across a difference `d` of covariance `s` (both estimates'),
    /// or none outside the gate: within `gate_m` (the config's, or a coasting person's
    /// widened one, `coast_speed_mps`), and (with `gate_sigmas`) within that many
    /// standard deviations, `gate_floor_m` added to `s`. The cost is the squared
    /// Mahalanobis distance (the squared distance in `gate_floor_m` units without it).
    fn gate(&self, d: Vector2<f64>, s: &Matrix2<f64>, gate_m: f64) -> Option<f64> {
        let (sigmas, floor) = (self.config.gate_sigmas, self.config.gate_floor_m.max(1e-3));
        // (A NaN difference fails this too.)
        if d.norm().partial_cmp(&gate_m).is_none_or(|o| o == std::cmp::Ordering::Greater) {
            return None;
        }
        let s = (s + s.transpose()) * 0.5 + Matrix2::identity() * floor * floor;
        let m2 = s.try_inverse().map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[(0, 0)]);
        if sigmas > 0.0 { (m2 <= sigmas * sigmas).then_some(m2) } else { Some(d.norm_squared() / (floor * floor)) }
    }

    /// Step 2a: each unassigned observation of `robot` whose track id fed a site track
    /// before it left the frame (within `resume_ms`) goes back to that site track: a live
    /// one that has no other track of `robot` and whose other robots see the worker within
    /// `split_m`, or an ended one, which lives again under its id.
    /// Returns the site tracks taken back.
    fn resume(&mut self, robot: &Id, stamp_ns: i64, observations: &[Contribution], result: &mut [u64]) -> Vec<u64> {
        let mut resumed = Vec::new();
        let (combine, age_sigma, split) = (self.config.combine, self.config.age_sigma_mps, self.config.split_m);
        for (i, o) in observations.iter().enumerate() {
            if result[i] != 0 {
                continue;
            }
            let Some(&(site_id, _, was_person)) = self.left.get(&(robot.clone(), o.track_id)) else { continue };
            // Left unlabelled, back a person: perhaps another object under the lost id.
            if !was_person && o.label == Label::Person && !self.config.resume_unlabelled_as_person {
                self.left.remove(&(robot.clone(), o.track_id));
                continue;
            }
            let taken = match self.entries.iter_mut().find(|e| e.track.id == site_id) {
                Some(e) => {
                    let others = measured(&e.contributions);
                    let fits = labels_compatible(o.label, e.track.label)
                        && !e.contributions.iter().any(|c| &c.robot == robot)
                        && (others.is_empty() || (fuse_positions(&others, stamp_ns, combine, age_sigma).0 - o.position).norm() <= split);
                    if fits {
                        e.contributions.push(o.clone());
                    }
                    fits
                }
                None => match self.ended_tracks.remove(&site_id) {
                    Some(track) if labels_compatible(o.label, track.label) => {
                        self.entries.push(Entry::new(track, o.clone()));
                        true
                    }
                    _ => false,
                },
            };
            // A person's id back on an object the robot does not call a person: the agent's
            // reacquire gave the id to a new track (the label is earned again), perhaps
            // another object; the person's record stays for when he comes back under it.
            let another_object = self.config.resume_keeps_person && was_person && o.label != Label::Person;
            if taken || !another_object {
                self.left.remove(&(robot.clone(), o.track_id));
            }
            if taken {
                result[i] = site_id;
                resumed.push(site_id);
            }
        }
        resumed
    }

    /// Step 3 (`reacquire_ended`): the person's site track that ended nearest `o`, a
    /// person's robot track no site track took, within `gate_m` plus `coast_speed_mps`
    /// times the time since its last estimate (at most `coast_reach_max_m`), taken out of
    /// the ended ones. If it turns out to be a worker another site track was live on
    /// before, it merges into that one ([`Entry::reacquired`]).
    fn reacquire_ended(&mut self, o: &Contribution) -> Option<SiteTrack> {
        if !self.config.reacquire_ended || o.label != Label::Person {
            return None;
        }
        let c = &self.config;
        let reach = |t: &SiteTrack| {
            let since_s = o.stamp_ns.saturating_sub(t.stamp_ns).max(0) as f64 * 1e-9;
            (c.gate_m + c.coast_speed_mps * since_s).min(c.coast_reach_max_m.max(c.gate_m))
        };
        let id = self
            .ended_tracks
            .values()
            .filter(|t| t.label == Label::Person)
            .filter_map(|t| {
                let d = (t.position - o.position).norm();
                (d <= reach(t)).then_some((d, t.id))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))?
            .1;
        self.ended_tracks.remove(&id)
    }

    /// Step 1b: `robot`'s measured tracks bound in step 1 to site tracks that other robots
    /// also measure are reassigned, together, to the site tracks whose other robots see
    /// them nearest (an optimal assignment over those site tracks and the ones `robot`
    /// does not feed, within `gate_m`), a binding kept at `rebind_m` less than its
    /// distance, a move only to a site track of the same label (a person track that
    /// drifted onto a machine does not make the machine's track a person). Nothing is done
    /// unless one of them lies more than `rebind_m` from its site track's other robots. A
    /// site track only `robot` feeds is left alone, except that the robot's measured tracks
    /// bound to nothing or where no other robot's LiDAR sees the worker may take a bound
    /// track's site track (`rebind_new_ms`), which that one then leaves.
    fn rebind(&mut self, robot: &Id, stamp_ns: i64, observations: &[Contribution], result: &mut [u64]) {
        let (combine, age_sigma, margin, gate) = (self.config.combine, self.config.age_sigma_mps, self.config.rebind_m, self.config.gate_m);
        let outlier_m = self.config.merge_outlier_m;
        // What the other robots measure, without their outliers (a track of theirs that
        // drifted off the worker).
        let seen_by_others = |e: &Entry| {
            let others: Vec<&Contribution> = e.contributions.iter().filter(|c| &c.robot != robot && c.lidar).collect();
            let kept: Vec<&Contribution> = others.iter().copied().filter(|c| !outlier_among(c, &others, outlier_m)).collect();
            (!kept.is_empty()).then(|| (fuse_positions(&kept, stamp_ns, combine, age_sigma).0, kept.len()))
        };
        // (observation, entry it is bound to, where the entry's other robots see him).
        let mut bound = Vec::new();
        for (j, e) in self.entries.iter().enumerate() {
            let Some(c) = e.contributions.iter().find(|c| &c.robot == robot && c.lidar) else { continue };
            let Some(i) = (0..observations.len()).find(|&i| observations[i].track_id == c.track_id && result[i] == e.track.id) else {
                continue;
            };
            if let Some((p, n)) = seen_by_others(e) {
                bound.push((i, j, p, n));
            }
        }
        if !bound.iter().any(|&(i, _, p, _)| (observations[i].position - p).norm() > margin) {
            return;
        }
        // Columns: the bound entries, then the measured ones robot does not feed near any
        // of its bound tracks.
        let mut columns: Vec<(usize, Vector2<f64>)> = bound.iter().map(|&(_, j, p, _)| (j, p)).collect();
        for (j, e) in self.entries.iter().enumerate() {
            if e.contributions.iter().any(|c| &c.robot == robot)
                || !bound.iter().any(|&(i, _, _, _)| (e.track.position - observations[i].position).norm() <= 2.0 * gate)
            {
                continue;
            }
            if let Some((p, _)) = seen_by_others(e) {
                columns.push((j, p));
            } else if self.config.rebind_to_predicted && !e.contributions.is_empty() {
                // What the other robots only predict there (they coast the worker).
                let all: Vec<&Contribution> = e.contributions.iter().collect();
                columns.push((j, fuse_positions(&all, stamp_ns, combine, age_sigma).0));
            }
        }
        // Further rows, for the bound entries only, at their plain distance: the robot's
        // measured tracks bound to nothing (nor coming back under an id they had) or where
        // no other robot measures the worker. One takes a binding from a bound track
        // rebind_m farther off, which is then matched anew: a young one (in the robot's
        // frames at most rebind_new_ms) from any, an older one only where at least two
        // other robots measure the worker (with one, which of the two robots' tracks slid
        // off him is a guess).
        let young_ns = crate::nanos(std::time::Duration::from_millis(self.config.rebind_new_ms));
        let times = self.track_times.get(robot).map_or(&[][..], Vec::as_slice);
        let young = |o: &Contribution| times.iter().find(|t| t.track_id == o.track_id).is_some_and(|t| t.young(o.stamp_ns, young_ns));
        // (observation, entry it is bound to if any, young).
        // An older track can take only a binding two or more other robots measure.
        let any_for_older = bound.iter().any(|b| b.3 >= 2);
        let new_rows: Vec<(usize, Option<usize>, bool)> = if young_ns > 0 {
            (0..observations.len())
                .filter_map(|i| {
                    let o = &observations[i];
                    if !o.lidar || bound.iter().any(|&(b, _, _, _)| b == i) || !(any_for_older || young(o)) {
                        return None;
                    }
                    if result[i] == 0 {
                        return (!self.left.contains_key(&(robot.clone(), o.track_id))).then(|| (i, None, young(o)));
                    }
                    let j = self.entries.iter().position(|e| e.track.id == result[i])?;
                    let mine = self.entries[j].contributions.iter().any(|c| &c.robot == robot && c.track_id == o.track_id);
                    mine.then(|| (i, Some(j), young(o)))
                })
                .collect()
        } else {
            Vec::new()
        };
        let mut m = CostMatrix::new(bound.len() + new_rows.len(), columns.len());
        for (a, &(i, j, _, _)) in bound.iter().enumerate() {
            let o = &observations[i];
            for (b, &(k, p)) in columns.iter().enumerate() {
                let d = (o.position - p).norm();
                if k == j {
                    m.set(a, b, (d - margin).max(0.0));
                } else if d <= gate && o.label == self.entries[k].track.label {
                    m.set(a, b, d);
                }
            }
        }
        for (a, &(i, _, young)) in new_rows.iter().enumerate() {
            let o = &observations[i];
            for (b, &(k, p)) in columns.iter().take(bound.len()).enumerate() {
                let d = (o.position - p).norm();
                if (young || bound[b].3 >= 2) && d <= margin && labels_compatible(o.label, self.entries[k].track.label) {
                    m.set(bound.len() + a, b, d);
                }
            }
        }
        let pairs = solve_assignment(&m);
        // (observation, entry it leaves if bound, entry it goes to if any).
        let mut changes: Vec<(usize, Option<usize>, Option<usize>)> = Vec::new();
        for (a, &(i, j, _, _)) in bound.iter().enumerate() {
            match pairs.iter().find(|&&(r, _)| r == a).map(|&(_, b)| columns[b].0) {
                Some(k) if k == j => {}
                to => changes.push((i, Some(j), to)),
            }
        }
        for &(r, b) in pairs.iter().filter(|&&(r, _)| r >= bound.len()) {
            let (i, from, _) = new_rows[r - bound.len()];
            changes.push((i, from, Some(columns[b].0)));
        }
        if self.kept_by_motion(stamp_ns, observations, &changes) {
            return;
        }
        let mut taken = Vec::with_capacity(changes.len());
        for &(i, from, to) in &changes {
            let c = match from {
                Some(j) => {
                    let e = &mut self.entries[j];
                    let Some(n) = e.contributions.iter().position(|c| &c.robot == robot) else { continue };
                    e.contributions.remove(n)
                }
                None => observations[i].clone(),
            };
            result[i] = 0;
            if let Some(k) = to {
                result[i] = self.entries[k].track.id;
                taken.push((k, c));
            }
        }
        for (k, c) in taken {
            self.entries[k].contributions.push(c);
        }
    }

    /// Whether the site tracks' remembered motion says the robot's bound tracks that
    /// `changes` would move to other site tracks are right where they are
    /// (`rebind_motion_margin_mps`).
    fn kept_by_motion(&self, stamp_ns: i64, observations: &[Contribution], changes: &[(usize, Option<usize>, Option<usize>)]) -> bool {
        let margin = self.config.rebind_motion_margin_mps;
        if margin.is_nan() || margin < 0.0 {
            return false;
        }
        let memory_ns = crate::nanos(std::time::Duration::from_millis(self.config.motion_memory_ms));
        let remembered = |j: usize| self.entries[j].motion.filter(|&(_, t)| stamp_ns.saturating_sub(t) <= memory_ns).map(|(v, _)| v);
        let (mut kept, mut moved, mut n) = (0.0, 0.0, 0);
        for &(i, from, to) in changes {
            let (Some(j), Some(k)) = (from, to) else { continue };
            let (Some(vj), Some(vk)) = (remembered(j), remembered(k)) else { continue };
            let v = observations[i].velocity;
            kept += (v - vj).norm();
            moved += (v - vk).norm();
            n += 1;
        }
        n > 0 && kept + margin <= moved
    }

    /// Step 6: merges site tracks of disjoint robots that have coincided long enough, or
    /// at once when one of them was just taken back (`resumed`): the robot vouches for
    /// its identity, and the other is what the site made of the worker while it was away.
    fn merge_coinciding(&mut self, result: &mut [u64], resumed: &[u64]) -> Vec<(u64, u64)> {
        let (merge_m, after_ns) = (self.config.merge_m, crate::nanos(std::time::Duration::from_millis(self.config.merge_after_ms)));
        let now = self.clock_ns;
        let mut close = std::collections::HashMap::new();
        let mut due = Vec::new();
        // Each live track's position at the site's newest stamp, once, when a pair needs
        // it (most pairs are not mergeable: one robot measures both).
        let mut at_now: Vec<Option<Vector2<f64>>> = vec![None; self.entries.len()];
        // A robot's track a sensor supported within sensed_hold_ms still sees its worker:
        // one of two workers close together is lost for a frame or two at a time.
        // Only a track older than rebind_new_ms counts so: a new one beside an old one is
        // more often a body split in two or a track given another object.
        let hold_ns = crate::nanos(std::time::Duration::from_millis(self.config.sensed_hold_ms));
        let young_ns = crate::nanos(std::time::Duration::from_millis(self.config.rebind_new_ms));
        let times = &self.track_times;
        let seen = |c: &Contribution| {
            hold_ns > 0
                && times
                    .get(&c.robot)
                    .and_then(|v| v.iter().find(|t| t.track_id == c.track_id))
                    .is_some_and(|t| c.stamp_ns.saturating_sub(t.sensed_ns) <= hold_ns && !t.young(c.stamp_ns, young_ns))
        };
        let (combine, age_sigma) = (self.config.combine, self.config.age_sigma_mps);
        let mut position = |entries: &[Entry], i: usize| {
            *at_now[i].get_or_insert_with(|| fuse_positions(&measured(&entries[i].contributions), now, combine, age_sigma).0)
        };
        for a in 0..self.entries.len() {
            for b in a + 1..self.entries.len() {
                let (ea, eb) = (&self.entries[a], &self.entries[b]);
                if ea.contributions.is_empty() || eb.contributions.is_empty() || !labels_compatible(ea.track.label, eb.track.label) {
                    continue;
                }
                if !mergeable(&ea.contributions, &eb.contributions, self.config.merge_outlier_m, self.config.apart_robots, seen) {
                    continue;
                }
                if (position(&self.entries, a) - position(&self.entries, b)).norm() > merge_m || self.apart_groups(a, b) {
                    continue;
                }
                let key = (ea.track.id.min(eb.track.id), ea.track.id.max(eb.track.id));
                let since = if resumed.contains(&key.0) || resumed.contains(&key.1) {
                    now.saturating_sub(after_ns)
                } else {
                    self.close_since.get(&key).copied().unwrap_or(now)
                };
                close.insert(key, since);
                if now.saturating_sub(since) >= after_ns {
                    due.push(key);
                }
            }
        }
        self.close_since = close;
        let mut merged = Vec::new();
        for (lower, higher) in due {
            // Either may have been merged already this update.
            let (Some(mut i), Some(mut f)) =
                (self.entries.iter().position(|e| e.track.id == lower), self.entries.iter().position(|e| e.track.id == higher))
            else {
                continue;
            };
            // Into the lower id (the older track), unless that one was revived on position
            // alone after the other was live: the other's identity stands.
            if self.entries[i].reacquired && self.entries[f].live_since_ns < self.entries[i].live_since_ns {
                std::mem::swap(&mut i, &mut f);
            }
            let (into, from) = (self.entries[i].track.id, self.entries[f].track.id);
            if !mergeable(
                &self.entries[i].contributions,
                &self.entries[f].contributions,
                self.config.merge_outlier_m,
                self.config.apart_robots,
                seen,
            ) {
                continue;
            }
            // A robot on both keeps its measured track; the coasting one is superseded.
            let moved = std::mem::take(&mut self.entries[f].contributions);
            let outlier_m = self.config.merge_outlier_m;
            for c in moved {
                let into_entry = &mut self.entries[i];
                match into_entry.contributions.iter().position(|d| d.robot == c.robot) {
                    // Both measured: the robot keeps the one nearer the others.
                    Some(k) if c.lidar && into_entry.contributions[k].lidar && outlier_m > 0.0 => {
                        let all = &into_entry.contributions;
                        let off = |x: &Contribution| off_others(x, all).unwrap_or(0.0);
                        if off(&c) < off(&all[k]) {
                            let old = std::mem::replace(&mut into_entry.contributions[k], c);
                            self.superseded.insert((old.robot, old.track_id), into);
                        } else {
                            self.superseded.insert((c.robot, c.track_id), into);
                        }
                    }
                    Some(k) if c.lidar => {
                        let old = std::mem::replace(&mut into_entry.contributions[k], c);
                        self.superseded.insert((old.robot, old.track_id), into);
                    }
                    Some(_) => {
                        self.superseded.insert((c.robot, c.track_id), into);
                    }
                    None => into_entry.contributions.push(c),
                }
            }
            for s in self.superseded.values_mut().filter(|s| **s == from) {
                *s = into;
            }
            for (s, _, _) in self.left.values_mut().filter(|(s, _, _)| *s == from) {
                *s = into;
            }
            let (first_seen, supported, supported_at) =
                (self.entries[f].track.first_seen_ns, self.entries[f].supported_ns, self.entries[f].supported_at);
            if supported > self.entries[i].supported_ns {
                (self.entries[i].supported_ns, self.entries[i].supported_at) = (supported, supported_at);
            }
            let t = &mut self.entries[i].track;
            t.first_seen_ns = t.first_seen_ns.min(first_seen);
            self.entries.remove(f);
            for r in result.iter_mut().filter(|r| **r == from) {
                *r = into;
            }
            self.close_since.retain(|(a, b), _| *a != from && *b != from);
            merged.push((from, into));
        }
        merged
    }

    /// Step 5b: each site track this frame touched and each other within `regroup_m` of
    /// it, both measured by at least `regroup_min_robots` robots' LiDAR, have their
    /// measured contributions regrouped when [`SiteFusion::regrouping`] finds two groups
    /// other than their bindings. Returns the site tracks it changed.
    fn regroup(&mut self, robot: &Id, observations: &[Contribution], result: &mut [u64]) -> Vec<u64> {
        let regroup_m = self.config.regroup_m;
        let mut changed = Vec::new();
        if regroup_m.is_nan() || regroup_m <= 0.0 {
            return changed;
        }
        let min = self.config.regroup_min_robots.max(1) as usize;
        let now = self.clock_ns;
        // Each site track's measured contributions' mean at `now`, when it has enough.
        let means: Vec<Option<Vector2<f64>>> = self
            .entries
            .iter()
            .map(|e| {
                let (_, mean, n) = scatter(e.contributions.iter().filter(|c| c.lidar).map(|c| c.predicted(now)));
                (n >= min).then_some(mean)
            })
            .collect();
        let touched: Vec<bool> = self.entries.iter().map(|e| result.contains(&e.track.id)).collect();
        for a in 0..self.entries.len() {
            let Some(pa) = means[a].filter(|_| touched[a]) else { continue };
            for b in 0..self.entries.len() {
                // Each pair once: a touched `b` before `a` took it as its own `a`.
                let Some(pb) = means[b].filter(|_| b != a && !(b < a && touched[b])) else { continue };
                if (pa - pb).norm() > regroup_m || !labels_compatible(self.entries[a].track.label, self.entries[b].track.label) {
                    continue;
                }
                let Some(to_a) = self.regrouping(a, b) else { continue };
                let (ia, ib) = (self.entries[a].track.id, self.entries[b].track.id);
                // (contribution, goes to a): the measured ones where the split puts them; a
                // robot's other one (it coasts it) leaves the site track its measured one
                // joins for the one that one left.
                let mut moving: Vec<(Contribution, bool)> = Vec::new();
                let mut to_a = to_a.into_iter();
                for (j, in_a) in [(a, true), (b, false)] {
                    let (lidar, rest): (Vec<Contribution>, Vec<Contribution>) =
                        std::mem::take(&mut self.entries[j].contributions).into_iter().partition(|c| c.lidar);
                    self.entries[j].contributions = rest;
                    moving.extend(lidar.into_iter().map(|c| (c, to_a.next().unwrap_or(in_a))));
                }
                for (j, in_a) in [(a, true), (b, false)] {
                    let (displaced, stay): (Vec<Contribution>, Vec<Contribution>) = std::mem::take(&mut self.entries[j].contributions)
                        .into_iter()
                        .partition(|c| moving.iter().any(|(m, goes_to_a)| m.robot == c.robot && *goes_to_a == in_a));
                    self.entries[j].contributions = stay;
                    moving.extend(displaced.into_iter().map(|c| (c, !in_a)));
                }
                for (c, goes_to_a) in moving {
                    let (from, to) = if goes_to_a { (ib, ia) } else { (ia, ib) };
                    if &c.robot == robot
                        && let Some(i) = (0..observations.len()).find(|&i| observations[i].track_id == c.track_id && result[i] == from)
                    {
                        result[i] = to;
                    }
                    self.entries[if goes_to_a { a } else { b }].contributions.push(c);
                }
                changed.extend([ia, ib]);
            }
        }
        changed
    }

    /// The measured (LiDAR) contributions of site tracks `a` and `b`, `a`'s first, split
    /// in two groups along the axis they spread most on: for each, whether it goes to `a`.
    /// `None` unless the best split (at least `regroup_min_robots` in each group, no robot
    /// twice in one, each group under the id its motion or most of its tracks point to)
    /// moves a track, leaves at most `regroup_share` of the tracks' scatter about their
    /// common mean and at most `regroup_gain` of their scatter about their own site
    /// tracks' means, with the groups' means `regroup_sep_m` or more apart.
    fn regrouping(&self, a: usize, b: usize) -> Option<Vec<bool>> {
        let c = &self.config;
        let min = c.regroup_min_robots.max(1) as usize;
        let now = self.clock_ns;
        let (ea, eb) = (&self.entries[a], &self.entries[b]);
        let (members, at) = self.measured_pair(a, b, now);
        let n = at.len();
        if n < 2 * min || at.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return None;
        }
        let (total, mean, _) = scatter(at.iter().copied());
        let in_a: Vec<bool> = members.iter().map(|m| m.1).collect();
        let (current, _, _, _) = two_groups(&at, &in_a);
        // The principal axis of the points' spread.
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in &at {
            let d = p - mean;
            (sxx, sxy, syy) = (sxx + d.x * d.x, sxy + d.x * d.y, syy + d.y * d.y);
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let axis = Vector2::new(angle.cos(), angle.sin());
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| at[i].dot(&axis).total_cmp(&at[j].dot(&axis)));
        // The tightest split (within-group scatter, whether each goes left, the distance
        // between the groups' means) that puts no robot twice in one group.
        let mut best: Option<(f64, Vec<bool>, f64)> = None;
        for s in min..=n.saturating_sub(min) {
            let mut is_left = vec![false; n];
            for &i in &order[..s] {
                is_left[i] = true;
            }
            let (within, sep, _, _) = two_groups(&at, &is_left);
            let valid = (0..n).all(|i| (i + 1..n).all(|j| members[j].0.robot != members[i].0.robot || is_left[j] != is_left[i]));
            // Robots whose LiDAR measures a track in each group: they see two there.
            let twice = (0..n).filter(|&i| is_left[i] && (0..n).any(|j| !is_left[j] && members[j].0.robot == members[i].0.robot)).count();
            if valid && twice >= c.regroup_seen_twice as usize && best.as_ref().is_none_or(|(w, _, _)| within < *w) {
                best = Some((within, is_left, sep));
            }
        }
        let (within, is_left, sep) = best?;
        if !(within <= c.regroup_share * total && within <= c.regroup_gain * current && sep >= c.regroup_sep_m) {
            return None;
        }
        // Which group goes to `a`: by the site tracks' velocities from before their
        // workers met, where those tell the groups apart by regroup_motion_margin_mps
        // (two workers passing each other the opposite way); else the id most of each
        // group's tracks fed.
        let moves = |left_to_a: bool| (0..n).filter(|&i| (is_left[i] == left_to_a) != members[i].1).count();
        let memory_ns = crate::nanos(std::time::Duration::from_millis(self.config.motion_memory_ms));
        let remembered = |e: &Entry| e.motion.filter(|&(_, t)| now.saturating_sub(t) <= memory_ns).map(|(v, _)| v);
        let velocity = |left: bool| {
            let (sum, k) =
                (0..n).filter(|&i| is_left[i] == left).fold((Vector2::zeros(), 0usize), |(s, k), i| (s + members[i].0.velocity, k + 1));
            sum / k.max(1) as f64
        };
        let by_motion = match (remembered(ea), remembered(eb)) {
            (Some(va), Some(vb)) if c.regroup_motion_margin_mps >= 0.0 => {
                let (vl, vr) = (velocity(true), velocity(false));
                let (kept, crossed) = ((vl - va).norm() + (vr - vb).norm(), (vl - vb).norm() + (vr - va).norm());
                ((kept - crossed).abs() >= c.regroup_motion_margin_mps).then_some(kept < crossed)
            }
            _ => None,
        };
        let left_to_a = by_motion.unwrap_or(moves(true) <= moves(false));
        (moves(left_to_a) > 0).then(|| (0..n).map(|i| is_left[i] == left_to_a).collect())
    }

    /// Where `c` puts its worker's body centre at `now` in the regrouping: the robot's
    /// LiDAR sees the near side of a body, so its track lies about `regroup_view_bias_m`
    /// short of the centre, on the line from the robot.
    fn body_centre(&self, c: &Contribution, now: i64) -> Vector2<f64> {
        let (p, bias) = (c.predicted(now), self.config.regroup_view_bias_m);
        match self.robot_positions.get(&c.robot) {
            Some((_, r)) if bias != 0.0 && (p - r).norm() > 1e-6 => p + (p - r).normalize() * bias,
            _ => p,
        }
    }

    /// Whether site tracks `a` and `b` are two workers where they are (step 5b; such a
    /// pair is not merged): each measured by at least `regroup_min_robots` robots' LiDAR,
    /// whose tracks' body centres scatter about their own site tracks' means by at most
    /// `regroup_share` of their scatter about the common mean, the means `regroup_sep_m` or
    /// more apart.
    fn apart_groups(&self, a: usize, b: usize) -> bool {
        let c = &self.config;
        if c.regroup_m.is_nan() || c.regroup_m <= 0.0 {
            return false;
        }
        let (members, at) = self.measured_pair(a, b, self.clock_ns);
        let in_a: Vec<bool> = members.iter().map(|m| m.1).collect();
        let (within, sep, na, nb) = two_groups(&at, &in_a);
        let min = c.regroup_min_robots.max(1) as usize;
        na >= min && nb >= min && within <= c.regroup_share * scatter(at.iter().copied()).0 && sep >= c.regroup_sep_m
    }

    /// The LiDAR-measured contributions of site tracks `a` and `b`, `a`'s first, each with
    /// whether it is `a`'s, and their body centres at `now` ([`SiteFusion::body_centre`]).
    fn measured_pair(&self, a: usize, b: usize, now: i64) -> (Vec<(&Contribution, bool)>, Vec<Vector2<f64>>) {
        let members: Vec<(&Contribution, bool)> = [(a, true), (b, false)]
            .into_iter()
            .flat_map(|(j, in_a)| self.entries[j].contributions.iter().filter(|c| c.lidar).map(move |c| (c, in_a)))
            .collect();
        let at = members.iter().map(|(m, _)| self.body_centre(m, now)).collect();
        (members, at)
    }

    /// Remembers the velocity of each updated site track that no other live one lies
    /// within `motion_clear_m` of.
    fn remember_motion(&mut self, updated: &[SiteTrack]) {
        let clear = self.config.motion_clear_m;
        for t in updated {
            let crowded = self
                .entries
                .iter()
                .any(|e| e.track.id != t.id && !e.contributions.is_empty() && (e.track.position - t.position).norm() < clear);
            if !crowded && let Some(e) = self.entries.iter_mut().find(|e| e.track.id == t.id) {
                e.motion = Some((t.velocity, t.stamp_ns));
            }
        }
    }

    /// Fuses one frame of `robot`: all its tracks at `stamp_ns`, in the site frame.
    pub fn update(&mut self, robot: &Id, stamp_ns: i64, observations: &[Contribution]) -> FusionOutput {
        self.clock_ns = self.clock_ns.max(stamp_ns);
        let split = self.config.split_m;
        // The site track each observation goes to (0: not yet decided).
        let mut result: Vec<u64> = vec![0; observations.len()];

        // 0. Tracks of this robot superseded by another of its tracks: filed under that
        // one's site track, feeding nothing; forgotten once the robot drops them.
        // One the robot's LiDAR measures again `release_m` away from that site track,
        // where another robot's track of it sees someone, is a second worker: it is
        // matched like a new track (step 2).
        self.superseded.retain(|(r, t), _| r != robot || observations.iter().any(|o| o.track_id == *t));
        let filed = &self.superseded;
        self.superseded_seen.retain(|k, _| filed.contains_key(k));
        let max_age_ns = self.max_age_ns();
        for (i, o) in observations.iter().enumerate() {
            let key = (robot.clone(), o.track_id);
            let Some(&s) = self.superseded.get(&key) else { continue };
            if o.lidar {
                self.superseded_seen.insert(key.clone(), (o.position, o.stamp_ns));
            }
            let release = self.config.release_m;
            let near = |p: &Vector2<f64>| (p - o.position).norm() < release;
            // Someone another robot's LiDAR sees there, outside site track `s` too.
            let seen_elsewhere = || {
                self.entries.iter().any(|e| e.contributions.iter().any(|c| &c.robot != robot && c.lidar && near(&c.position)))
                    || self
                        .superseded_seen
                        .iter()
                        .any(|((r, _), (p, t))| r != robot && stamp_ns.saturating_sub(*t) <= max_age_ns && near(p))
            };
            let feeds_there = || {
                self.entries.iter().any(|e| {
                    e.track.id != s
                        && e.contributions.iter().any(|c| &c.robot == robot && c.track_id != o.track_id && c.sensed() && near(&c.position))
                })
            };
            let second_worker = release > 0.0
                && o.lidar
                && self.entries.iter().find(|e| e.track.id == s).is_some_and(|e| {
                    (e.track.position - o.position).norm() >= release
                        && (e.contributions.iter().any(|c| &c.robot != robot && c.lidar && near(&c.position))
                            || (self.config.release_seen_anywhere && seen_elsewhere() && !feeds_there()))
                });
            if second_worker {
                self.superseded.remove(&key);
                self.superseded_seen.remove(&key);
            } else {
                result[i] = s;
            }
        }

        if self.config.rebind_new_ms > 0 || self.config.sensed_hold_ms > 0 {
            let times = match self.track_times.get_mut(robot) {
                Some(v) => v,
                None => self.track_times.entry(robot.clone()).or_default(),
            };
            times.retain(|t| observations.iter().any(|o| o.track_id == t.track_id));
            for o in observations {
                let sensed_ns = if o.sensed() { o.stamp_ns } else { i64::MIN };
                match times.iter_mut().find(|t| t.track_id == o.track_id) {
                    Some(t) => t.sensed_ns = t.sensed_ns.max(sensed_ns),
                    None => times.push(TrackTimes { track_id: o.track_id, first_ns: o.stamp_ns, sensed_ns }),
                }
            }
        }

        // 1. Existing bindings of this robot.
        let combine = self.config.combine;
        let (margin, outlier_m) = (self.config.rebind_m, self.config.merge_outlier_m);
        // Whether step 1b may move anything: one of the robot's measured tracks lies more
        // than rebind_m from what its site track's other robots measure (without their
        // outliers; where there are outliers, step 1b looks itself).
        let mut suspect = false;
        for e in self.entries.iter_mut() {
            let Some(k) = e.contributions.iter().position(|c| &c.robot == robot) else { continue };
            let gone = e.contributions.remove(k);
            let Some(i) = observations.iter().position(|o| o.track_id == gone.track_id) else {
                if self.config.resume_ms > 0 {
                    record_left(&mut self.left, &gone, e.track.id, self.config.resume_keeps_person);
                }
                continue;
            };
            // Still consistent with the other robots?
            let others =
                if self.config.split_by_sensed && observations[i].sensed() { sensed(&e.contributions) } else { measured(&e.contributions) };
            let off = (!others.is_empty())
                .then(|| (fuse_positions(&others, stamp_ns, combine, self.config.age_sigma_mps).0 - observations[i].position).norm());
            if off.is_none_or(|d| d <= split) {
                if observations[i].lidar
                    && let Some(d) = off
                    && others.iter().all(|c| c.lidar)
                {
                    let outliers = others.iter().any(|c| outlier_among(c, &others, outlier_m));
                    suspect |= outliers || d > margin;
                }
                e.contributions.push(observations[i].clone());
                result[i] = e.track.id;
            }
        }
        // 1b. Bindings made crosswise between two workers close together: rebound.
        if margin > 0.0 && suspect {
            self.rebind(robot, stamp_ns, observations, &mut result);
        }

        // 2a. Tracks that come back under an id they had: their site track back, within
        // resume_ms of their last contribution.
        if self.config.resume_ms > 0 {
            let since = self.clock_ns.saturating_sub(crate::nanos(std::time::Duration::from_millis(self.config.resume_ms)));
            self.left.retain(|_, (_, last, _)| *last >= since);
            self.ended_tracks.retain(|_, t| t.stamp_ns >= since);
        }
        let resumed = if self.left.is_empty() { Vec::new() } else { self.resume(robot, stamp_ns, observations, &mut result) };

        // 2. Optimal matching of the rest to site tracks without this robot, or (for a
        // measured track) with a track of this robot that it only coasts: the robot found
        // the worker again under a new id before dropping the old one.
        let free: Vec<usize> = (0..observations.len()).filter(|&i| result[i] == 0).collect();
        let coasting_of = |e: &Entry| e.contributions.iter().position(|c| &c.robot == robot && !c.sensed());
        let candidates: Vec<usize> = (0..self.entries.len())
            .filter(|&j| {
                let e = &self.entries[j];
                !e.contributions.iter().any(|c| &c.robot == robot) || coasting_of(e).is_some()
            })
            .collect();
        let mut matched = vec![None; free.len()];
        let max_age_ns = self.max_age_ns();
        let on_path = self.config.match_on_path;
        let unsupported_ns = self.unsupported_ns();
        if !free.is_empty() && !candidates.is_empty() {
            let mut m = CostMatrix::new(free.len(), candidates.len());
            for (a, &i) in free.iter().enumerate() {
                let o = &observations[i];
                for (b, &j) in candidates.iter().enumerate() {
                    let e = &self.entries[j];
                    if !labels_compatible(o.label, e.track.label) {
                        continue;
                    }
                    let mine = e.contributions.iter().any(|c| &c.robot == robot);
                    if mine && !o.lidar {
                        continue;
                    }
                    // A coasting track from its last estimate, its velocity carried for
                    // max_age at most (a worker lost while walking has often stopped).
                    // A coasting person's gate widens at a walking pace (`coast_speed_mps`).
                    let mut gate_m = self.config.gate_m;
                    let (p, cov) = if e.contributions.is_empty() {
                        let coasted_s = stamp_ns.saturating_sub(e.track.stamp_ns) as f64 * 1e-9;
                        let dt = stamp_ns.saturating_sub(e.track.stamp_ns).min(max_age_ns) as f64 * 1e-9;
                        let mut cov = e.track.covariance;
                        // Both persons: an unlabelled track (a machine driving past) keeps
                        // the gate of the last estimate.
                        if e.track.label == Label::Person && o.label == Label::Person && self.config.coast_speed_mps > 0.0 {
                            let walked = (self.config.coast_speed_mps * coasted_s).min((self.config.coast_reach_max_m - gate_m).max(0.0));
                            gate_m += walked;
                            cov += Matrix2::identity() * walked * walked;
                        }
                        (e.track.position + e.track.velocity * dt, cov)
                    } else {
                        fuse_positions(&measured(&e.contributions), stamp_ns, combine, self.config.age_sigma_mps)
                    };
                    let p = e.matched_at(p, o.position, stamp_ns, on_path, unsupported_ns);
                    if let Some(cost) = self.gate(p - o.position, &(cov + o.covariance), gate_m) {
                        m.set(a, b, cost);
                    }
                }
            }
            for (a, b) in solve_assignment(&m) {
                matched[a] = Some(candidates[b]);
            }
        }
        for (a, &i) in free.iter().enumerate() {
            let o = observations[i].clone();
            match matched[a] {
                Some(j) => {
                    let site_id = self.entries[j].track.id;
                    if let Some(k) = coasting_of(&self.entries[j]) {
                        let old = self.entries[j].contributions.remove(k);
                        self.superseded.insert((old.robot, old.track_id), site_id);
                    }
                    self.entries[j].contributions.push(o);
                    result[i] = site_id;
                }
                None => {
                    // 3. A new site track, or a person's that ended near him, back.
                    let (track, reacquired) = match self.reacquire_ended(&o) {
                        Some(track) => (track, true),
                        None => (SiteTrack::of_one(self.allocate_id(), o.stamp_ns, &o), false),
                    };
                    result[i] = track.id;
                    self.entries.push(Entry { reacquired, ..Entry::new(track, o) });
                }
            }
        }

        // 4. Age out; coasting tracks end after coast_ms.
        let horizon = self.clock_ns.saturating_sub(self.max_age_ns());
        let resume = self.config.resume_ms > 0;
        let keeps_person = self.config.resume_keeps_person;
        for e in &mut self.entries {
            let id = e.track.id;
            let left = &mut self.left;
            e.contributions.retain(|c| {
                let keep = c.stamp_ns >= horizon;
                if !keep && resume {
                    record_left(left, c, id, keeps_person);
                }
                keep
            });
        }
        let coast_ns = crate::nanos(std::time::Duration::from_millis(self.config.coast_ms));
        let mut ended = self.finish_empty(self.clock_ns.saturating_sub(coast_ns).saturating_add(1));

        // 5b. Two site tracks close together whose measured tracks fall in two groups
        // other than their bindings: regrouped.
        let regrouped = self.regroup(robot, observations, &mut result);

        // 6. Coinciding tracks of disjoint robots (before fusing, so the survivor is fused
        // with what it took over).
        let merged = self.merge_coinciding(&mut result, &resumed);
        ended.extend(merged.iter().map(|m| m.0));

        // 5. Fuse the touched tracks.
        let (combine, age_sigma) = (self.config.combine, self.config.age_sigma_mps);
        let mut updated = Vec::new();
        for e in &mut self.entries {
            if !result.contains(&e.track.id) && !regrouped.contains(&e.track.id) {
                continue;
            }
            fuse_contributions(e, combine, age_sigma, self.config.person_min_share);
            updated.push(e.track.clone());
        }
        updated.sort_by_key(|t| t.id);
        if self.config.rebind_motion_margin_mps >= 0.0 {
            self.remember_motion(&updated);
        }
        FusionOutput { updated, assignment: result, ended, merged }
    }
}

/// Records that robot track `c` left site track `site_id`. With `keeps_person`, a record
/// of it as a person is not overwritten by one as anything else: the robot gave the
/// person's id to another object, which left again (resume).
fn record_left(left: &mut std::collections::HashMap<(Id, u64), (u64, i64, bool)>, c: &Contribution, site_id: u64, keeps_person: bool) {
    let person = c.label == Label::Person;
    let key = (c.robot.clone(), c.track_id);
    if keeps_person && !person && left.get(&key).is_some_and(|r| r.2) {
        return;
    }
    left.insert(key, (site_id, c.stamp_ns, person));
}

/// Whether `behind` lies in the shadow of a body at `front` (half-width `half_width_m`)
/// as seen from `eye`: farther, and within the body's angular half-width of its bearing.
fn in_shadow(eye: Vector2<f64>, front: Vector2<f64>, behind: Vector2<f64>, half_width_m: f64) -> bool {
    let (f, b) = (front - eye, behind - eye);
    let (rf, rb) = (f.norm(), b.norm());
    if rf <= 1e-6 || rb <= rf {
        return false;
    }
    let angle = (f.x * b.y - f.y * b.x).atan2(f.dot(&b)).abs();
    angle <= (half_width_m / rf).atan()
}

/// Two site tracks may be one worker when no robot feeds both, or when no robot that does
/// sees him in both (it coasts one of its two tracks, with neither LiDAR nor camera
/// support: two workers side by side, one held still on camera, are two).
/// A robot's contribution that lies more than `outlier_m` from what the others measure
/// (an outlier: its track drifted off the worker) does not count as measuring him.
/// Nor are they while at least `apart_robots` (> 0) robots keep a track in both (coasting
/// one), neither an outlier, and at least as many robots do so as feed only one of them:
/// those robots saw two workers and see one object for now. A few robots' stale copies
/// of a worker many others see once do not keep his site tracks apart.
/// Nor while a robot keeps a track in both that `seen` (an established track a sensor
/// supported lately) and each site track has robots of its own, or no fewer such robots
/// keep them apart than feed only one: that robot sees two workers close together and
/// loses one of them for a frame at a time.
fn mergeable(a: &[Contribution], b: &[Contribution], outlier_m: f64, apart_robots: u32, seen: impl Fn(&Contribution) -> bool) -> bool {
    let (mut apart, mut held, mut shared) = (0usize, 0usize, 0usize);
    let ok = a.iter().all(|c| {
        b.iter().find(|d| d.robot == c.robot).is_none_or(|d| {
            shared += 1;
            let off = outlier_m > 0.0 && (outlier(c, a, outlier_m) || outlier(d, b, outlier_m));
            if !off {
                apart += 1;
                held += usize::from(seen(c) && seen(d));
            }
            !(c.sensed() && d.sensed()) || off
        })
    });
    // A robot feeds a site track once: the contributions are its robots.
    let (only_a, only_b) = (a.len().saturating_sub(shared), b.len().saturating_sub(shared));
    let once = only_a + only_b;
    // Robots that saw both within sensed_hold_ms keep them apart where each has robots of
    // its own, or where no fewer robots feed only one of them.
    let held_apart = held > 0 && (only_a.min(only_b) > 0 || held >= once);
    ok && (apart_robots == 0 || apart < (apart_robots as usize).max(once)) && !held_apart
}

/// Whether `c`, one of `all`, lies farther than `outlier_m` from the mean of the other
/// LiDAR-supported contributions (false when there are none).
fn outlier(c: &Contribution, all: &[Contribution], outlier_m: f64) -> bool {
    off_others(c, all).is_some_and(|d| d > outlier_m)
}

/// How far `c` lies from the mean position of the other LiDAR-supported contributions of
/// `all`, metres; `None` when there are none.
fn off_others(c: &Contribution, all: &[Contribution]) -> Option<f64> {
    off_among(c, all.iter())
}

/// Whether `c` lies farther than `outlier_m` (> 0) from the mean of the others among `all`.
fn outlier_among(c: &Contribution, all: &[&Contribution], outlier_m: f64) -> bool {
    outlier_m > 0.0 && off_among(c, all.iter().copied()).is_some_and(|d| d > outlier_m)
}

/// [`off_others`] over any contributions, without collecting them.
fn off_among<'a>(c: &Contribution, all: impl Iterator<Item = &'a Contribution>) -> Option<f64> {
    let (mut sum, mut n) = (Vector2::zeros(), 0usize);
    for d in all.filter(|d| d.robot != c.robot && d.lidar) {
        sum += d.position;
        n += 1;
    }
    (n > 0).then(|| (c.position - sum / n as f64).norm())
}

/// The sum of the points' squared distances from their mean, the mean and their count.
fn scatter(points: impl Iterator<Item = Vector2<f64>> + Clone) -> (f64, Vector2<f64>, usize) {
    let (mut sum, mut n) = (Vector2::zeros(), 0usize);
    for p in points.clone() {
        sum += p;
        n += 1;
    }
    if n == 0 {
        return (0.0, sum, 0);
    }
    let mean = sum / n as f64;
    (points.map(|p| (p - mean).norm_squared()).sum(), mean, n)
}

/// Points `at` in two groups (`first[i]`: in the first): the sum of their scatters about
/// their own means, the distance between the means, and the groups' sizes.
fn two_groups(at: &[Vector2<f64>], first: &[bool]) -> (f64, f64, usize, usize) {
    let (wf, mf, nf) = scatter(at.iter().zip(first).filter(|(_, f)| **f).map(|(p, _)| *p));
    let (ws, ms, ns) = scatter(at.iter().zip(first).filter(|(_, f)| !**f).map(|(p, _)| *p));
    (wf + ws, (mf - ms).norm(), nf, ns)
}

/// The contributions the LiDAR supported, or those a camera box supported when none was.
fn sensed(contributions: &[Contribution]) -> Vec<&Contribution> {
    lidar_else(contributions, |c| c.camera)
}

/// The contributions the LiDAR supported, or all of them when none was.
fn measured(contributions: &[Contribution]) -> Vec<&Contribution> {
    lidar_else(contributions, |_| true)
}

/// The contributions the LiDAR supported, or those `fallback` keeps when none was.
fn lidar_else(contributions: &[Contribution], fallback: impl Fn(&Contribution) -> bool) -> Vec<&Contribution> {
    let lidar: Vec<&Contribution> = contributions.iter().filter(|c| c.lidar).collect();
    if lidar.is_empty() { contributions.iter().filter(|c| fallback(c)).collect() } else { lidar }
}

/// The weight of each contribution's information in the fused covariance: one each when
/// independent; for covariance intersection `w_i = (1 / tr P_i) / sum_j (1 / tr P_j)` (the
/// fast, trace-based choice of Niehsen), so the weights sum to one and the covariance stays
/// as wide as the estimates support however many robots share them.
fn weights(covariances: &[Matrix2<f64>], combine: Combine) -> Vec<f64> {
    match combine {
        Combine::Independent => vec![1.0; covariances.len()],
        Combine::CovarianceIntersection => {
            let inv: Vec<f64> = covariances.iter().map(|c| 1.0 / c.trace().max(1e-6)).collect();
            let sum: f64 = inv.iter().sum();
            inv.iter().map(|w| if sum > 0.0 && sum.is_finite() { w / sum } else { 1.0 }).collect()
        }
    }
}

/// The contributions' positions predicted to `stamp_ns`: their information-weighted mean
/// (measured on the site evaluation, it places workers best; covariance intersection's
/// own mean, which leans on the sharpest estimates, was 5 mm worse and switched ids more),
/// and its covariance combined with [`weights`]. `covariances`: the contributions'
/// covariances at `stamp_ns`.
fn fuse_with(
    contributions: &[&Contribution],
    covariances: &[Matrix2<f64>],
    stamp_ns: i64,
    combine: Combine,
) -> (Vector2<f64>, Matrix2<f64>) {
    let mut info = Matrix2::zeros();
    let mut info_x = Vector2::zeros();
    let mut info_ci = Matrix2::zeros();
    for ((c, p), k) in contributions.iter().zip(covariances).zip(weights(covariances, combine)) {
        let w = information(p);
        info += w;
        info_x += w * c.predicted(stamp_ns);
        info_ci += w * k;
    }
    match (info.try_inverse(), info_ci.try_inverse()) {
        (Some(p), Some(p_ci)) => (p * info_x, if combine == Combine::Independent { p } else { p_ci }),
        _ => {
            let n = contributions.len().max(1) as f64;
            (contributions.iter().map(|c| c.predicted(stamp_ns)).sum::<Vector2<f64>>() / n, Matrix2::identity())
        }
    }
}

/// `P^-1`, with a floor on the covariance so a degenerate report cannot dominate.
fn information(p: &Matrix2<f64>) -> Matrix2<f64> {
    let sym = (p + p.transpose()) * 0.5 + Matrix2::identity() * 1e-4;
    sym.try_inverse().unwrap_or_else(|| Matrix2::identity() * 1e4)
}

/// The contributions' covariances predicted to `stamp_ns`: one `age_s` away is as uncertain
/// as its covariance plus `(age_sigma_mps * age_s)^2` per axis (the worker may have
/// changed pace since).
fn covariances_at(contributions: &[&Contribution], stamp_ns: i64, age_sigma_mps: f64) -> Vec<Matrix2<f64>> {
    contributions
        .iter()
        .map(|c| {
            let age_s = (stamp_ns.saturating_sub(c.stamp_ns) as f64 * 1e-9).abs();
            c.covariance + Matrix2::identity() * (age_sigma_mps * age_s).powi(2)
        })
        .collect()
}

/// [`fuse_with`] the contributions' covariances predicted to `stamp_ns`.
fn fuse_positions(contributions: &[&Contribution], stamp_ns: i64, combine: Combine, age_sigma_mps: f64) -> (Vector2<f64>, Matrix2<f64>) {
    fuse_with(contributions, &covariances_at(contributions, stamp_ns, age_sigma_mps), stamp_ns, combine)
}

/// The site track's estimate from its contributions (step 5 of the module's rule).
fn fuse_contributions(e: &mut Entry, combine: Combine, age_sigma_mps: f64, person_min_share: f64) {
    if let Some(s) = e.contributions.iter().filter(|c| c.sensed()).map(|c| c.stamp_ns).max() {
        e.supported_ns = e.supported_ns.max(s);
    }
    let stamp = e.contributions.iter().map(|c| c.stamp_ns).max().unwrap_or(e.track.stamp_ns);
    // Where a sensor places the worker: the newest contribution is sensed (not a sensed
    // one left over from a robot that dropped its track while the others predict him).
    let sensed_now = e.contributions.iter().any(|c| c.sensed() && c.stamp_ns == stamp);
    let used = measured(&e.contributions);
    let covariances = covariances_at(&used, stamp, age_sigma_mps);
    let (position, covariance) = fuse_with(&used, &covariances, stamp, combine);
    let mut info = Matrix2::zeros();
    let mut info_v = Vector2::zeros();
    for ((c, p), k) in used.iter().zip(&covariances).zip(weights(&covariances, combine)) {
        let w = information(p) * k;
        info += w;
        info_v += w * c.velocity;
    }
    let velocity = info.try_inverse().map(|p| p * info_v).unwrap_or(e.track.velocity);
    // Label: a person if at least `person_min_share` of the robots say so (their camera
    // saw one), with the best confidence; else the best of the others' labels.
    let persons = e.contributions.iter().filter(|c| c.label == Label::Person).count();
    let person = persons > 0 && persons as f64 >= person_min_share * e.contributions.len() as f64;
    let best = e.contributions.iter().filter(|c| person || c.label != Label::Person).max_by(|a, b| {
        (a.label == Label::Person, a.confidence).partial_cmp(&(b.label == Label::Person, b.confidence)).unwrap_or(std::cmp::Ordering::Equal)
    });
    // State: that of the most certain contribution used.
    let sharpest = used.iter().min_by(|a, b| a.covariance.trace().partial_cmp(&b.covariance.trace()).unwrap_or(std::cmp::Ordering::Equal));
    let mut robots: Vec<Id> = e.contributions.iter().map(|c| c.robot.clone()).collect();
    robots.sort();
    robots.dedup();
    let t = &mut e.track;
    t.stamp_ns = stamp;
    t.position = position;
    t.velocity = velocity;
    t.covariance = covariance;
    if let Some(b) = best {
        t.label = b.label;
        t.confidence = b.confidence;
    }
    if let Some(s) = sharpest {
        t.state = s.state;
        t.half_width = s.half_width;
    }
    t.robots = robots;
    if sensed_now {
        e.supported_at = Some(position);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    fn obs(robot: &str, track_id: u64, stamp_ns: i64, x: f64, y: f64, var: f64) -> Contribution {
        Contribution {
            robot: id(robot),
            track_id,
            stamp_ns,
            position: Vector2::new(x, y),
            velocity: Vector2::zeros(),
            covariance: Matrix2::identity() * var,
            label: Label::Person,
            confidence: 0.9,
            state: MotionState::Moving,
            half_width: 0.3,
            lidar: true,
            camera: true,
        }
    }

    fn fusion() -> SiteFusion {
        SiteFusion::new(SiteFusionConfig::default(), 1)
    }

    #[test]
    fn a_track_one_robot_alone_sees_where_three_others_see_no_one_is_not_shown() {
        let mut f = fusion();
        // r1 reports a worker at (0, 0); r2..r4 stand 2-3 m from it and report nothing.
        let at = |f: &mut SiteFusion, robot: &str, x: f64, stamp: i64| f.robot_at(&id(robot), stamp, Vector2::new(x, 1.0));
        at(&mut f, "r1", -1.0, 0);
        f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        assert_eq!(f.tracks().len(), 1, "no one against it yet");
        for (k, robot) in ["r2", "r3"].iter().enumerate() {
            at(&mut f, robot, 2.0 + k as f64 * 0.5, 10 * MS);
            f.update(&id(robot), 10 * MS, &[]);
        }
        assert_eq!(f.tracks().len(), 1, "two robots against it: still shown (contradict_robots 3)");
        at(&mut f, "r4", -2.0, 20 * MS);
        f.update(&id("r4"), 20 * MS, &[]);
        assert!(f.tracks().is_empty(), "three robots in range see no one there");
        // Still fed: once r4 sees the worker too, the site track shows again, as one.
        let seen = f.update(&id("r4"), 30 * MS, &[obs("r4", 7, 30 * MS, 0.05, 0.0, 0.02)]);
        let live = f.tracks();
        assert_eq!((live.len(), live[0].id), (1, seen.assignment[0]));
        assert_eq!(live[0].robots.len(), 2);

        // A robot that sees someone nearby (its own site track within contradict_clear_m)
        // does not count against it; nor does one out of range, or one whose frames stopped.
        let mut g = fusion();
        at(&mut g, "r1", -1.0, 0);
        let mine = g.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.0004)]).assignment[0];
        at(&mut g, "r2", 2.0, 10 * MS);
        // r2's track 0.95 m off r1's: 3.8 standard deviations, its own site track.
        let other = g.update(&id("r2"), 10 * MS, &[obs("r2", 4, 10 * MS, 0.95, 0.0, 0.0004)]).assignment[0];
        assert_ne!(other, mine);
        at(&mut g, "r3", 9.0, 10 * MS);
        g.update(&id("r3"), 10 * MS, &[]);
        at(&mut g, "r4", 2.0, -5_000 * MS);
        at(&mut g, "r5", 2.0, 10 * MS);
        g.update(&id("r5"), 10 * MS, &[]);
        // Against it: r5 alone (r2 sees someone, r3 is 9 m off, r4's frame is 5 s old).
        assert!(g.tracks().iter().any(|t| t.id == mine), "{:?}", g.tracks());
        at(&mut g, "r6", 2.5, 10 * MS);
        at(&mut g, "r7", 1.5, 10 * MS);
        g.update(&id("r7"), 10 * MS, &[]);
        assert!(!g.tracks().iter().any(|t| t.id == mine), "r5, r6 and r7 against it: {:?}", g.tracks());
        // Off: shown whatever the others see.
        let mut h = SiteFusion::new(SiteFusionConfig { contradict_robots: 0, ..SiteFusionConfig::default() }, 1);
        h.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        for robot in ["r2", "r3", "r4"] {
            at(&mut h, robot, 1.0, 10 * MS);
            h.update(&id(robot), 10 * MS, &[]);
        }
        assert_eq!(h.tracks().len(), 1);
        // A robot gone offline no longer counts.
        for robot in ["r2", "r3", "r4"] {
            at(&mut f, robot, 1.0, 40 * MS);
        }
        f.update(&id("r1"), 40 * MS, &[obs("r1", 1, 40 * MS, 0.0, 0.0, 0.02)]);
        f.drop_robot(&id("r4"));
        assert_eq!(f.tracks().len(), 1, "{:?}", f.tracks());
    }

    #[test]
    fn a_track_two_robots_see_where_six_others_see_no_one_is_not_shown() {
        // r1 and r2 both report a worker at (0, 0) (the same false thing); r3.. stand
        // 1.5-3 m from it and report nothing. Fed by two, it takes twice contradict_robots.
        let run = |contradict_feeders: u32, against: usize| {
            let mut f = SiteFusion::new(SiteFusionConfig { contradict_feeders, ..Default::default() }, 1);
            for (k, robot) in ["r1", "r2"].iter().enumerate() {
                f.robot_at(&id(robot), 0, Vector2::new(-1.0 - k as f64, 1.0));
                f.update(&id(robot), 0, &[obs(robot, 1, 0, 0.0, 0.0, 0.02)]);
            }
            for k in 0..against {
                let robot = format!("r{}", k + 3);
                f.robot_at(&id(&robot), 10 * MS, Vector2::new(1.5 + 0.2 * k as f64, -1.0));
                f.update(&id(&robot), 10 * MS, &[]);
            }
            f.tracks().len()
        };
        assert_eq!(run(3, 5), 1, "five against two: shown");
        assert_eq!(run(3, 6), 0, "six against two: not shown");
        assert_eq!(run(1, 8), 1, "contradict_feeders 1: a track two robots feed is shown");
        assert_eq!(run(2, 6), 0);
    }

    #[test]
    fn a_track_more_robots_would_see_but_see_their_worker_beside_it_is_not_shown() {
        let at = |f: &mut SiteFusion, robot: &str, x: f64, y: f64, stamp: i64| f.robot_at(&id(robot), stamp, Vector2::new(x, y));
        let run = |config: SiteFusionConfig| {
            let mut f = SiteFusion::new(config, 1);
            // r1's LiDAR split one worker at (0, 0) into two objects 0.35 m apart: two tracks.
            at(&mut f, "r1", 0.0, -1.5, 0);
            let split = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.0004), obs("r1", 2, 0, 0.35, 0.0, 0.0004)]);
            let (one, two) = (split.assignment[0], split.assignment[1]);
            assert_ne!(one, two, "a robot's two tracks are two site tracks");
            let mut shown = vec![f.tracks().len()];
            // Others see the worker once, from the south, the north, the west (from there the
            // second track lies behind the first: that robot cannot tell) and the north again.
            for (k, (robot, x, y)) in [("r2", 0.0, -2.0), ("r3", 0.0, 2.0), ("r4", -2.0, 0.0), ("r5", 0.2, 2.0)].into_iter().enumerate() {
                let stamp = (k as i64 + 1) * 10 * MS;
                at(&mut f, robot, x, y, stamp);
                let seen = f.update(&id(robot), stamp, &[obs(robot, 1, stamp, 0.01, 0.0, 0.0004)]);
                assert_eq!(seen.assignment, vec![one], "{robot} sees him on the first site track");
                shown.push(f.tracks().len());
            }
            assert_eq!(f.contributions(two).len(), 1, "the second track is still fed");
            (shown, f.tracks().iter().map(|t| t.id).collect::<Vec<_>>(), one)
        };
        let (shown, live, one) = run(SiteFusionConfig::default());
        // r2 and r3 against it: not yet (contradict_robots 3); r4 sees it in the first one's
        // shadow and does not count; r5 is the third.
        assert_eq!(shown, vec![2, 2, 2, 2, 1]);
        assert_eq!(live, vec![one]);
        // Off: both shown.
        let (shown, _, _) = run(SiteFusionConfig { contradict_shadow_m: 0.0, ..SiteFusionConfig::default() });
        assert_eq!(shown, vec![2; 5]);
        // A lone robot's track 0.8 m off the worker (beyond merge_m, so never merged, and
        // not contradicted: the others see someone within contradict_clear_m of it) while
        // four robots beside it see the worker once: outvoted too.
        let mut f = SiteFusion::new(SiteFusionConfig::default(), 1);
        let worker = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.0004)]).assignment[0];
        at(&mut f, "r1", 0.0, -2.0, 0);
        at(&mut f, "r9", 0.8, -1.5, 0);
        let off = f.update(&id("r9"), 0, &[obs("r9", 1, 0, 0.8, 0.0, 0.0004)]).assignment[0];
        assert_ne!(off, worker);
        assert_eq!(f.tracks().len(), 2, "one robot against it");
        for (k, (robot, x, y)) in [("r2", 0.0, 2.0), ("r3", 1.5, 1.5), ("r4", 2.0, 0.5)].into_iter().enumerate() {
            let stamp = (k as i64 + 1) * 10 * MS;
            at(&mut f, robot, x, y, stamp);
            f.update(&id(robot), stamp, &[obs(robot, 1, stamp, 0.01, 0.0, 0.0004)]);
        }
        assert_eq!(f.tracks().iter().map(|t| t.id).collect::<Vec<_>>(), vec![worker], "four robots see him once");
        // The shadow itself: behind and on the bearing, not beside or in front.
        let (eye, front) = (Vector2::new(-2.0, 0.0), Vector2::new(0.0, 0.0));
        assert!(in_shadow(eye, front, Vector2::new(0.35, 0.0), 0.3));
        assert!(!in_shadow(eye, front, Vector2::new(0.35, 0.5), 0.3));
        assert!(!in_shadow(eye, front, Vector2::new(-0.35, 0.0), 0.3));
    }

    #[test]
    fn tracks_of_two_workers_bound_crosswise_are_rebound_to_their_own_workers() {
        // Two workers 0.6 m apart. r1 and r2 each track both; then r2's two tracks swap
        // workers (its ids crossed while they passed): each of r2's tracks now lies 0.6 m
        // from what r1 measures on its site track, well within split_m.
        let run = |rebind_m: f64, swap: f64| {
            let mut f = SiteFusion::new(SiteFusionConfig { rebind_m, merge_m: 0.0, ..SiteFusionConfig::default() }, 1);
            let x = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.01)]).assignment[0];
            let y =
                f.update(&id("r1"), 10 * MS, &[obs("r1", 1, 10 * MS, 0.0, 0.0, 0.01), obs("r1", 2, 10 * MS, 0.6, 0.0, 0.01)]).assignment[1];
            let b = f.update(&id("r2"), 20 * MS, &[obs("r2", 5, 20 * MS, 0.0, 0.0, 0.01), obs("r2", 6, 20 * MS, 0.6, 0.0, 0.01)]);
            assert_eq!(b.assignment, vec![x, y], "bound by position");
            let (p5, p6) = (swap, 0.6 - swap);
            let b = f.update(&id("r2"), 30 * MS, &[obs("r2", 5, 30 * MS, p5, 0.0, 0.01), obs("r2", 6, 30 * MS, p6, 0.0, 0.01)]);
            (b.assignment, [x, y], f)
        };
        let (got, [x, y], mut f) = run(0.3, 0.6);
        assert_eq!(got, vec![y, x], "each of r2's tracks goes to the site track of the worker it now follows");
        let live = f.tracks();
        assert_eq!(live.len(), 2);
        for t in &live {
            let want = if t.id == x { 0.0 } else { 0.6 };
            assert!((t.position.x - want).abs() < 1e-6, "site track {} at {} (between the two workers before)", t.id, t.position.x);
        }
        // They stay rebound on r1's next frame, and r1's own bindings do not move.
        let next = f.update(&id("r1"), 40 * MS, &[obs("r1", 1, 40 * MS, 0.0, 0.0, 0.01), obs("r1", 2, 40 * MS, 0.6, 0.0, 0.01)]);
        assert_eq!(next.assignment, vec![x, y]);
        // Off, the crosswise binding stays; a track 0.25 m off its worker (within
        // rebind_m of the other robots) keeps its binding.
        assert_eq!(run(0.0, 0.6).0, vec![x, y]);
        assert_eq!(run(0.3, 0.25).0, vec![x, y]);
    }

    #[test]
    fn two_still_workers_side_by_side_one_held_on_camera_stay_two() {
        // Two workers 0.45 m apart (within merge_m), both robots see both; each robot
        // holds the second one still on its camera box alone (no LiDAR support: the first
        // hides him). Seen is not coasting: they are never merged. Without the camera
        // box the robots only coast him: two robots that keep two tracks there keep the
        // two site tracks apart (apart_robots); with that off they merge.
        let run = |camera: bool, apart_robots: u32| {
            let mut f = SiteFusion::new(SiteFusionConfig { apart_robots, ..Default::default() }, 1);
            let mut merged = Vec::new();
            for k in 0..20 {
                let t = k * 50_000_000;
                for robot in ["r1", "r2"] {
                    let mut held = obs(robot, 2, t, 0.45, 0.0, 0.02);
                    (held.lidar, held.camera) = (k < 2, camera || k < 2);
                    merged.extend(f.update(&id(robot), t, &[obs(robot, 1, t, 0.0, 0.0, 0.02), held]).merged);
                }
            }
            (merged, f.tracks().len())
        };
        assert_eq!(run(true, 2), (vec![], 2));
        assert_eq!(run(true, 0), (vec![], 2));
        // Kept apart, the coasted one is not shown (unsupported) but not merged either.
        assert_eq!(run(false, 2), (vec![], 1));
        let (merged, live) = run(false, 0);
        assert_eq!((merged.len(), live), (1, 1));
    }

    #[test]
    fn a_measured_track_is_not_split_off_by_a_position_another_robot_only_predicts() {
        // Both robots see the worker at the origin; then r2 loses him and coasts its
        // track where it lost him (no sensor support), while r1's LiDAR follows him 3 m
        // away, past split_m. r1's track keeps the site track; compared with r2's
        // prediction too (split_by_sensed off) it is split off under a new id.
        let run = |split_by_sensed: bool| {
            let mut f = SiteFusion::new(SiteFusionConfig { split_by_sensed, ..Default::default() }, 1);
            let mut ids = Vec::new();
            for k in 0..40i64 {
                let t = k * 100_000_000;
                let x = if k < 5 { 0.0 } else { 0.1 * (k - 4) as f64 };
                ids.extend(f.update(&id("r1"), t, &[obs("r1", 1, t, x, 0.0, 0.02)]).assignment);
                let mut lost = obs("r2", 1, t, 0.0, 0.0, 0.02);
                (lost.lidar, lost.camera) = (k < 5, k < 5);
                f.update(&id("r2"), t, &[lost]);
            }
            ids
        };
        assert!(run(true).iter().all(|&s| s == 1));
        assert!(run(false).iter().any(|&s| s != 1));
    }

    #[test]
    fn a_robot_that_loses_one_of_two_workers_side_by_side_now_and_then_keeps_them_two() {
        // Workers A (origin) and B (0.3 m off, within merge_m). r1 tracks both, but its
        // LiDAR and camera support B only one frame in seven once its tracks are 1.5 s
        // old; r2 (and r3, r4) see A only. While r1 saw B within sensed_hold_ms it sees
        // two workers: with r2 alone feeding only A the two site tracks stay apart; with
        // the hold off they are merged. With r2, r3 and r4 seeing one worker there, r1
        // alone does not keep them apart.
        let run = |sensed_hold_ms: u64, others: &[&str]| {
            let mut f = SiteFusion::new(SiteFusionConfig { sensed_hold_ms, ..Default::default() }, 1);
            let mut merged = Vec::new();
            for k in 0..60i64 {
                let t = k * 100_000_000;
                let mut b = obs("r1", 2, t, 0.3, 0.0, 0.02);
                (b.lidar, b.camera) = (k < 15 || k % 7 == 0, k < 15 || k % 7 == 0);
                merged.extend(f.update(&id("r1"), t, &[obs("r1", 1, t, 0.0, 0.0, 0.02), b]).merged);
                for r in others {
                    merged.extend(f.update(&id(r), t, &[obs(r, 1, t, 0.0, 0.0, 0.02)]).merged);
                }
            }
            merged
        };
        assert_eq!(run(300, &["r2"]), vec![]);
        assert_eq!(run(0, &["r2"]).len(), 1);
        assert_eq!(run(300, &["r2", "r3", "r4"]).len(), 1);
    }

    #[test]
    fn a_robot_that_loses_a_worker_behind_the_other_for_most_of_a_second_keeps_them_two() {
        // Workers A (origin) and B (0.3 m off) walk in line from r1, which tracks both and
        // loses B behind A for 0.9 s (frames 15-23: no LiDAR, no camera; its tracker coasts
        // him) before it measures him again; r2 sees A only. With the default hold r1 still
        // sees two workers and the site keeps them two; with 300 ms B's site track is
        // merged into A's and r1's track of B superseded (seen on `crossing` seed 101).
        let run = |sensed_hold_ms: u64| {
            let mut f = SiteFusion::new(SiteFusionConfig { sensed_hold_ms, ..Default::default() }, 1);
            let mut merged = Vec::new();
            for k in 0..40i64 {
                let t = k * 100_000_000;
                let mut b = obs("r1", 2, t, 0.3, 0.0, 0.02);
                (b.lidar, b.camera) = (!(15..24).contains(&k), !(15..24).contains(&k));
                merged.extend(f.update(&id("r1"), t, &[obs("r1", 1, t, 0.0, 0.0, 0.02), b]).merged);
                merged.extend(f.update(&id("r2"), t, &[obs("r2", 1, t, 0.0, 0.0, 0.02)]).merged);
            }
            merged
        };
        assert_eq!(SiteFusionConfig::default().sensed_hold_ms, 1000);
        assert_eq!(run(1000), vec![]);
        assert_eq!(run(300).len(), 1);
    }

    #[test]
    fn two_workers_walking_through_each_other_keep_the_ids_their_robots_keep() {
        // Workers A and B walk through each other along x, 0.1 m apart in y. Both robots
        // track A as 1 and B as 2; for the second their LiDAR sees one object, they
        // measure B and coast A on his way. The site keeps A's and B's ids through it.
        // The sensed hold at 300 ms, shorter than A's second coasted: the ids are kept
        // by apart_robots and the release rules alone.
        let run = |apart_robots: u32, release_seen_anywhere: bool| {
            let config = SiteFusionConfig { apart_robots, release_seen_anywhere, sensed_hold_ms: 300, ..Default::default() };
            let mut f = SiteFusion::new(config, 1);
            let (mut first, mut last) = (Vec::new(), Vec::new());
            for k in 0..61 {
                let t = k * 50 * MS;
                let (a, b) = (-1.0 + k as f64 / 30.0, 1.0 - k as f64 / 30.0);
                for robot in ["r1", "r2"] {
                    let mut coasted = obs(robot, 1, t, a, 0.0, 0.02);
                    (coasted.lidar, coasted.camera) = (!(20..=40).contains(&k), !(20..=40).contains(&k));
                    let out = f.update(&id(robot), t, &[coasted, obs(robot, 2, t, b, 0.1, 0.02)]);
                    if k == 0 {
                        first.push(out.assignment);
                    } else if k == 60 {
                        last.push(out.assignment);
                    }
                }
            }
            (first, last, f.tracks().len())
        };
        let (first, last, live) = run(2, true);
        assert_ne!(first[1][0], first[1][1]);
        assert_eq!(first[1], last[1], "the ids the robots kept");
        assert_eq!(first[0], last[0]);
        assert_eq!(live, 2);
        // Off, they merge while together, and both robots' tracks of A are filed under
        // B's site track. With `release_seen_anywhere` off they stay there (no robot's
        // contribution there sees A to release them): one worker is lost.
        let (first, last, live) = run(0, false);
        assert_ne!(first[1], last[1]);
        assert_eq!(last[1][0], last[1][1]);
        assert_eq!(live, 1);
        // With it, each robot's filed-under track of A is where the other's is: A has a
        // site track again, though not his first id.
        let (_, last, live) = run(0, true);
        assert_ne!(last[1][0], last[1][1]);
        assert_eq!(live, 2);
    }

    #[test]
    fn of_two_robots_that_disagree_after_two_workers_passed_the_one_whose_track_turned_round_is_rebound() {
        // A walks +x along y = 0.3, B walks -x along y = 0, both at 0.6 m/s; they pass at
        // frame 25. r1 keeps A as 1 and B as 2; r2 swaps them as they pass (its track 1
        // goes on with B, velocity turned round). r1's frame comes first: by distance
        // alone r1 is rebound at frame 26 and the site takes r2's swap; by the site
        // tracks' motion before they met, r1 keeps its bindings and r2 is rebound.
        let run = |rebind_motion_margin_mps: f64| {
            let mut f = SiteFusion::new(SiteFusionConfig { rebind_motion_margin_mps, ..Default::default() }, 1);
            let walk = |robot: &str, track: u64, t: i64, x: f64, y: f64, vx: f64| {
                let mut o = obs(robot, track, t, x, y, 0.02);
                o.velocity = Vector2::new(vx, 0.0);
                o
            };
            let (mut first, mut last) = (Vec::new(), Vec::new());
            for k in 0..50i64 {
                let t = k * 100 * MS;
                let (a, b) = (-1.5 + 0.06 * k as f64, 1.5 - 0.06 * k as f64);
                let r1 = [walk("r1", 1, t, a, 0.3, 0.6), walk("r1", 2, t, b, 0.0, -0.6)];
                let r2 = if k < 25 {
                    [walk("r2", 1, t, a, 0.3, 0.6), walk("r2", 2, t, b, 0.0, -0.6)]
                } else {
                    [walk("r2", 1, t, b, 0.0, -0.6), walk("r2", 2, t, a, 0.3, 0.6)]
                };
                let (o1, o2) = (f.update(&id("r1"), t, &r1), f.update(&id("r2"), t, &r2));
                if k == 0 {
                    first = o1.assignment;
                } else if k == 49 {
                    last = vec![o1.assignment, o2.assignment];
                }
            }
            (first, last)
        };
        let (first, last) = run(SiteFusionConfig::default().rebind_motion_margin_mps);
        assert_eq!(last[0], first, "r1 keeps A's and B's site tracks");
        assert_eq!(last[1], vec![first[1], first[0]], "r2's swapped tracks are rebound to them");
        let (first, last) = run(-1.0);
        assert_eq!(last[0], vec![first[1], first[0]], "by distance alone r1 follows r2's swap");
    }

    #[test]
    fn a_robot_track_slid_onto_a_worker_others_only_coast_takes_his_site_track() {
        // A (y = 0.5) and B (y = 0) walk +x side by side at 0.7 m/s; r1 and r2 track A as
        // 1 and B as 2. From frame 10 r1 has lost A (drops 1) and its track 2 has slid
        // from B onto A, while r2's LiDAR misses A from frame 8 for 0.9 s (it coasts 1
        // on his path) and measures B. r1's track 2, bound to B's site track, is rebound to A's, where
        // r2 only predicts him. Without that it stays on B's site track, dragging it onto
        // A, until r2 measures A again (on `crossing` tuning seed 5 r2 coasted longer and
        // the two site tracks were merged).
        let run = |rebind_to_predicted: bool| {
            let mut f = SiteFusion::new(SiteFusionConfig { rebind_to_predicted, ..Default::default() }, 1);
            let walk = |robot: &str, track: u64, t: i64, x: f64, y: f64| {
                let mut o = obs(robot, track, t, x, y, 0.02);
                o.velocity = Vector2::new(0.7, 0.0);
                o
            };
            let (mut first, mut coasting, mut last, mut merged) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for k in 0..40i64 {
                let t = k * 100 * MS;
                let x = 0.07 * k as f64;
                let r1 = if k < 10 { vec![walk("r1", 1, t, x, 0.5), walk("r1", 2, t, x, 0.0)] } else { vec![walk("r1", 2, t, x, 0.5)] };
                let mut a = walk("r2", 1, t, x, 0.5);
                (a.lidar, a.camera) = (!(8..17).contains(&k), !(8..17).contains(&k));
                let (o1, o2) = (f.update(&id("r1"), t, &r1), f.update(&id("r2"), t, &[a, walk("r2", 2, t, x, 0.0)]));
                merged.extend(o1.merged.into_iter().chain(o2.merged));
                match k {
                    0 => first = o2.assignment,
                    15 => coasting = o1.assignment,
                    39 => last = vec![o1.assignment, o2.assignment],
                    _ => {}
                }
            }
            (first, coasting, last, merged, f.tracks().len())
        };
        let (first, coasting, last, merged, live) = run(true);
        assert_eq!(coasting, vec![first[0]], "r1's slid track feeds A's site track while r2 coasts him");
        assert_eq!(last, vec![vec![first[0]], first.clone()]);
        assert_eq!((merged, live), (vec![], 2));
        let (first, coasting, last, _, _) = run(false);
        assert_eq!(coasting, vec![first[1]], "without it, B's");
        assert_eq!(last[0], vec![first[0]], "until r2 measures A again");
    }

    #[test]
    fn a_robot_whose_track_slid_onto_the_other_worker_gives_his_new_track_the_first_ones_id() {
        // Workers A at (0, 0.8) and B at (0, 0) stand; r1 and r2 track A as 1 and B as 2.
        // r1 loses A (drops 1), and its track 2 slides from B onto A; it finds B again as 7
        // while r2's LiDAR misses A (r2 coasts 1). Track 7 must not keep A's site track
        // (the one r1 does not feed), where only r2's coasting track says where A is.
        let run = |rebind_new: bool, release_seen_anywhere: bool| {
            let config = SiteFusionConfig { rebind_new_ms: if rebind_new { 1000 } else { 0 }, release_seen_anywhere, ..Default::default() };
            let mut f = SiteFusion::new(config, 1);
            let (mut first, mut last) = (Vec::new(), Vec::new());
            for k in 0..81i64 {
                let t = k * 50 * MS;
                let slid = (0.025 * (k - 20) as f64).clamp(0.0, 0.8);
                let mut r1 = vec![obs("r1", 2, t, 0.0, slid, 0.02)];
                if k < 20 {
                    r1.push(obs("r1", 1, t, 0.0, 0.8, 0.02));
                }
                if k >= 30 {
                    r1.push(obs("r1", 7, t, 0.0, 0.0, 0.02));
                }
                let mut a = obs("r2", 1, t, 0.0, 0.8, 0.02);
                (a.lidar, a.camera) = (!(28..56).contains(&k), !(28..56).contains(&k));
                let out1 = f.update(&id("r1"), t, &r1);
                let out2 = f.update(&id("r2"), t, &[a, obs("r2", 2, t, 0.0, 0.0, 0.02)]);
                if k == 0 {
                    first = out2.assignment;
                } else if k == 80 {
                    last = out1.assignment.into_iter().chain(out2.assignment).collect();
                }
            }
            (first, last)
        };
        let (first, last) = run(true, true);
        let (a, b) = (first[0], first[1]);
        assert_ne!(a, b);
        // r1's 2 (now on A), r1's 7 (B), r2's 1 (A), r2's 2 (B).
        assert_eq!(last, vec![a, b, a, b]);
        // Off: 7 keeps A's site track, which it drags onto B; there it merges into B's,
        // and both robots' tracks of A are filed under it: with `release_seen_anywhere`
        // off too, A is lost.
        let (_, last) = run(false, false);
        assert_eq!(last, vec![b, b, b, b]);
        // With it, the two robots' tracks of A, filed under B's site track, see him at
        // the same place: he has a site track again (not his first id).
        let (_, last) = run(false, true);
        assert_eq!((last[1], last[3]), (b, b));
        assert!(last[0] == last[2] && last[0] != b, "{last:?}");
    }

    #[test]
    fn a_robot_whose_tracks_stayed_keeps_them_when_another_robots_track_slides_between_workers() {
        // Workers A at (0, 0.6) and B at (0, 0) stand. r1 tracks B as 2 and A as 4; r2
        // tracks B as 1, which slides onto A within 0.15 s after 1.5 s, while r1 coasts its
        // 2 (so r2 finds nothing off). r1, measuring B again, comes first: its 4, though
        // where no other robot measures A, is no young track, and r1 keeps its bindings;
        // r2's 1 is then rebound to A's site track.
        let run = |rebind_new_ms: u64| {
            let mut f = SiteFusion::new(SiteFusionConfig { rebind_new_ms, ..Default::default() }, 1);
            let (mut first, mut last) = (Vec::new(), Vec::new());
            for k in 0..61i64 {
                let t = k * 50 * MS;
                let slid = (0.2 * (k - 30) as f64).clamp(0.0, 0.6);
                let mut b = obs("r1", 2, t, 0.0, 0.0, 0.02);
                (b.lidar, b.camera) = (!(30..36).contains(&k), !(30..36).contains(&k));
                let out1 = f.update(&id("r1"), t, &[b, obs("r1", 4, t, 0.0, 0.6, 0.02)]);
                let out2 = f.update(&id("r2"), t, &[obs("r2", 1, t, 0.0, slid, 0.02)]);
                let both: Vec<u64> = out1.assignment.into_iter().chain(out2.assignment).collect();
                if k == 0 {
                    first = both;
                } else if k == 60 {
                    last = both;
                }
            }
            (first, last)
        };
        let (first, last) = run(1000);
        let (b, a) = (first[0], first[1]);
        assert_ne!(a, b);
        assert_eq!(first[2], b);
        assert_eq!(last, vec![b, a, a]);
        // Every track of r1 counted as young: its 4 takes B's site track from its 2 (r2
        // alone measures B there, on its slid track), and both site ids change workers.
        let (_, last) = run(60_000);
        assert_ne!(last, vec![b, a, a]);
    }

    #[test]
    fn two_robots_stale_copies_of_a_worker_others_see_once_do_not_keep_his_tracks_apart() {
        // r1, r2 (and r5) track a worker at (0, 0) as 1; r3 and r4 track one 1.5 m off as
        // 7. r1 and r2 lose the first (they coast 1) and track the second as 2, who walks
        // to (0.1, 0). Where r5 still sees someone at (0, 0) only in the first site track,
        // three robots see one worker and two see two: with r3 and r4 that makes four
        // against two, and the two site tracks merge. Without r5, two robots keep two
        // tracks against two that see one: kept apart.
        let run = |with_r5: bool| {
            let mut f = fusion();
            let mut merged = Vec::new();
            for k in 0..41i64 {
                let t = k * 50 * MS;
                let x = (1.5 - 0.07 * k as f64).max(0.1);
                let mut robots = vec!["r1", "r2", "r3", "r4"];
                if with_r5 {
                    robots.push("r5");
                }
                for robot in robots {
                    let frame = match robot {
                        "r3" | "r4" => vec![obs(robot, 7, t, x, 0.0, 0.02)],
                        "r5" => vec![obs(robot, 1, t, 0.0, 0.0, 0.02)],
                        _ if k == 0 => vec![obs(robot, 1, t, 0.0, 0.0, 0.02)],
                        _ => {
                            let mut coasted = obs(robot, 1, t, 0.0, 0.0, 0.05);
                            (coasted.lidar, coasted.camera) = (false, false);
                            vec![coasted, obs(robot, 2, t, x, 0.0, 0.02)]
                        }
                    };
                    merged.extend(f.update(&id(robot), t, &frame).merged);
                }
            }
            merged.len()
        };
        assert_eq!(run(true), 1);
        assert_eq!(run(false), 0);
    }

    #[test]
    fn a_superseded_track_measured_away_from_its_replacement_is_a_second_worker() {
        // r1 coasts track 1 while it measures its worker as track 2 beside r2's track 5:
        // 1 is superseded. r1's LiDAR measures track 1 again 0.2 m off (the same body:
        // still filed under), then 1.2 m off, where r2's track 5 of that site track now
        // sees a worker too (r2 followed the other one): 1 feeds again. Alone there (r2
        // still beside track 2) it stays filed under: one robot's track that left its
        // worker is no second worker.
        let run = |release_m: f64, r2_follows: bool| {
            let mut f = SiteFusion::new(SiteFusionConfig { release_m, ..Default::default() }, 1);
            f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
            f.update(&id("r2"), 0, &[obs("r2", 5, 0, 0.1, 0.0, 0.02)]);
            let mut coasting = obs("r1", 1, 100 * MS, 0.3, 0.0, 0.05);
            (coasting.lidar, coasting.camera) = (false, false);
            let b = f.update(&id("r1"), 100 * MS, &[coasting, obs("r1", 2, 100 * MS, 0.05, 0.0, 0.02)]);
            assert_eq!(b.assignment[0], b.assignment[1]);
            let near = f.update(&id("r1"), 200 * MS, &[obs("r1", 1, 200 * MS, 0.25, 0.0, 0.02), obs("r1", 2, 200 * MS, 0.05, 0.0, 0.02)]);
            assert_eq!(near.assignment[0], near.assignment[1], "0.2 m off: the same body");
            let r2_at = if r2_follows { 1.2 } else { 0.1 };
            f.update(&id("r2"), 250 * MS, &[obs("r2", 5, 250 * MS, r2_at, 0.0, 0.02)]);
            let far = f.update(&id("r1"), 300 * MS, &[obs("r1", 1, 300 * MS, 1.2, 0.0, 0.02), obs("r1", 2, 300 * MS, 0.05, 0.0, 0.02)]);
            (far.assignment, f.tracks().len())
        };
        let (assignment, live) = run(0.4, true);
        assert_ne!(assignment[0], assignment[1]);
        assert_eq!(live, 2);
        let (assignment, live) = run(0.4, false);
        assert_eq!(assignment[0], assignment[1], "no other robot sees a worker there");
        assert_eq!(live, 1);
        let (assignment, live) = run(0.0, true);
        assert_eq!(assignment[0], assignment[1], "off: filed under its replacement for good");
        assert_eq!(live, 1);
    }

    #[test]
    fn a_stale_contribution_weighs_less_than_a_fresh_one() {
        // Equal covariances; r1's estimate is 0.8 s older than r2's (both stand still, so
        // prediction moves neither): age_sigma 0.5 m/s adds 0.16 m^2 to r1's.
        let positions = |age_sigma_mps: f64| {
            let mut f = SiteFusion::new(SiteFusionConfig { age_sigma_mps, ..SiteFusionConfig::default() }, 1);
            f.update(&id("r1"), 0, &[obs("r1", 1, 0, 1.0, 0.0, 0.04)]);
            f.update(&id("r2"), 800_000_000, &[obs("r2", 1, 800_000_000, 1.2, 0.0, 0.04)]);
            assert_eq!(f.tracks().len(), 1);
            f.tracks()[0].position.x
        };
        assert!((positions(0.0) - 1.1).abs() < 1e-3, "equal weights without the age term: {}", positions(0.0));
        // Weights 1/0.2 and 1/0.04: x = (5 * 1.0 + 25 * 1.2) / 30 = 1.167.
        assert!((positions(0.5) - 1.167).abs() < 2e-3, "the fresh one outweighs: {}", positions(0.5));
    }

    #[test]
    fn one_worker_seen_by_two_robots_is_one_site_track_at_the_weighted_mean() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 7, 0, 1.0, 0.0, 0.01)]);
        let b = f.update(&id("r2"), 10, &[obs("r2", 3, 10, 1.3, 0.0, 0.04)]);
        assert_eq!(a.assignment, b.assignment, "same site track");
        let t = &f.tracks()[0];
        assert_eq!(f.tracks().len(), 1);
        assert_eq!(t.robots, vec![id("r1"), id("r2")]);
        // The information-weighted mean: weights 100 and 25, x = (100 * 1.0 + 25 * 1.3) /
        // 125 = 1.06 (up to the floor). Its covariance by covariance intersection: weights
        // 0.8 and 0.2 (inverse traces), information 0.8 * 100 + 0.2 * 25 = 85, so 1/85: no
        // tighter than the sharper robot's.
        assert!((t.position.x - 1.06).abs() < 2e-3, "{}", t.position.x);
        assert!(t.covariance[(0, 0)] > 0.0101 && t.covariance[(0, 0)] < 0.04, "{}", t.covariance);
        // Taken as independent: the same mean, a covariance tighter than either.
        let mut f = SiteFusion::new(SiteFusionConfig { combine: Combine::Independent, ..SiteFusionConfig::default() }, 1);
        f.update(&id("r1"), 0, &[obs("r1", 7, 0, 1.0, 0.0, 0.01)]);
        f.update(&id("r2"), 10, &[obs("r2", 3, 10, 1.3, 0.0, 0.04)]);
        let t = &f.tracks()[0];
        assert!((t.position.x - 1.06).abs() < 2e-3, "{}", t.position.x);
        assert!(t.covariance[(0, 0)] < 0.01, "fused covariance is tighter than either");
    }

    #[test]
    fn the_gate_weighs_the_difference_by_both_covariances() {
        let f = fusion();
        let tight = Matrix2::identity() * 0.0004;
        // 0.5 m apart with tight estimates: 0.5 / sqrt(0.0004 + 0.0625) = 2 sigma: in.
        assert!(f.gate(Vector2::new(0.5, 0.0), &tight, f.config.gate_m).is_some());
        // 0.9 m: 3.6 sigma: out, though within gate_m.
        assert!(f.gate(Vector2::new(0.9, 0.0), &tight, f.config.gate_m).is_none());
        // Uncertain estimates (a coasting track): 0.9 m is within 3 sigma.
        assert!(f.gate(Vector2::new(0.9, 0.0), &(Matrix2::identity() * 0.1), f.config.gate_m).is_some());
        // Never beyond gate_m.
        assert!(f.gate(Vector2::new(1.1, 0.0), &(Matrix2::identity() * 10.0), f.config.gate_m).is_none());
        assert!(f.gate(Vector2::new(f64::NAN, 0.0), &tight, f.config.gate_m).is_none());
    }

    #[test]
    fn two_workers_far_apart_stay_two_and_ids_are_stable() {
        let mut f = fusion();
        let first = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02), obs("r1", 2, 0, 5.0, 0.0, 0.02)]);
        let second = f.update(&id("r2"), 5, &[obs("r2", 9, 5, 5.1, 0.1, 0.02), obs("r2", 8, 5, 0.1, -0.1, 0.02)]);
        assert_eq!(second.assignment, vec![first.assignment[1], first.assignment[0]]);
        let again = f.update(&id("r1"), 100, &[obs("r1", 1, 100, 0.05, 0.0, 0.02), obs("r1", 2, 100, 5.0, 0.05, 0.02)]);
        assert_eq!(again.assignment, first.assignment);
        assert_eq!(f.tracks().len(), 2);
    }

    #[test]
    fn a_robot_never_merges_two_of_its_own_tracks() {
        let mut f = fusion();
        let out = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02), obs("r1", 2, 0, 0.3, 0.0, 0.02)]);
        assert_ne!(out.assignment[0], out.assignment[1]);
    }

    #[test]
    fn a_drifting_binding_splits_and_silent_robots_age_out() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r2"), 0, &[obs("r2", 1, 0, 0.2, 0.0, 0.02)]);
        // r2's track walks off 3 m: no longer the same object.
        let b = f.update(&id("r2"), 50_000_000, &[obs("r2", 1, 50_000_000, 3.2, 0.0, 0.02)]);
        assert_ne!(b.assignment[0], a.assignment[0]);
        // r1 falls silent for longer than max_age: its track is no longer live, and ends
        // once it has coasted for coast_ms.
        f.update(&id("r2"), 2_000_000_000, &[obs("r2", 1, 2_000_000_000, 3.2, 0.0, 0.02)]);
        assert_eq!(f.tracks().len(), 1);
        assert!(f.is_stale(0));
        let c = f.update(&id("r2"), 6_000_000_000, &[obs("r2", 1, 6_000_000_000, 3.2, 0.0, 0.02)]);
        assert!(c.ended.contains(&a.assignment[0]), "{c:?}");
    }

    #[test]
    fn a_dropped_track_coasts_and_its_worker_taken_up_again_keeps_the_id() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        // r1 loses the worker: the site track is no longer live, but it has not ended.
        let b = f.update(&id("r1"), 100_000_000, &[]);
        assert!(b.ended.is_empty() && f.tracks().is_empty(), "{b:?}");
        // r1 finds him again under a new track id, 0.3 s later: the same site track.
        let c = f.update(&id("r1"), 300_000_000, &[obs("r1", 5, 300_000_000, 0.2, 0.0, 0.02)]);
        assert_eq!(c.assignment, a.assignment);
        // Lost for longer than coast_ms: it ends; without reacquire_ended a worker found
        // there is a new site track (reacquire_ended: a_worker_found_after_his_site_...).
        let mut f = SiteFusion::new(SiteFusionConfig { reacquire_ended: false, ..SiteFusionConfig::default() }, 1);
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r1"), 400_000_000, &[]);
        let d = f.update(&id("r1"), 5_500_000_000, &[]);
        assert_eq!(d.ended, a.assignment);
        let e = f.update(&id("r1"), 5_600_000_000, &[obs("r1", 6, 5_600_000_000, 0.2, 0.0, 0.02)]);
        assert!(e.assignment[0] > a.assignment[0]);
    }

    #[test]
    fn a_site_track_revived_on_position_yields_to_the_live_one_it_turns_out_to_be() {
        const S: i64 = 1_000_000_000;
        // r1's worker at the origin is lost: site track `gone` ends. r2 tracks a worker at
        // x = 3.5 from 6 s (`live`, out of its reach). At 7 s r3 starts a track `start` m
        // along x.
        let run = |start: f64| {
            let mut f = fusion();
            let gone = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]).assignment[0];
            f.update(&id("r1"), S / 10, &[]);
            let mut live = 0;
            let mut first = 0;
            let mut last = Vec::new();
            for k in 0..30 {
                let t = 6 * S + k * S / 10;
                live = f.update(&id("r2"), t, &[obs("r2", 7, t, 3.5, 0.0, 0.02)]).assignment[0];
                if k >= 10 {
                    // r3's track walks onto r2's worker within 0.5 s and stays there.
                    let x = (start + (3.5 - start) * (k - 10) as f64 / 5.0).min(3.5);
                    let out = f.update(&id("r3"), t, &[obs("r3", 9, t, x, 0.0, 0.02)]);
                    if k == 10 {
                        first = out.assignment[0];
                    }
                    last = out.assignment;
                }
            }
            (gone, live, first, last[0], f.tracks().len())
        };
        // 2 m from where r1's worker was lost, 1.5 m from r2's: his site track is revived...
        let (gone, live, first, last, n) = run(2.0);
        assert_eq!(first, gone, "revived");
        // ... and when it turns out to be r2's worker, it merges into r2's track, live
        // before it was revived, though its id is the lower.
        assert!(gone < live);
        assert_eq!((last, n), (live, 1));
    }

    #[test]
    fn a_worker_found_after_his_site_track_ended_gets_its_id_back_within_a_walking_reach() {
        const S: i64 = 1_000_000_000;
        // r1 tracks a worker at the origin, then loses him; his site track coasts for
        // coast_ms (5 s) and ends. r2 finds someone `at` metres off, `after` s after r1's
        // last frame, labelled `label`.
        let run = |cfg: SiteFusionConfig, at: f64, after: i64, label: Label| {
            let mut f = SiteFusion::new(cfg, 1);
            let first = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]).assignment[0];
            f.update(&id("r1"), S / 10, &[]);
            let ended = f.update(&id("r1"), 6 * S, &[]).ended;
            assert_eq!(ended, vec![first]);
            let t = after * S;
            let found = Contribution { label, ..obs("r2", 4, t, at, 0.0, 0.02) };
            let out = f.update(&id("r2"), t, &[found]);
            assert_eq!(f.tracks().len(), 1);
            (first, out.assignment[0])
        };
        let cfg = SiteFusionConfig::default;
        assert!(cfg().reacquire_ended);
        // 2 m off 8 s on: within 1 m + 0.5 m/s x 8 s, at most 3 m. His id lives again.
        let (first, again) = run(cfg(), 2.0, 8, Label::Person);
        assert_eq!(again, first);
        // 3.5 m off: beyond coast_reach_max_m, someone else.
        let (first, again) = run(cfg(), 3.5, 8, Label::Person);
        assert!(again > first);
        // The reach grows from his last estimate at coast_speed_mps: at 0.1 m/s, 1.8 m.
        let slow = || SiteFusionConfig { coast_speed_mps: 0.1, ..cfg() };
        let (first, again) = run(slow(), 2.0, 8, Label::Person);
        assert!(again > first);
        let (first, again) = run(slow(), 1.7, 8, Label::Person);
        assert_eq!(again, first);
        // An unlabelled track (a machine passing where he was) takes no person's id.
        let (first, again) = run(cfg(), 0.5, 8, Label::Unknown);
        assert!(again > first);
        // Remembered for resume_ms (30 s) only.
        let (first, again) = run(cfg(), 0.5, 31, Label::Person);
        assert!(again > first);
        // Off: a new id.
        let (first, again) = run(SiteFusionConfig { reacquire_ended: false, ..cfg() }, 0.5, 8, Label::Person);
        assert!(again > first);
    }

    #[test]
    fn a_worker_who_walked_on_unseen_into_another_robots_view_keeps_his_id() {
        const S: i64 = 1_000_000_000;
        // r1 tracks a standing worker, then loses him; 2.5 s later r2 finds him 2 m off
        // (he walked on unseen).
        let run = |coast_speed_mps: f64| {
            let mut f = SiteFusion::new(SiteFusionConfig { coast_speed_mps, ..SiteFusionConfig::default() }, 1);
            let first = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]).assignment[0];
            f.update(&id("r1"), S / 10, &[]);
            let t = 5 * S / 2;
            f.update(&id("r1"), t, &[]);
            (first, f.update(&id("r2"), t, &[obs("r2", 4, t, 2.0, 0.0, 0.02)]).assignment[0])
        };
        // The gate widened to 1 m + 1 m/s x 2.4 s, at most coast_reach_max_m (3 m): his id.
        let (first, r2) = run(1.0);
        assert_eq!(r2, first);
        // Off: gate_m (1 m) of where he was lost, a new site track.
        let (first, r2) = run(0.0);
        assert_ne!(r2, first);
        // Not between a person and a track no robot calls a person (a machine driving past),
        // either way round.
        let unlabelled =
            |robot: &str, track: u64, t: i64, x: f64| Contribution { label: Label::Unknown, ..obs(robot, track, t, x, 0.0, 0.02) };
        for (lost_person, found_person) in [(false, false), (true, false), (false, true)] {
            let of = |person: bool, robot: &str, track: u64, t: i64, x: f64| {
                if person { obs(robot, track, t, x, 0.0, 0.02) } else { unlabelled(robot, track, t, x) }
            };
            let mut f = SiteFusion::new(SiteFusionConfig { coast_speed_mps: 1.0, ..SiteFusionConfig::default() }, 1);
            let first = f.update(&id("r1"), 0, &[of(lost_person, "r1", 1, 0, 0.0)]).assignment[0];
            f.update(&id("r1"), S / 10, &[]);
            f.update(&id("r1"), 5 * S / 2, &[]);
            let found = f.update(&id("r2"), 5 * S / 2, &[of(found_person, "r2", 4, 5 * S / 2, 2.0)]).assignment[0];
            assert_ne!(found, first, "{lost_person} {found_person}");
        }
    }

    #[test]
    fn a_worker_lost_while_walking_who_stopped_on_the_way_keeps_his_id() {
        const S: i64 = 1_000_000_000;
        let run = |match_on_path: bool| {
            let mut f = SiteFusion::new(SiteFusionConfig { match_on_path, ..SiteFusionConfig::default() }, 1);
            let walk = |t: i64, x: f64, sensed: bool| {
                let mut o = obs("r1", 1, t, x, 0.0, 0.02);
                o.velocity = Vector2::new(1.0, 0.0);
                (o.lidar, o.camera) = (sensed, sensed);
                o
            };
            // r1 measures a worker walking along x at 1 m/s for 1 s, then loses him and
            // predicts him on for 1.5 s (to x = 2.5).
            let first = f.update(&id("r1"), 0, &[walk(0, 0.0, true)]).assignment[0];
            for k in 1..=25 {
                let t = k * S / 10;
                f.update(&id("r1"), t, &[walk(t, 0.1 * k as f64, k <= 10)]);
            }
            // He stopped at x = 1.2, 1.4 m behind the prediction, where r2 measures him.
            let t = 26 * S / 10;
            f.update(&id("r1"), t, &[walk(t, 2.6, false)]);
            let r2 = f.update(&id("r2"), t, &[obs("r2", 7, t, 1.2, 0.05, 0.02)]).assignment[0];
            (first, r2)
        };
        let (first, r2) = run(true);
        assert_eq!(r2, first, "matched where r1 last measured him, on the way to its prediction");
        let (first, r2) = run(false);
        assert_ne!(r2, first, "at the prediction alone he is 1.4 m off, past gate_m: a new site track");
    }

    #[test]
    fn a_robot_track_back_under_its_id_gets_its_site_track_back_even_after_that_ended() {
        const S: i64 = 1_000_000_000;
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 3, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r1"), S / 10, &[]);
        // Coasted for coast_ms (5 s): ended.
        assert_eq!(f.update(&id("r1"), 6 * S, &[]).ended, a.assignment);
        // 12 s on, r1 re-acquires the worker under track 3, 2 m away (outside the gate):
        // the site track comes back, with its first sighting.
        let b = f.update(&id("r1"), 12 * S, &[obs("r1", 3, 12 * S, 2.0, 0.0, 0.02)]);
        assert_eq!(b.assignment, a.assignment);
        let live = f.tracks();
        assert_eq!((live.len(), live[0].first_seen_ns, live[0].position.x), (1, 0, 2.0));
        // A track id back after resume_ms (30 s) is matched like a new one.
        f.update(&id("r1"), 13 * S, &[]);
        assert_eq!(f.update(&id("r1"), 19 * S, &[]).ended, a.assignment);
        let c = f.update(&id("r1"), 44 * S, &[obs("r1", 3, 44 * S, 2.0, 0.0, 0.02)]);
        assert!(c.assignment[0] > a.assignment[0], "{c:?}");
        // Off (resume_ms 0): a new site track at once.
        let mut g = SiteFusion::new(SiteFusionConfig { resume_ms: 0, ..SiteFusionConfig::default() }, 1);
        let a = g.update(&id("r1"), 0, &[obs("r1", 3, 0, 0.0, 0.0, 0.02)]);
        g.update(&id("r1"), S / 10, &[]);
        g.update(&id("r1"), 6 * S, &[]);
        assert!(g.update(&id("r1"), 12 * S, &[obs("r1", 3, 12 * S, 2.0, 0.0, 0.02)]).assignment[0] > a.assignment[0]);
    }

    #[test]
    fn a_persons_id_the_robot_gave_to_a_machine_for_a_while_brings_him_his_site_track_back() {
        // A worker at the origin, a machine 3 m off. r1 tracks the worker as person track
        // 3 and loses him at frame 10; r2 sees him until frame 25 (his site track then
        // coasts and ends) and sees the machine from frame 20 as unlabelled track 5. From
        // frame 20 r1's reacquire hands id 3 to a new unlabelled track on the machine (too
        // far from what r2 sees of the worker to resume his site track: the machine's site
        // track), lost at frame 30. At frame 90 r1 finds the worker again under id 3, 1.5 m
        // from the machine: by default he gets his own site track back; with both rules
        // off, the machine's record took the id's place and he is put on the machine's
        // site track. Either rule alone is enough: `resume_unlabelled_as_person` off, the
        // machine's (unlabelled) record resumes nothing for a person, and he is matched
        // like a new track, which `reacquire_ended` gives his own site track back.
        let run = |resume_keeps_person: bool, resume_unlabelled_as_person: bool| {
            let cfg = SiteFusionConfig { resume_keeps_person, resume_unlabelled_as_person, ..SiteFusionConfig::default() };
            let mut f = SiteFusion::new(cfg, 1);
            let unlabelled =
                |robot: &str, track: u64, t: i64| Contribution { label: Label::Unknown, ..obs(robot, track, t, 3.0, 0.0, 0.02) };
            let (mut first, mut machine, mut back) = (0, 0, 0);
            for k in 0..91i64 {
                let t = k * 100_000_000;
                let mut theirs = Vec::new();
                if k < 25 {
                    theirs.push(obs("r2", 2, t, 0.0, 0.0, 0.02));
                }
                if k >= 20 {
                    theirs.push(unlabelled("r2", 5, t));
                }
                f.update(&id("r2"), t, &theirs);
                let mine = match k {
                    0..10 => vec![obs("r1", 3, t, 0.0, 0.0, 0.02)],
                    20..30 => vec![unlabelled("r1", 3, t)],
                    90 => vec![obs("r1", 3, t, 1.5, 0.0, 0.02)],
                    _ => vec![],
                };
                let out = f.update(&id("r1"), t, &mine);
                match k {
                    0 => first = out.assignment[0],
                    20 => machine = out.assignment[0],
                    90 => back = out.assignment[0],
                    _ => {}
                }
            }
            (first, machine, back)
        };
        let (first, machine, back) = run(true, false);
        assert_ne!(machine, first);
        assert_eq!(back, first);
        let (first, _, back) = run(true, true);
        assert_eq!(back, first);
        let (first, _, back) = run(false, false);
        assert_eq!(back, first);
        let (first, machine, back) = run(false, true);
        assert_ne!(machine, first);
        assert_eq!(back, machine, "{first} {machine} {back}");
    }

    #[test]
    fn a_track_that_left_unlabelled_and_came_back_a_person_does_not_resume_its_site_track() {
        const S: i64 = 1_000_000_000;
        // r1's track 4 is a machine (unlabelled) at the origin, lost at 1 s. At 3 s its id
        // comes back on a person 1.5 m off (the agent handed it to a worker found there),
        // outside the gate of the machine's coasting site track.
        let run = |resume_unlabelled_as_person: bool| {
            let mut f = SiteFusion::new(SiteFusionConfig { resume_unlabelled_as_person, ..SiteFusionConfig::default() }, 1);
            let machine = Contribution { label: Label::Unknown, ..obs("r1", 4, 0, 0.0, 0.0, 0.02) };
            let first = f.update(&id("r1"), 0, std::slice::from_ref(&machine)).assignment[0];
            f.update(&id("r1"), S, &[Contribution { stamp_ns: S, ..machine }]);
            f.update(&id("r1"), S + S / 10, &[]);
            let back = f.update(&id("r1"), 3 * S, &[obs("r1", 4, 3 * S, 1.5, 0.0, 0.02)]).assignment[0];
            (first, back)
        };
        let (machine, worker) = run(false);
        assert_ne!(worker, machine, "a site track of his own");
        let (machine, worker) = run(true);
        assert_eq!(worker, machine, "resumed like any other");
    }

    #[test]
    fn a_resumed_site_track_takes_over_at_once_what_another_robot_made_of_its_worker() {
        const S: i64 = 1_000_000_000;
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 3, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r1"), S / 10, &[]);
        // While r1 has lost him, r2 finds the worker 5 m on: a site track of its own (the
        // first one ended).
        let b = f.update(&id("r2"), 8 * S, &[obs("r2", 1, 8 * S, 5.0, 0.0, 0.02)]);
        assert_ne!(b.assignment, a.assignment);
        f.update(&id("r2"), 10 * S, &[obs("r2", 1, 10 * S, 5.0, 0.0, 0.02)]);
        // r1 finds him again under his old track id: one site track, the older id.
        let c = f.update(&id("r1"), 10 * S, &[obs("r1", 3, 10 * S, 5.1, 0.0, 0.02)]);
        assert_eq!(c.merged, vec![(b.assignment[0], a.assignment[0])]);
        assert_eq!(c.assignment, a.assignment);
        let live = f.tracks();
        assert_eq!(live.len(), 1);
        assert_eq!(live[0].robots, vec![id("r1"), id("r2")]);
        assert_eq!(f.update(&id("r2"), 10 * S + 1, &[obs("r2", 1, 10 * S + 1, 5.0, 0.0, 0.02)]).assignment, a.assignment);
    }

    #[test]
    fn a_site_track_its_robots_only_predict_is_not_shown_until_a_sensor_supports_it_again() {
        let predicted = |t: i64, x: f64| Contribution { lidar: false, camera: false, ..obs("r1", 1, t, x, 0.0, 0.02) };
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        // The robot lost the worker and predicts him: shown for unsupported_ms (250 ms)...
        f.update(&id("r1"), 200 * MS, &[predicted(200 * MS, 0.2)]);
        assert_eq!(f.tracks().len(), 1);
        // ...then hidden, though still fed (and stored: `updated`).
        let b = f.update(&id("r1"), 300 * MS, &[predicted(300 * MS, 0.3)]);
        assert!(f.tracks().is_empty() && b.updated.len() == 1 && b.ended.is_empty(), "{b:?}");
        // Its LiDAR finds him again: shown, under the same id.
        let c = f.update(&id("r1"), 400 * MS, &[obs("r1", 1, 400 * MS, 0.4, 0.0, 0.02)]);
        assert_eq!((c.assignment, f.tracks().len()), (a.assignment, 1));
        // Off (0): shown while fed.
        let mut g = SiteFusion::new(SiteFusionConfig { unsupported_ms: 0, ..SiteFusionConfig::default() }, 1);
        g.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        g.update(&id("r1"), 900 * MS, &[predicted(900 * MS, 0.3)]);
        assert_eq!(g.tracks().len(), 1);
    }

    #[test]
    fn a_robot_going_offline_ends_what_it_alone_fed_at_once() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        assert_eq!(f.drop_robot(&id("r1")), a.assignment);
        assert!(f.tracks().is_empty());
    }

    /// Robot `k` of six, 5 m from the origin, as along a corridor: r0-r2 at one end
    /// (within 15 degrees of east), r3-r5 at the other.
    fn around(k: usize) -> Vector2<f64> {
        let a = [-15.0f64, 0.0, 15.0, 165.0, 180.0, 195.0][k % 6].to_radians();
        Vector2::new(5.0 * a.cos(), 5.0 * a.sin())
    }

    /// Robot `k`'s track of a worker whose body centre is at `(x, y)`: its LiDAR sees the
    /// near side, 0.12 m short of the centre towards the robot.
    fn seen_from(k: usize, track_id: u64, stamp_ns: i64, x: f64, y: f64) -> Contribution {
        let centre = Vector2::new(x, y);
        let p = centre + (around(k) - centre).normalize() * 0.12;
        obs(&format!("r{k}"), track_id, stamp_ns, p.x, p.y, 0.02)
    }

    #[test]
    fn two_workers_side_by_side_whose_robots_tracks_were_bound_crosswise_are_regrouped() {
        let run = |config: SiteFusionConfig| {
            let mut f = SiteFusion::new(config, 1);
            let (a, b) = ((0.0, 0.0), (0.3, 0.0));
            for k in 0..60 {
                let t = k * 100_000_000;
                for r in 0..6 {
                    f.robot_at(&id(&format!("r{r}")), t, around(r));
                    // Each robot first saw one of the two as one object (r0-r2 worker a,
                    // r3-r5 worker b), all bound to one site track; then r0, r1 and r3
                    // see the other too, bound to a second one.
                    let (first, second) = if r < 3 { (a, b) } else { (b, a) };
                    let mut frame = vec![seen_from(r, 1, t, first.0, first.1)];
                    if k >= 5 && [0, 1, 3].contains(&r) {
                        frame.push(seen_from(r, 2, t, second.0, second.1));
                    }
                    f.update(&id(&format!("r{r}")), t, &frame);
                }
            }
            f.tracks()
        };
        let on = run(SiteFusionConfig::default());
        assert_eq!(on.len(), 2);
        // Each site track on its worker: the older (id 1) keeps worker a, whose robots'
        // tracks fed it most.
        assert_eq!(on[0].id, 1);
        assert!((on[0].position - Vector2::new(0.0, 0.0)).norm() < 0.08, "{:?}", on[0].position);
        assert!((on[1].position - Vector2::new(0.3, 0.0)).norm() < 0.08, "{:?}", on[1].position);
        // Without the regrouping each robot's own rebinding finds nothing 0.3 m off:
        // the older site track stays between the two workers.
        let off = run(SiteFusionConfig { regroup_m: 0.0, ..SiteFusionConfig::default() });
        assert!(off.iter().any(|t| (t.position - Vector2::new(0.15, 0.0)).norm() < 0.06), "{off:?}");
    }

    #[test]
    fn one_workers_tracks_from_robots_on_either_side_of_him_are_merged_not_kept_two() {
        let run = |config: SiteFusionConfig| {
            let mut f = SiteFusion::new(config, 1);
            for k in 0..20 {
                let t = k * 100_000_000;
                for r in 0..6 {
                    f.robot_at(&id(&format!("r{r}")), t, around(r));
                    // r3-r5 first place him 1.5 m off (a bad first estimate): a site track
                    // of their own; then every robot sees him, each on its side of him.
                    let frame = if k < 2 && r >= 3 { seen_from(r, 1, t, 0.0, 1.5) } else { seen_from(r, 1, t, 0.0, 0.0) };
                    f.update(&id(&format!("r{r}")), t, &[frame]);
                }
            }
            f.tracks()
        };
        // Two tight groups 0.12-0.24 m apart, one per side of him; corrected for the side
        // each robot sees, they are one.
        assert_eq!(run(SiteFusionConfig::default()).len(), 1);
        let uncorrected = run(SiteFusionConfig { regroup_view_bias_m: 0.0, regroup_sep_m: 0.1, ..SiteFusionConfig::default() });
        assert_eq!(uncorrected.len(), 2, "{uncorrected:?}");
    }

    #[test]
    fn two_site_tracks_of_disjoint_robots_that_coincide_are_merged_into_the_older() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        // r2 first sees the worker far off (a bad first estimate): a site track of its own.
        let b = f.update(&id("r2"), 0, &[obs("r2", 1, 0, 3.0, 0.0, 0.02)]);
        assert_ne!(a.assignment, b.assignment);
        let (older, younger) = (a.assignment[0], b.assignment[0]);
        // Then its track settles 0.3 m from r1's and stays there.
        let mut merged = Vec::new();
        for k in 1..=20 {
            let t = k * 50_000_000;
            let by_r1 = f.update(&id("r1"), t, &[obs("r1", 1, t, 0.0, 0.0, 0.02)]);
            let by_r2 = f.update(&id("r2"), t, &[obs("r2", 1, t, 0.3, 0.0, 0.02)]);
            assert_eq!(by_r2.assignment, if by_r1.merged.is_empty() && by_r2.merged.is_empty() { vec![younger] } else { vec![older] });
            for out in [by_r1, by_r2] {
                if !out.merged.is_empty() {
                    assert!(out.ended.contains(&younger));
                    merged = out.merged;
                }
            }
            if !merged.is_empty() {
                break;
            }
        }
        assert_eq!(merged, vec![(younger, older)]);
        let live = f.tracks();
        assert_eq!(live.len(), 1);
        assert_eq!(live[0].robots, vec![id("r1"), id("r2")]);
        // Two workers side by side that one robot sees are never merged.
        let mut g = fusion();
        for k in 0..20 {
            let t = k * 50_000_000;
            let out = g.update(&id("r1"), t, &[obs("r1", 1, t, 0.0, 0.0, 0.02), obs("r1", 2, t, 0.4, 0.0, 0.02)]);
            assert!(out.merged.is_empty());
        }
        assert_eq!(g.tracks().len(), 2);
    }

    /// r1, r2 and r3 see a worker at the origin; r3's track 1 drifts off him to x = 1 (onto
    /// a wall) and stays bound, and r3 finds him again as track 2. Returns the merges and
    /// the live tracks after 1.5 s.
    fn drifted_binding(config: SiteFusionConfig) -> (Vec<(u64, u64)>, Vec<SiteTrack>, u64) {
        let mut f = SiteFusion::new(config, 1);
        let mut first = 0;
        let mut merged = Vec::new();
        for k in 0..30 {
            let t = k * 50_000_000;
            let a = f.update(&id("r1"), t, &[obs("r1", 1, t, 0.0, 0.0, 0.02)]);
            f.update(&id("r2"), t, &[obs("r2", 1, t, 0.05, 0.0, 0.02)]);
            let drift = obs("r3", 1, t, (0.1 + 0.15 * k as f64).min(1.0), 0.0, 0.02);
            let mine = if k > 6 { vec![drift, obs("r3", 2, t, 0.1, 0.0, 0.02)] } else { vec![drift] };
            let out = f.update(&id("r3"), t, &mine);
            if k == 0 {
                first = a.assignment[0];
            }
            merged.extend(out.merged);
            merged.extend(a.merged);
        }
        (merged, f.tracks(), first)
    }

    #[test]
    fn a_robot_whose_old_track_drifted_off_the_worker_does_not_keep_two_site_tracks_of_him() {
        // r3's new track takes the drifting one's binding (rebind_new): nothing to merge.
        let (merged, live, first) = drifted_binding(SiteFusionConfig::default());
        assert!(merged.is_empty(), "{merged:?}");
        let near: Vec<_> = live.iter().filter(|t| t.position.norm() < 0.5).collect();
        assert_eq!(near.len(), 1, "{live:?}");
        assert_eq!(near[0].id, first);
        // Without that, the new track starts a second site track of him, merged into the
        // first once the drifting one is an outlier there.
        let (merged, live, first) = drifted_binding(SiteFusionConfig { rebind_new_ms: 0, ..SiteFusionConfig::default() });
        assert_eq!(merged.len(), 1, "{merged:?}");
        assert_eq!(merged[0].1, first, "the older id survives");
        let near: Vec<_> = live.iter().filter(|t| t.position.norm() < 0.5).collect();
        assert_eq!(near.len(), 1, "{live:?}");
        assert_eq!(near[0].id, first);
        // Every contribution counted (the rule before): r3 measures both, they stay two
        // (without rebinding, which moves r1's and r2's tracks off the drifting mean).
        let (merged, live, _) = drifted_binding(SiteFusionConfig { merge_outlier_m: 0.0, rebind_m: 0.0, ..SiteFusionConfig::default() });
        assert!(merged.is_empty(), "{merged:?}");
        assert_eq!(live.iter().filter(|t| t.position.norm() < 0.5).count(), 2, "{live:?}");
    }

    #[test]
    fn a_robot_finding_a_worker_again_under_a_new_id_while_coasting_the_old_feeds_one_site_track() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r2"), 0, &[obs("r2", 5, 0, 0.1, 0.0, 0.02)]);
        // r1 coasts track 1 (no LiDAR support) and measures the worker as track 2.
        let mut coasting = obs("r1", 1, 100_000_000, 0.5, 0.0, 0.05);
        (coasting.lidar, coasting.camera) = (false, false);
        let b = f.update(&id("r1"), 100_000_000, &[coasting.clone(), obs("r1", 2, 100_000_000, 0.05, 0.0, 0.02)]);
        assert_eq!(b.assignment, vec![a.assignment[0], a.assignment[0]], "both filed under the one site track");
        let live = f.tracks();
        assert_eq!(live.len(), 1);
        assert_eq!(live[0].robots, vec![id("r1"), id("r2")]);
        // The superseded track feeds nothing: the estimate is the measured tracks'.
        assert!(live[0].position.x < 0.1, "{:?}", live[0].position);
        coasting.stamp_ns = 200_000_000;
        let c = f.update(&id("r1"), 200_000_000, &[coasting, obs("r1", 2, 200_000_000, 0.05, 0.0, 0.02)]);
        assert_eq!(c.assignment, b.assignment);
        assert_eq!(f.contributions(a.assignment[0]).iter().filter(|c| c.robot == id("r1")).count(), 1);
        // Two measured tracks of one robot are two workers, as before.
        let d = f.update(&id("r1"), 300_000_000, &[obs("r1", 2, 300_000_000, 0.05, 0.0, 0.02), obs("r1", 3, 300_000_000, 0.4, 0.0, 0.02)]);
        assert_ne!(d.assignment[0], d.assignment[1]);
        // After a new run of r1 its track ids start over: a new track 1 is not superseded.
        let mut g = fusion();
        g.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        let mut coasting = obs("r1", 1, 100_000_000, 0.3, 0.0, 0.05);
        (coasting.lidar, coasting.camera) = (false, false);
        g.update(&id("r1"), 100_000_000, &[coasting, obs("r1", 2, 100_000_000, 0.0, 0.0, 0.02)]);
        g.new_run(&id("r1"));
        g.update(&id("r1"), 200_000_000, &[obs("r1", 1, 200_000_000, 9.0, 0.0, 0.02)]);
        assert!(g.tracks().iter().any(|t| (t.position.x - 9.0).abs() < 1e-6), "the new run's track 1 feeds a site track");
    }

    #[test]
    fn a_measured_position_beats_one_held_on_camera_evidence() {
        let mut f = fusion();
        let mut held = obs("r1", 1, 0, 1.0, 0.0, 0.001);
        held.lidar = false;
        held.state = MotionState::Stationary;
        f.update(&id("r1"), 0, &[held]);
        let mut walking = obs("r2", 1, 0, 1.6, 0.0, 0.05);
        walking.velocity = Vector2::new(0.8, 0.0);
        f.update(&id("r2"), 0, &[walking]);
        let t = &f.tracks()[0];
        assert_eq!(t.robots.len(), 2);
        assert!((t.position.x - 1.6).abs() < 1e-9, "{}", t.position.x);
        assert_eq!(t.state, MotionState::Moving);
    }

    #[test]
    fn a_machine_many_robots_track_unlabelled_is_not_made_a_person_by_one() {
        // r1..r4 track a machine, unlabelled; r5's person track drifted onto it.
        let run = |person_min_share: f64| {
            let mut f = SiteFusion::new(SiteFusionConfig { person_min_share, ..SiteFusionConfig::default() }, 1);
            for k in 1..=4 {
                let mut m = obs(&format!("r{k}"), 1, 0, 0.05 * k as f64, 0.0, 0.02);
                (m.label, m.confidence) = (Label::Unknown, 0.0);
                f.update(&id(&format!("r{k}")), 0, &[m]);
            }
            f.update(&id("r5"), 0, &[obs("r5", 3, 0, 0.1, 0.0, 0.02)]);
            let live = f.tracks();
            assert_eq!(live.len(), 1, "{live:?}");
            live[0].label
        };
        assert_eq!(run(0.34), Label::Unknown, "1 of 5 robots says person");
        assert_eq!(run(0.0), Label::Person, "any robot's person, as before");
        // A worker two of three robots label (the third has no box yet) is a person.
        let mut f = fusion();
        f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        f.update(&id("r2"), 0, &[obs("r2", 1, 0, 0.05, 0.0, 0.02)]);
        let mut u = obs("r3", 1, 0, 0.1, 0.0, 0.02);
        u.label = Label::Unknown;
        f.update(&id("r3"), 0, &[u]);
        assert_eq!(f.tracks()[0].label, Label::Person);
    }

    #[test]
    fn incompatible_labels_do_not_fuse() {
        let mut f = fusion();
        let a = f.update(&id("r1"), 0, &[obs("r1", 1, 0, 0.0, 0.0, 0.02)]);
        let mut v = obs("r2", 1, 0, 0.1, 0.0, 0.02);
        v.label = Label::Vehicle;
        let b = f.update(&id("r2"), 0, &[v]);
        assert_ne!(a.assignment, b.assignment);
    }
}
