//! Online estimate of each robot's map-to-site offset from the workers robots see in common.
//!
//! A robot's configured map-to-site transform is a prior: a tape-measured placement, a
//! plan registration, and on every run a new map origin (FAST-LIO starts its map where
//! the robot wakes). Where two robots' tracks feed one site track, the difference of their
//! positions at one stamp says how their transforms disagree. Each robot `r` gets a small
//! site-frame correction `C_r(p) = c_r + R(theta_r) (p - c_r) + t_r` about a fixed point
//! `c_r` (its first position of the run, so that `t_r` is the shift where it works). All
//! robots' corrections are solved together, by least squares over the pairs with a prior
//! that holds each near zero. The unknowns are those of a similarity,
//! `C_r(p) = p + t_r + a_r (p - c_r) + b_r J (p - c_r)` (J the quarter turn), in which the
//! residuals are exactly linear and a rotation common to all robots changes nothing (with
//! angles linearised it would, and the solution would share one robot's turn among all);
//! the heading is `atan2(b, 1 + a)`, the scale (one, as the data say) is dropped:
//!
//! `min sum_pairs w |C_r(p_r) - C_s(p_s)|^2 + lambda sum_r |x_r|^2` (`prior_pairs`).
//!
//! The pairs fix the corrections relative to one another; what they leave free (a motion
//! of all robots together) the prior would settle by sharing one robot's error among all.
//! Instead the largest group of robots whose corrections agree (`consensus_m`), if a
//! majority, keeps its configured frame: one robot off by a lot takes the whole
//! correction, the others stay put, and one bad robot cannot drag the site. Pairs are forgotten with the time constant `window_s`; a
//! pair whose residual under the current corrections exceeds `outlier_m` is a wrong
//! association and left out. A robot's estimate is *observable* once it has `min_pairs`
//! pairs' worth of weight and its shared positions spread at least `min_spread_m` about
//! their mean (else its heading cannot be told); only then is it applied, and it is
//! bounded to `max_offset_m` and `max_offset_deg`.
//!
//! With two robots only, which one is off cannot be told: the correction is shared, unless
//! one of them is an *anchor* (`anchors`: its configured transform was surveyed), whose
//! frame is the site's while it is observable, whatever the majority says.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{DMatrix, DVector, Isometry2, Matrix2, Point2, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};
use sitetrack_proto::Id;

/// `[calibration]`: the online map-to-site offset estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Estimate the offsets (and apply them once observable).
    pub enabled: bool,
    /// The largest correction of a robot's position, metres.
    pub max_offset_m: f64,
    /// The largest correction of its heading, degrees.
    pub max_offset_deg: f64,
    /// Pairs are forgotten with this time constant, seconds.
    pub window_s: f64,
    /// Two robots' estimates pair only when their stamps are this close, milliseconds
    /// (the other's is predicted to the first's stamp).
    pub max_dt_ms: u64,
    /// A pair farther apart than this under the current corrections is a wrong
    /// association and left out, metres.
    pub outlier_m: f64,
    /// The prior's weight near zero correction, in pairs.
    pub prior_pairs: f64,
    /// Robots whose corrections agree within this (the rms distance by which they move the
    /// robot's shared positions, metres) form the site's frame when they are a majority:
    /// one robot off takes the whole correction, the others stay as configured.
    pub consensus_m: f64,
    /// Pairs' worth of weight before a robot's estimate is observable.
    pub min_pairs: f64,
    /// Spread (rms distance about their mean) of its shared positions before its heading,
    /// and so its estimate, is observable, metres.
    pub min_spread_m: f64,
    /// The estimate is solved at most this often, milliseconds.
    pub solve_every_ms: u64,
    /// Robots whose configured transform is surveyed (a robot registered on the plan, a
    /// fixed sensor): while any of them is observable the site frame is theirs, whatever
    /// the majority says, so with two robots the other takes the whole correction. Empty
    /// (the default): the frame of the majority that agrees.
    pub anchors: Vec<String>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_offset_m: 0.5,
            max_offset_deg: 5.0,
            window_s: 120.0,
            max_dt_ms: 150,
            outlier_m: 1.0,
            prior_pairs: 20.0,
            consensus_m: 0.15,
            min_pairs: 100.0,
            min_spread_m: 1.0,
            solve_every_ms: 1000,
            anchors: Vec::new(),
        }
    }
}

