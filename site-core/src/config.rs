//! The configuration of ingest and site fusion (`[ingest]`, `[ingest.bounds]`, `[fusion]`
//! of the server's TOML).

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Cross-robot fusion in the site frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SiteFusionConfig {
    /// Two robots' tracks closer than this (after prediction to a common stamp) may be
    /// the same object, metres.
    pub gate_m: f64,
    /// A robot's track bound to a site track is unbound when it drifts this far from the
    /// other robots' estimate, metres.
    pub split_m: f64,
    /// A robot's track bound to a site track moves to another site track when that one's
    /// other robots see the worker nearer to it, by at least this much, metres: the
    /// robot's tracks of two workers close together (crossing, side by side) bound
    /// crosswise to the site tracks (each site track then sits between them) are
    /// rebound to the site track of their own worker. The moves are chosen together (an
    /// optimal assignment of the robot's bound tracks), so two tracks may swap. 0: off.
    pub rebind_m: f64,
    /// In that assignment the robot's other measured tracks (bound to nothing, or where no
    /// other robot's LiDAR sees the worker) may take a binding too, when they lie
    /// `rebind_m` nearer to what the site track's other robots measure than the robot's
    /// bound track does; that track is then matched anew. A robot that lost one of two
    /// workers side by side slides its track of the other onto him and finds the other
    /// again under a new id: without this the new track takes the lost worker's site track
    /// (the one the robot does not feed) and drags it onto the other. A track in the
    /// robot's frames for at most this long, milliseconds, may take any binding; an older
    /// one only where at least two other robots measure the worker (against one, which of
    /// the two robots' tracks slid is a guess). 0: off.
    pub rebind_new_ms: u64,
    /// A robot's rebinding (above) is refused when the site tracks' own motion says its
    /// present bindings are right: over the tracks it would move, the difference between
    /// each track's velocity and the velocity its site track had before its worker came
    /// within `motion_clear_m` of another site track's is at least this much smaller for
    /// the bindings kept than for the new ones, m/s. Two robots that disagree after two
    /// workers passed each other: the one whose track swapped to the other worker turned
    /// its velocity round, and it is rebound, not the other. Negative: off.
    pub rebind_motion_margin_mps: f64,
    /// In that assignment a site track the robot does not feed, whose other robots only
    /// predict the worker (they coast him, no LiDAR), is a site track to rebind to, at
    /// their prediction: a robot that lost one of two workers walking side by side and
    /// kept its track of the other, bound crosswise, takes his site track, and the site
    /// does not merge the two. false: only where another robot's LiDAR measures him.
    pub rebind_to_predicted: bool,
    /// A site track remembers its velocity while no other live site track lies within
    /// this distance, metres (for `rebind_motion_margin_mps`).
    pub motion_clear_m: f64,
    /// A velocity so remembered is used for this long after, milliseconds.
    pub motion_memory_ms: u64,
    /// Two coinciding site tracks are not merged while a robot keeps a track in both,
    /// each older than `rebind_new_ms` and supported by a sensor (LiDAR or camera) within
    /// this long, milliseconds, where each site track has robots of its own or no fewer
    /// such robots than robots feeding only one: it sees two workers close together and
    /// loses one of them for a frame or two at a time, or the far one behind the near one
    /// for most of a second. 0: only this frame's support counts.
    pub sensed_hold_ms: u64,
    /// A track of a robot that a sensor supports this frame is split from its site track
    /// (`split_m`) only by what the other robots' sensors support there: a position
    /// another robot only predicts (it coasts a worker it lost, often where it lost him)
    /// does not split it. false: by the other robots' predictions too, when no sensor
    /// supports any of them.
    pub split_by_sensed: bool,
    /// A robot's contribution is dropped when it is this much older than the newest
    /// stamp of the site, milliseconds. Also: frames older than this are stored only.
    pub max_age_ms: u64,
    /// A site track no robot feeds any more lives on, unseen, for this long,
    /// milliseconds: a robot track that takes up the same worker (the robot lost and
    /// found him, or another robot did) within the gate of its last estimate gets its id
    /// back instead of a new one (0: it ends at once).
    pub coast_ms: u64,
    /// While a person's site track coasts, the gate that takes it up widens from
    /// `gate_m` by this walking speed times the time it has coasted, m/s, up to
    /// `coast_reach_max_m` (its covariance grows the same way): the worker may have
    /// walked on unseen, out of one robot's view and into another's (0: the gate of its
    /// last estimate).
    pub coast_speed_mps: f64,
    /// See `coast_speed_mps`, metres.
    pub coast_reach_max_m: f64,
    /// A person's robot track no site track takes, where a person's site track ended
    /// (coasted out, not merged) within `resume_ms`, gets that site track's id instead of
    /// a new one: within `gate_m` plus `coast_speed_mps` times the time since its last
    /// estimate, at most `coast_reach_max_m`, the nearest. A worker one robot lost and
    /// another found after the coast keeps his identity, as a robot keeps it for a worker
    /// it finds again (its `reacquire_ms`). false: a new id.
    pub reacquire_ended: bool,
    /// A robot track that comes back under the same id within this long of its last
    /// frame (a robot that re-acquires a worker it lost gives him his old track id, the
    /// agent's `reacquire_ms`) gets its site track back without the gate, even after that
    /// track ended, so the site keeps the identity the robot kept, milliseconds (0: a
    /// returning track is matched like any other).
    pub resume_ms: u64,
    /// A robot track that left as a person and comes back as anything else (unlabelled)
    /// does not consume the person's record: the agent's reacquire hands a lost track's id
    /// to a new track within reach, with no label (it is earned again), and that may be
    /// another object (a machine passing where the worker was lost). Its resume is tried as
    /// before, but the person's record stays, is not overwritten when that object leaves,
    /// and gives the person his site track back when the id returns as a person.
    /// false: every return consumes the record, every leave writes one.
    pub resume_keeps_person: bool,
    /// A robot track that left unlabelled and comes back as a person does not resume the
    /// site track it fed: the agent's reacquire hands a lost track's id (a machine's too)
    /// to a new track within reach, which the camera may then call a person; he is
    /// matched like a new track (`reacquire_ended` may give him his own site track back).
    /// true: it resumes like any other.
    pub resume_unlabelled_as_person: bool,
    /// A site track its robots only predict (no contribution supported by LiDAR or camera)
    /// for longer than this is not shown live: it coasts, still fed and stored, and shows
    /// again with its id once a sensor supports it; a robot's track drifting after the
    /// worker it lost would show a worker where there is none, and with many robots some
    /// robot always has one. Milliseconds (0: shown while fed).
    pub unsupported_ms: u64,
    /// A site track no sensor has supported for `unsupported_ms` is matched (step 2) at
    /// the point nearest the new track between where a sensor last placed it and where
    /// its predictions put it now: a worker lost while walking may have stopped anywhere
    /// on the way, and its robots' predictions carry him on. false: at the prediction.
    pub match_on_path: bool,
    /// A site track one robot alone feeds is not shown live (`tracks`; still fed and
    /// stored) while at least this many other robots, whose frames are fresh (within
    /// `max_age_ms`) and who stand within `contradict_range_m` of it, feed no site track
    /// within `contradict_clear_m` of it: they would see a worker there and see none, so
    /// it is that robot's false track (a wall's patch, a ghost). With many robots every
    /// robot's false tracks would otherwise add up on the site. 0: off.
    pub contradict_robots: u32,
    /// So is one fed by up to this many robots while `contradict_robots` times as many
    /// others count against it: with many robots, two or three robots' false tracks of the
    /// same thing (tracks dragged off their worker onto the same object) meet where the
    /// robots around see no one. 1: one robot alone.
    pub contradict_feeders: u32,
    /// How near (metres) a robot stands to a site track to count against it: within its
    /// sensors' reliable range, where it would see a worker in the open.
    pub contradict_range_m: f64,
    /// A robot that feeds a site track within this distance (metres) of the one alone
    /// sees someone there: it does not count against it.
    pub contradict_clear_m: f64,
    /// A site track is not shown live either (still fed and stored) while more robots than
    /// feed it, and at least `contradict_robots`, fresh and within `contradict_range_m` of
    /// it, feed one other site track within `contradict_clear_m` of it and not it, and would
    /// see it: it does not lie behind that one, within `contradict_shadow_m` of its bearing,
    /// from where they stand. They see one worker there, its robots see him twice (a body
    /// their LiDAR split into two objects, an old track left beside a new one). Half-width
    /// of the shadow a body casts, metres; 0: off.
    pub contradict_shadow_m: f64,
    /// A robot track superseded by another of the same robot (step 0: it coasted while the
    /// robot found its worker again under a new id) feeds again once the robot's LiDAR
    /// measures it this far or farther from the site track it is filed under, and within
    /// this of another robot's LiDAR-supported track of that site track, metres: it is a
    /// second worker the robot kept apart (two workers who walked through each other), not
    /// a stale copy of the first, nor one robot's track dragged off its worker. Above the
    /// 0.15-0.3 m at which a robot's LiDAR splits one body in two. 0: a superseded track
    /// never feeds again.
    pub release_m: f64,
    /// Also released where another robot's LiDAR sees someone outside that site track
    /// (its track of another site track, or one of its own tracks superseded there too),
    /// as long as the robot feeds no other site track there: two robots whose tracks of a
    /// second worker were both filed under the first worker's site track would otherwise
    /// keep each other filed under while both see him.
    pub release_seen_anywhere: bool,
    /// Two site tracks fed by disjoint sets of robots, closer than this, metres...
    pub merge_m: f64,
    /// ...for this long, milliseconds, are one worker: the younger is merged into the
    /// older (its robots' tracks go to the older id, its own id ends).
    pub merge_after_ms: u64,
    /// Two such site tracks are not merged while at least this many robots keep a track in
    /// both (coasting one: their LiDAR sees one object for now), and no fewer than feed
    /// only one of them: they saw two workers, who are walking through each other or side
    /// by side, and keep them apart, and the site keeps the identities those robots keep.
    /// A robot's stale copy of a worker it found again under a new id is one robot's, and
    /// a few such copies of a worker many robots see once do not count. 0: off (a robot
    /// coasting one never keeps two site tracks apart).
    pub apart_robots: u32,
    /// A robot's contribution farther than this from what the site track's other robots
    /// measure, metres, is an outlier there (a track of it that drifted off the worker,
    /// onto a wall): it does not keep two coinciding site tracks apart as "that robot
    /// measures both", and on their merge the robot keeps its track nearer the others
    /// (0: every contribution counts).
    pub merge_outlier_m: f64,
    /// Two site tracks closer than this, metres, each measured by the LiDAR of at least
    /// `regroup_min_robots` robots, have their measured contributions regrouped as a whole
    /// when they fall in two groups: each robot's track of either goes to the group it lies
    /// in, and each group keeps the id most of its tracks fed (step 5b). Two workers side
    /// by side, nearer each other than the gates, whose robots' tracks were bound
    /// crosswise, each site track between the two; no robot's own rebinding can undo that,
    /// as the site tracks' other robots are mixed too. Nor is such a pair merged while its
    /// tracks fall in two groups where they are. 0: off.
    pub regroup_m: f64,
    /// The fewest measured contributions in each group (and each site track).
    pub regroup_min_robots: u32,
    /// Two groups are two workers when their scatter about their own means is at most
    /// this share of the scatter of all their tracks about the common mean (a split of
    /// one worker's tracks leaves about two thirds)...
    pub regroup_share: f64,
    /// ...and their means lie at least this far apart, metres.
    pub regroup_sep_m: f64,
    /// ...and at least this many robots' LiDAR measure a track in each group (they see
    /// two workers there; 0: not needed, a robot that lost one of two side by side still
    /// measures the other).
    pub regroup_seen_twice: u32,
    /// Each robot's LiDAR sees the near side of a body: in the regrouping its track is
    /// moved this far away from the robot (towards the body's centre), metres. Without it
    /// one worker's tracks from the robots around him fall in two tight groups about 0.2 m
    /// apart, each robot placing him on the side of him it sees.
    pub regroup_view_bias_m: f64,
    /// Which group keeps which site track: the one whose tracks' mean velocity is nearer
    /// that site track's from before its worker met the other (`motion_memory_ms`), where
    /// the two pairings differ by at least this much, m/s (two workers passing each other
    /// the opposite way, some robots' tracks already swapped); else the site track most of
    /// its tracks fed. Negative: always the latter.
    pub regroup_motion_margin_mps: f64,
    /// A regrouping moves tracks only where its scatter is at most this share of the
    /// present bindings' (0..=1; a present grouping nearly as tight stays).
    pub regroup_gain: f64,
    /// Beside `gate_m`, a robot's track and a site track pair only within this many
    /// standard deviations of their difference (Mahalanobis, with both covariances and
    /// `gate_floor_m`); 0: distance alone.
    pub gate_sigmas: f64,
    /// An isotropic standard deviation added to the difference's covariance in the gate
    /// (what the tracks' covariances leave out: latency, calibration, body shape), metres.
    pub gate_floor_m: f64,
    /// How a site track's covariance combines its contributions' (the position is their
    /// information-weighted mean either way): `covariance_intersection` (the robots'
    /// estimates of one worker share errors, so the covariance is never tighter than what
    /// they support) or `independent` (the information-form product, which treats them as
    /// independent and grows confident with every robot).
    pub combine: Combine,
    /// A robot's track is less certain in the site frame the farther it is from the robot
    /// (the map-to-site heading error, sparser points): its covariance in the fusion
    /// gains `(range_sigma_per_m * range)^2` on each axis, so a robot near a worker
    /// outweighs one across the site. Metres of standard deviation per metre of range.
    pub range_sigma_per_m: f64,
    /// A contribution older than the site track's newest is predicted forward with its
    /// velocity; its covariance in the fusion gains `(age_sigma_mps * age)^2` on each
    /// axis, so a fresh measurement outweighs a stale one. Metres per second.
    pub age_sigma_mps: f64,
    /// A site track is a person when at least this share of its contributions are robots'
    /// person tracks (their cameras saw one); else it takes the best of the others' labels.
    /// A machine many robots track, unlabelled, is not made a person by the one or two
    /// robots whose person track drifted onto it. 0: a person when any robot says so.
    pub person_min_share: f64,
}