impl CalibrationConfig {
    /// Why the configuration is unusable, if it is.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (self.max_offset_m.is_finite() && self.max_offset_m >= 0.0, "calibration.max_offset_m must be >= 0"),
            (
                self.max_offset_deg.is_finite() && (0.0..=45.0).contains(&self.max_offset_deg),
                "calibration.max_offset_deg must be in [0, 45]",
            ),
            (self.window_s.is_finite() && self.window_s > 0.0, "calibration.window_s must be > 0"),
            (self.outlier_m.is_finite() && self.outlier_m > 0.0, "calibration.outlier_m must be > 0"),
            (self.prior_pairs.is_finite() && self.prior_pairs > 0.0, "calibration.prior_pairs must be > 0"),
            (self.consensus_m.is_finite() && self.consensus_m > 0.0, "calibration.consensus_m must be > 0"),
            (self.min_pairs.is_finite() && self.min_pairs >= 0.0, "calibration.min_pairs must be >= 0"),
            (self.min_spread_m.is_finite() && self.min_spread_m > 0.0, "calibration.min_spread_m must be > 0"),
        ];
        if let Some((_, why)) = checks.iter().find(|(ok, _)| !ok) {
            return Err(why.to_string());
        }
        match self.anchors.iter().find(|a| Id::parse(a).is_none()) {
            Some(bad) => Err(format!("calibration.anchors: {bad:?} is not a robot id")),
            None => Ok(()),
        }
    }
}

/// A robot's site-frame correction: rotate by `theta_rad` about `centre`, then shift by
/// `shift`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// The fixed point (the robot's first site position of the run), metres.
    pub centre: Vector2<f64>,
    /// The shift at the centre, metres.
    pub shift: Vector2<f64>,
    /// The heading correction, radians.
    pub theta_rad: f64,
}

impl Correction {
    /// No correction about `centre`.
    pub fn none(centre: Vector2<f64>) -> Self {
        Self { centre, shift: Vector2::zeros(), theta_rad: 0.0 }
    }

    /// As a site-from-site isometry.
    pub fn isometry(&self) -> Isometry2<f64> {
        let r = nalgebra::Rotation2::new(self.theta_rad);
        let t = self.centre + self.shift - r * self.centre;
        Isometry2::new(t, self.theta_rad)
    }

    /// A corrected position.
    pub fn apply(&self, p: Vector2<f64>) -> Vector2<f64> {
        (self.isometry() * Point2::from(p)).coords
    }
}

/// One robot's estimate, as `/robots` shows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetEstimate {
    /// The correction (none until observable, when it is applied).
    pub correction: Correction,
    /// The estimate is observable and applied.
    pub observable: bool,
    /// Pairs' worth of weight behind it.
    pub pairs: f64,
    /// Spread of its shared positions, metres.
    pub spread_m: f64,
    /// The robot is an anchor (`anchors`): the site frame is its own while it is observable.
    pub anchor: bool,
}

/// One pair of robots' accumulated evidence: the normal equations of their residuals in
/// `[x_r, x_s]` (`x = [t_x, t_y, a, b]`), with their weight, decayed to `at_s`.
#[derive(Debug, Clone)]
struct PairStats {
    ata: SMatrix<f64, 8, 8>,
    atd: SVector<f64, 8>,
    weight: f64,
    at_s: f64,
}

/// One robot's evidence about its shared positions (weight, sums of p and p p^T), decayed
/// to `at_s`, for the spread.
#[derive(Debug, Clone)]
struct RobotStats {
    centre: Vector2<f64>,
    weight: f64,
    sum_p: Vector2<f64>,
    sum_pp: Matrix2<f64>,
    at_s: f64,
    estimate: OffsetEstimate,
    /// `estimate.correction` as an isometry (it is applied to every pair).
    applied: Isometry2<f64>,
    /// Its key in `pairs` (given once, never reused).
    slot: u32,
}

/// The prior on the scale term `a`, pairs x m^2: far stiffer than any data.
const SCALE_PRIOR: f64 = 1e7;

/// The estimate for one site.
#[derive(Debug, Clone)]
pub struct SiteCalibration {
    config: CalibrationConfig,
    robots: BTreeMap<Id, RobotStats>,
    /// By the slots of the lower id and of the higher (integer keys: a pair is looked up
    /// for every pair of positions; ordered, so the solve sums in the same order each time).
    pairs: BTreeMap<(u32, u32), PairStats>,
    next_slot: u32,
    last_solve_ns: Option<i64>,
}

/// Unknowns per robot: `[t_x, t_y, a, b]`.
const K: usize = 4;

/// How much of evidence last updated at `at_s` is left at `now_s` (seconds), with time
/// constant `tau` (s).
fn decay(now_s: f64, at_s: f64, tau: f64) -> f64 {
    (-(now_s - at_s).max(0.0) / tau).exp()
}

/// d/dx of a corrected position: `[I, p - c, J (p - c)]` (2 x 4).
fn jacobian(p: Vector2<f64>, c: Vector2<f64>) -> SMatrix<f64, 2, K> {
    let q = p - c;
    SMatrix::<f64, 2, K>::new(1.0, 0.0, q.x, -q.y, 0.0, 1.0, q.y, q.x)
}

impl SiteCalibration {
    /// An empty estimate.
    pub fn new(config: CalibrationConfig) -> Self {
        Self { config, robots: BTreeMap::new(), pairs: BTreeMap::new(), next_slot: 0, last_solve_ns: None }
    }

    /// Its configuration.
    pub fn config(&self) -> &CalibrationConfig {
        &self.config
    }

    /// Is it on?
    pub fn enabled(&self) -> bool {
        self.config.enabled
    }

    /// Forgets `robot`'s evidence and correction (a new run: a new map frame; or a new
    /// transform set for it). Its next position becomes its centre.
    pub fn reset(&mut self, robot: &Id) {
        if let Some(r) = self.robots.remove(robot) {
            self.pairs.retain(|&(i, j), _| i != r.slot && j != r.slot);
        }
    }

    /// The correction applied to `robot`'s positions now (none until observable); `at` is
    /// where the robot is (in the prior's site frame), which becomes its centre if it has
    /// none yet.
    pub fn correction(&mut self, robot: &Id, at: Vector2<f64>) -> Correction {
        if !self.config.enabled {
            return Correction::none(at);
        }
        let slot = &mut self.next_slot;
        let r = self.robots.entry(robot.clone()).or_insert_with(|| RobotStats {
            centre: at,
            weight: 0.0,
            sum_p: Vector2::zeros(),
            sum_pp: Matrix2::zeros(),
            at_s: 0.0,
            estimate: OffsetEstimate { correction: Correction::none(at), observable: false, pairs: 0.0, spread_m: 0.0, anchor: false },
            applied: Isometry2::identity(),
            slot: {
                *slot = slot.wrapping_add(1);
                *slot
            },
        });
        r.estimate.correction
    }

    /// The estimate of `robot`, if it has one.
    pub fn estimate(&self, robot: &Id) -> Option<OffsetEstimate> {
        self.robots.get(robot).map(|r| r.estimate)
    }

    /// One pair: `a` at `pa` and `b` at `pb`, both in the prior's site frame, at one stamp
    /// (`stamp_ns`). Skipped when either robot has no centre yet or the pair is an outlier.
    pub fn observe(&mut self, a: &Id, pa: Vector2<f64>, b: &Id, pb: Vector2<f64>, stamp_ns: i64) {
        self.observe_many(a, stamp_ns, &[(pa, b, pb)]);
    }