/// How contributions combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    /// Covariance intersection, weights by the inverse trace (fast CI).
    CovarianceIntersection,
    /// Information-form product (independent errors).
    Independent,
}

impl Default for SiteFusionConfig {
    fn default() -> Self {
        Self {
            gate_m: 1.0,
            split_m: 2.0,
            rebind_m: 0.3,
            rebind_new_ms: 1000,
            rebind_motion_margin_mps: 0.0,
            rebind_to_predicted: true,
            motion_clear_m: 1.0,
            motion_memory_ms: 3000,
            sensed_hold_ms: 1000,
            split_by_sensed: true,
            max_age_ms: 1000,
            coast_ms: 5000,
            coast_speed_mps: 0.5,
            coast_reach_max_m: 3.0,
            reacquire_ended: true,
            resume_ms: 30_000,
            resume_keeps_person: true,
            resume_unlabelled_as_person: false,
            unsupported_ms: 250,
            match_on_path: true,
            contradict_robots: 3,
            contradict_feeders: 3,
            contradict_range_m: 4.0,
            contradict_clear_m: 1.0,
            contradict_shadow_m: 0.3,
            release_m: 0.4,
            release_seen_anywhere: true,
            merge_m: 0.6,
            merge_after_ms: 500,
            apart_robots: 2,
            merge_outlier_m: 0.6,
            regroup_m: 1.0,
            regroup_min_robots: 3,
            regroup_share: 0.25,
            regroup_sep_m: 0.15,
            regroup_seen_twice: 0,
            regroup_view_bias_m: 0.12,
            regroup_motion_margin_mps: 0.3,
            regroup_gain: 0.5,
            gate_sigmas: 3.0,
            gate_floor_m: 0.25,
            combine: Combine::CovarianceIntersection,
            range_sigma_per_m: 0.02,
            age_sigma_mps: 0.5,
            person_min_share: 0.34,
        }
    }
}