    /// Pairs of one frame of robot `a`: each `(pa, b, pb)` as [`Self::observe`] would take
    /// it, with `a`'s evidence looked up and decayed once.
    pub fn observe_many(&mut self, a: &Id, stamp_ns: i64, seen: &[(Vector2<f64>, &Id, Vector2<f64>)]) {
        if !self.config.enabled {
            return;
        }
        let Some(ra) = self.robots.get(a) else { return };
        let (a_applied, a_centre, a_slot) = (ra.applied, ra.centre, ra.slot);
        let now_s = stamp_ns as f64 * 1e-9;
        let tau = self.config.window_s;
        // `a`'s own sums over this frame's pairs (decayed once, below).
        let (mut count, mut sum_p, mut sum_pp) = (0.0, Vector2::zeros(), Matrix2::zeros());
        for &(pa, b, pb) in seen {
            if a == b || !(pa.iter().chain(pb.iter()).all(|v| v.is_finite())) {
                continue;
            }
            let Some(rb) = self.robots.get_mut(b) else { continue };
            let a_now = a_applied * Point2::from(pa);
            if (a_now - rb.applied * Point2::from(pb)).norm() > self.config.outlier_m {
                continue;
            }
            // Ordered key: the residual is C_a(pa) - C_b(pb) with a < b.
            let (key, plo, clo, phi, chi) =
                if a < b { ((a_slot, rb.slot), pa, a_centre, pb, rb.centre) } else { ((rb.slot, a_slot), pb, rb.centre, pa, a_centre) };
            let mut m = SMatrix::<f64, 2, { 2 * K }>::zeros();
            m.fixed_view_mut::<2, K>(0, 0).copy_from(&jacobian(plo, clo));
            m.fixed_view_mut::<2, K>(0, K).copy_from(&(-jacobian(phi, chi)));
            let d = plo - phi;
            let k = decay(now_s, rb.at_s, tau);
            rb.weight = rb.weight * k + 1.0;
            rb.sum_p = rb.sum_p * k + pb;
            rb.sum_pp = rb.sum_pp * k + pb * pb.transpose();
            rb.at_s = rb.at_s.max(now_s);
            let e = self.pairs.entry(key).or_insert(PairStats { ata: SMatrix::zeros(), atd: SVector::zeros(), weight: 0.0, at_s: now_s });
            let k = decay(now_s, e.at_s, tau);
            e.ata = e.ata * k + m.transpose() * m;
            e.atd = e.atd * k + m.transpose() * d;
            e.weight = e.weight * k + 1.0;
            e.at_s = e.at_s.max(now_s);
            count += 1.0;
            sum_p += pa;
            sum_pp += pa * pa.transpose();
        }
        if count > 0.0
            && let Some(ra) = self.robots.get_mut(a)
        {
            let k = decay(now_s, ra.at_s, tau);
            ra.weight = ra.weight * k + count;
            ra.sum_p = ra.sum_p * k + sum_p;
            ra.sum_pp = ra.sum_pp * k + sum_pp;
            ra.at_s = ra.at_s.max(now_s);
        }
    }

    /// Solves for every robot's correction if `solve_every_ms` has passed since the last
    /// solve.
    pub fn maybe_solve(&mut self, now_ns: i64) {
        let every = i64::try_from(self.config.solve_every_ms).unwrap_or(i64::MAX).saturating_mul(1_000_000);
        if !self.config.enabled || self.last_solve_ns.is_some_and(|t| now_ns.saturating_sub(t) < every) {
            return;
        }
        self.last_solve_ns = Some(now_ns);
        self.solve(now_ns);
    }

    fn solve(&mut self, now_ns: i64) {
        let ids: Vec<Id> = self.robots.keys().cloned().collect();
        let n = ids.len();
        if n == 0 {
            return;
        }
        let index: HashMap<u32, usize> = ids.iter().enumerate().map(|(i, id)| (self.robots[id].slot, i)).collect();
        let now_s = now_ns as f64 * 1e-9;
        let tau = self.config.window_s;
        let mut h = DMatrix::<f64>::zeros(K * n, K * n);
        let mut g = DVector::<f64>::zeros(K * n);
        for ((a, b), p) in &self.pairs {
            let (Some(&i), Some(&j)) = (index.get(a), index.get(b)) else { continue };
            let k = decay(now_s, p.at_s, tau);
            for (bi, oi) in [(i, 0), (j, K)] {
                for (bj, oj) in [(i, 0), (j, K)] {
                    let block = p.ata.fixed_view::<K, K>(oi, oj) * k;
                    let mut v = h.view_mut((K * bi, K * bj), (K, K));
                    v += block;
                }
                let mut v = g.rows_mut(K * bi, K);
                v -= p.atd.fixed_rows::<K>(oi) * k;
            }
        }
        // Observability from the data alone: the weight behind each robot and the spread
        // of its shared positions.
        let spread_ref = self.config.min_spread_m;
        let mut observable = vec![false; n];
        let mut weights = vec![0.0; n];
        let mut spreads = vec![0.0; n];
        let mut means: Vec<Vector2<f64>> = ids.iter().map(|id| self.robots[id].centre).collect();
        for (i, id) in ids.iter().enumerate() {
            let r = &self.robots[id];
            let w = r.weight * decay(now_s, r.at_s, tau);
            weights[i] = w;
            if w > 1e-9 {
                let mean = r.sum_p / r.weight;
                let cov = r.sum_pp / r.weight - mean * mean.transpose();
                spreads[i] = cov.trace().max(0.0).sqrt();
                means[i] = mean;
            }
            observable[i] = w >= self.config.min_pairs && spreads[i] >= self.config.min_spread_m;
        }
        // Least squares with a plain prior (it only fixes what the data leave free).
        let lambda = self.config.prior_pairs;
        let mut hp = h;
        for i in 0..n {
            let o = K * i;
            hp[(o, o)] += lambda;
            hp[(o + 1, o + 1)] += lambda;
            // The scale is held at one (a common scaling of all robots would cost the data
            // nothing): a fixed, stiff prior on `a`.
            hp[(o + 2, o + 2)] += SCALE_PRIOR;
            hp[(o + 3, o + 3)] += lambda * spread_ref * spread_ref;
        }
        let Some(chol) = hp.cholesky() else { return };
        let x = chol.solve(&g);
        let solved: Vec<Isometry2<f64>> = (0..n)
            .map(|i| {
                let o = K * i;
                let c = Correction {
                    centre: self.robots[&ids[i]].centre,
                    shift: Vector2::new(x[o], x[o + 1]),
                    theta_rad: x[o + 3].atan2(1.0 + x[o + 2]),
                };
                c.isometry()
            })
            .collect();
        // The data fix the corrections relative to one another; a motion common to all is
        // set by the prior, which spreads one robot's error over every robot. Instead the
        // site frame is that of the largest group of (observable) robots whose corrections
        // agree within consensus_m: each robot in turn is supposed right, the group that
        // then needs no correction is counted, the largest wins (more than half of the
        // observable robots, else the shared solution stands) and the common motion is
        // the one that leaves that group's mean correction at zero.
        let centres: Vec<Vector2<f64>> = ids.iter().map(|id| self.robots[id].centre).collect();
        // How far a correction moves robot j's shared positions, rms.
        let size = |t: &Isometry2<f64>, j: usize| {
            let m = means[j];
            let shift = (t * Point2::from(m)).coords - m;
            (shift.norm_squared() + (t.rotation.angle() * spreads[j]).powi(2)).sqrt()
        };
        let candidates: Vec<usize> = (0..n).filter(|&i| observable[i]).collect();
        let anchor: Vec<bool> = ids.iter().map(|id| self.config.anchors.iter().any(|a| a == id.as_str())).collect();
        let mut best: Option<(usize, f64, Vec<usize>)> = None;
        for &k in &candidates {
            let gauge = solved[k].inverse();
            let agree: Vec<usize> =
                candidates.iter().copied().filter(|&j| size(&(gauge * solved[j]), j) <= self.config.consensus_m).collect();
            let cost: f64 = candidates.iter().map(|&j| size(&(gauge * solved[j]), j).min(self.config.consensus_m)).sum();
            if best.as_ref().is_none_or(|(count, c, _)| agree.len() > *count || (agree.len() == *count && cost < *c)) {
                best = Some((agree.len(), cost, agree));
            }
        }
        let anchored: Vec<usize> = candidates.iter().copied().filter(|&i| anchor[i]).collect();
        let group = match best {
            _ if !anchored.is_empty() => Some(anchored),
            Some((count, _, group)) if 2 * count > candidates.len() => Some(group),
            _ => None,
        };
        let gauge = match group {
            Some(group) => {
                // The group's mean heading and shift, undone about the group's centroid.
                let m = group.len() as f64;
                let theta = group.iter().map(|&j| solved[j].rotation.angle()).sum::<f64>() / m;
                let centroid = group.iter().map(|&j| centres[j]).sum::<Vector2<f64>>() / m;
                let turn = Correction { centre: centroid, shift: Vector2::zeros(), theta_rad: -theta }.isometry();
                let shift =
                    group.iter().map(|&j| ((turn * solved[j]) * Point2::from(centres[j])).coords - centres[j]).sum::<Vector2<f64>>() / m;
                Isometry2::new(-shift, 0.0) * turn
            }
            _ => Isometry2::identity(),
        };
        let max_theta = self.config.max_offset_deg.to_radians();
        for (i, id) in ids.iter().enumerate() {
            let r = self.robots.get_mut(id).expect("robot of the index");
            let t = gauge * solved[i];
            let mut shift = (t * Point2::from(r.centre)).coords - r.centre;
            if shift.norm() > self.config.max_offset_m {
                shift *= self.config.max_offset_m / shift.norm();
            }
            let theta = t.rotation.angle().clamp(-max_theta, max_theta);
            let finite = shift.iter().all(|v| v.is_finite()) && theta.is_finite();
            let correction =
                if observable[i] && finite { Correction { centre: r.centre, shift, theta_rad: theta } } else { Correction::none(r.centre) };
            r.estimate = OffsetEstimate {
                correction,
                observable: observable[i] && finite,
                pairs: weights[i],
                spread_m: spreads[i],
                anchor: anchor[i],
            };
            r.applied = correction.isometry();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    /// Workers walking about a 6 m square, seen by `robots`; robot `bad` sees them through
    /// a transform off by `off`. Returns the estimate after `secs` at 10 Hz.
    fn run(robots: usize, bad: Option<(usize, Isometry2<f64>)>, secs: usize) -> SiteCalibration {
        run_with(CalibrationConfig::default(), robots, bad, secs)
    }

    fn run_with(config: CalibrationConfig, robots: usize, bad: Option<(usize, Isometry2<f64>)>, secs: usize) -> SiteCalibration {
        let mut cal = SiteCalibration::new(config);
        let ids: Vec<Id> = (0..robots).map(|k| id(&format!("r{k}"))).collect();
        for (k, r) in ids.iter().enumerate() {
            cal.correction(r, Vector2::new(k as f64, 0.0));
        }
        for step in 0..secs * 10 {
            let t = step as f64 * 0.1;
            let stamp = (t * 1e9) as i64;
            let workers = [Vector2::new(3.0 * (t * 0.1).cos(), 3.0 * (t * 0.13).sin()), Vector2::new(2.0 + (t * 0.2).sin(), -2.0)];
            for w in workers {
                // Small independent noise per robot, deterministic.
                let seen: Vec<Vector2<f64>> = (0..robots)
                    .map(|k| {
                        let n = Vector2::new(((step * 7 + k * 13) % 11) as f64 - 5.0, ((step * 3 + k * 5) % 7) as f64 - 3.0) * 0.01;
                        let p = w + n;
                        match bad {
                            Some((b, off)) if b == k => (off * Point2::from(p)).coords,
                            _ => p,
                        }
                    })
                    .collect();
                for a in 0..robots {
                    for b in a + 1..robots {
                        cal.observe(&ids[a], seen[a], &ids[b], seen[b], stamp);
                    }
                }
            }
            cal.maybe_solve(stamp);
        }
        cal
    }

    #[test]
    fn one_robot_off_is_estimated_and_the_others_stay_put() {
        let off = Isometry2::new(Vector2::new(0.3, 0.0), 3f64.to_radians());
        let cal = run(4, Some((1, off)), 60);
        let bad = cal.estimate(&id("r1")).unwrap();
        assert!(bad.observable, "{bad:?}");
        // The correction undoes the offset on the workers' area.
        for p in [Vector2::new(0.0, 0.0), Vector2::new(3.0, -2.0), Vector2::new(-3.0, 3.0)] {
            let seen = (off * Point2::from(p)).coords;
            let err = (bad.correction.apply(seen) - p).norm();
            assert!(err < 0.05, "at {p:?}: {err}");
        }
        assert!((bad.correction.theta_rad + 3f64.to_radians()).abs() < 0.2f64.to_radians(), "{bad:?}");
        for k in [0, 2, 3] {
            let e = cal.estimate(&id(&format!("r{k}"))).unwrap();
            assert!(e.correction.shift.norm() < 0.02 && e.correction.theta_rad.abs() < 0.2f64.to_radians(), "r{k}: {e:?}");
        }
    }

    #[test]
    fn with_two_robots_the_correction_is_shared() {
        let off = Isometry2::new(Vector2::new(0.3, 0.0), 0.0);
        let cal = run(2, Some((1, off)), 60);
        let (a, b) = (cal.estimate(&id("r0")).unwrap(), cal.estimate(&id("r1")).unwrap());
        assert!(a.observable && b.observable);
        // Relative to each other they agree again; each took about half.
        let gap = (a.correction.apply(Vector2::new(1.0, 1.0)) - b.correction.apply((off * Point2::new(1.0, 1.0)).coords)).norm();
        assert!(gap < 0.03, "{gap}: {a:?} {b:?}");
        assert!((a.correction.shift.x - 0.15).abs() < 0.03 && (b.correction.shift.x + 0.15).abs() < 0.03, "{a:?} {b:?}");
    }

    #[test]
    fn with_two_robots_and_an_anchor_the_other_takes_the_whole_correction() {
        let off = Isometry2::new(Vector2::new(0.3, 0.0), 3f64.to_radians());
        let config = CalibrationConfig { anchors: vec!["r0".into()], ..CalibrationConfig::default() };
        let cal = run_with(config.clone(), 2, Some((1, off)), 60);
        let (anchor, bad) = (cal.estimate(&id("r0")).unwrap(), cal.estimate(&id("r1")).unwrap());
        assert!(anchor.observable && bad.observable);
        assert!(anchor.correction.shift.norm() < 0.02 && anchor.correction.theta_rad.abs() < 0.2f64.to_radians(), "{anchor:?}");
        for p in [Vector2::new(0.0, 0.0), Vector2::new(3.0, -2.0), Vector2::new(-3.0, 3.0)] {
            let err = (bad.correction.apply((off * Point2::from(p)).coords) - p).norm();
            assert!(err < 0.05, "at {p:?}: {err}");
        }
        // An anchor outvotes a majority: with r1 the anchor, the two others that agree are
        // corrected to it.
        let config = CalibrationConfig { anchors: vec!["r1".into()], ..CalibrationConfig::default() };
        let cal = run_with(config, 3, Some((1, off)), 60);
        assert!(cal.estimate(&id("r1")).unwrap().correction.shift.norm() < 0.02);
        assert!(cal.estimate(&id("r0")).unwrap().correction.shift.norm() > 0.2);
        let bad_id = CalibrationConfig { anchors: vec!["not an id!".into()], ..CalibrationConfig::default() };
        assert!(bad_id.validate().unwrap_err().contains("anchors"));
    }

    #[test]
    fn no_pairs_no_correction_and_the_bounds_hold() {
        let cal = run(1, None, 10);
        let e = cal.estimate(&id("r0")).unwrap();
        assert!(!e.observable);
        assert_eq!(e.correction.shift, Vector2::zeros());
        // Off by more than the bounds: the correction stops at them (or the pairs are
        // outliers and nothing is applied); it never exceeds them.
        let off = Isometry2::new(Vector2::new(0.8, 0.0), 8f64.to_radians());
        let cal = run(4, Some((1, off)), 30);
        let e = cal.estimate(&id("r1")).unwrap();
        assert!(e.correction.shift.norm() <= 0.5 + 1e-9 && e.correction.theta_rad.abs() <= 5f64.to_radians() + 1e-9, "{e:?}");
    }

    #[test]
    fn a_reset_forgets_and_bad_input_is_ignored() {
        let off = Isometry2::new(Vector2::new(0.3, 0.0), 0.0);
        let mut cal = run(3, Some((1, off)), 30);
        cal.observe(&id("r0"), Vector2::new(f64::NAN, 0.0), &id("r1"), Vector2::zeros(), 40_000_000_000);
        cal.observe(&id("r0"), Vector2::zeros(), &id("unknown"), Vector2::zeros(), 40_000_000_000);
        assert!(cal.estimate(&id("r1")).unwrap().observable);
        cal.reset(&id("r1"));
        assert!(cal.estimate(&id("r1")).is_none());
        let c = cal.correction(&id("r1"), Vector2::new(5.0, 5.0));
        assert_eq!(c, Correction::none(Vector2::new(5.0, 5.0)));
    }
}