/// Ingest bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestConfig {
    /// A frame that arrives this much after its stamp came from a publisher's cache
    /// (history or retransmission) and is counted as recovered, milliseconds.
    pub recovered_after_ms: u64,
    /// A hole in a robot's seq numbers not filled within this is counted as a gap, ms.
    pub gap_grace_ms: u64,
    /// When a hole opens, ask the robot's publisher cache for the frames it lacks (the
    /// replies fill it). zenoh-ext's own recovery drops history replies older than a live
    /// frame that beat them, which happens after a server restart on a loaded machine.
    pub repair_holes: bool,
    /// A robot whose liveliness token is up but that sent nothing for this long is
    /// reported `stale`, milliseconds.
    pub stale_after_ms: u64,
    /// Frames waiting for the ingest task before new ones are dropped (and counted).
    pub queue_frames: usize,
    /// Frames stamped more than this ahead of the server's clock are rejected: a robot
    /// clock that far off would push the site's time forward for everyone, ms.
    pub max_future_ms: u64,
    /// A robot whose clock is off from the server's by more than this has its frames
    /// rejected (bad_stamp) until it is fixed, ms.
    pub max_clock_skew_ms: u64,
    /// Within this offset a robot's stamps are taken as they are (its clock is synced);
    /// past it they are moved into server time by the estimated offset, ms.
    pub clock_tolerance_ms: u64,
    /// The clock offset is the least stamp-to-arrival delay over this much arrival
    /// time, ms.
    pub clock_window_ms: u64,
    /// No robot makes more frames per second of its stamps: a larger seq jump is
    /// rejected (implausible).
    pub max_frame_rate_hz: f64,
    /// Frames that came too late to fuse live (recovered from a publisher's cache after an
    /// outage) still go into the stored site-track history: each track under the site
    /// track its robot track fed live (or a new id), so the API shows the outage window.
    pub backfill_history: bool,
    /// How long the binding of a robot track to its site track is remembered for
    /// backfilling, ms (an outage longer than this gets new site-track ids).
    pub backfill_memory_ms: u64,
    /// Physical bounds: a frame breaking one is rejected whole (out_of_bounds).
    pub bounds: BoundsConfig,
}

/// What a frame may hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoundsConfig {
    /// Tracks in one frame at most.
    pub max_tracks_per_frame: usize,
    /// Site extent `[min_x, min_y, max_x, max_y]`, m; positions (tracks and robot) must
    /// lie within it widened by `site_margin_m`. None: within `max_abs_position_m`.
    pub site_extent_m: Option<[f64; 4]>,
    /// How far outside the extent a position may be, m.
    pub site_margin_m: f64,
    /// Without an extent: |x| and |y| at most this, m.
    pub max_abs_position_m: f64,
    /// Track speed at most, m/s.
    pub max_speed_mps: f64,
    /// Position variance (each axis) at most, m^2; the covariance must also be positive
    /// definite.
    pub max_position_variance_m2: f64,
    /// Track half-width at most, m.
    pub max_half_width_m: f64,
    /// Map frame id length at most, bytes.
    pub max_string_bytes: usize,
}

impl Default for BoundsConfig {
    fn default() -> Self {
        Self {
            max_tracks_per_frame: 500,
            site_extent_m: None,
            site_margin_m: 20.0,
            max_abs_position_m: 100_000.0,
            max_speed_mps: 50.0,
            max_position_variance_m2: 10_000.0,
            max_half_width_m: 10.0,
            max_string_bytes: 256,
        }
    }
}

impl BoundsConfig {
    /// Whether a site-frame position is within bounds.
    pub fn position_ok(&self, x: f64, y: f64) -> bool {
        match self.site_extent_m {
            Some([x0, y0, x1, y1]) => {
                let m = self.site_margin_m;
                x >= x0 - m && x <= x1 + m && y >= y0 - m && y <= y1 + m
            }
            None => x.abs() <= self.max_abs_position_m && y.abs() <= self.max_abs_position_m,
        }
    }
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            recovered_after_ms: 1000,
            gap_grace_ms: 3000,
            repair_holes: true,
            stale_after_ms: 2000,
            queue_frames: 4096,
            max_future_ms: 5000,
            max_clock_skew_ms: 600_000,
            clock_tolerance_ms: 250,
            clock_window_ms: 10_000,
            max_frame_rate_hz: 100.0,
            backfill_history: true,
            backfill_memory_ms: 600_000,
            bounds: BoundsConfig::default(),
        }
    }
}

impl SiteFusionConfig {
    /// `max_age_ms` as a duration.
    pub fn max_age(&self) -> Duration {
        Duration::from_millis(self.max_age_ms)
    }
}

impl IngestConfig {
    /// `recovered_after_ms` as a duration.
    pub fn recovered_after(&self) -> Duration {
        Duration::from_millis(self.recovered_after_ms)
    }

    /// `gap_grace_ms` as a duration.
    pub fn gap_grace(&self) -> Duration {
        Duration::from_millis(self.gap_grace_ms)
    }

    /// `stale_after_ms` as a duration.
    pub fn stale_after(&self) -> Duration {
        Duration::from_millis(self.stale_after_ms)
    }

    /// `backfill_memory_ms` as a duration.
    pub fn backfill_memory(&self) -> Duration {
        Duration::from_millis(self.backfill_memory_ms)
    }

    /// `max_future_ms` as a duration.
    pub fn max_future(&self) -> Duration {
        Duration::from_millis(self.max_future_ms)
    }

    /// `max_clock_skew_ms` as a duration.
    pub fn max_clock_skew(&self) -> Duration {
        Duration::from_millis(self.max_clock_skew_ms)
    }

    /// `clock_tolerance_ms` as a duration.
    pub fn clock_tolerance(&self) -> Duration {
        Duration::from_millis(self.clock_tolerance_ms)
    }

    /// `clock_window_ms` as a duration.
    pub fn clock_window(&self) -> Duration {
        Duration::from_millis(self.clock_window_ms)
    }
}
