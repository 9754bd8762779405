//! `site-server eval`: the site's fusion measured against ground truth.
//!
//! N simulated robots walk the demo's scene (each its own walk, map frame and latency),
//! their pipelines run offline, and their frames, encoded as on the wire, go through the
//! server's own ingest and site fusion in the order they would arrive. The site's person
//! tracks, sampled once per scan period a little after the scans (`sample_delay_ms`) and
//! predicted to the scan's stamp, are scored against the simulator's workers in the site
//! frame with the perception's scorer (MOTA, IDF1, ID switches, coverage, position error,
//! MOT files for py-motmetrics), beside each robot's own scores, and counted for
//! duplicates: a worker with a site person track beyond his own (after the tracks are
//! matched one to one to the workers within the scorer's match threshold, a track left
//! over within it of him, nearest him).
//!
//! The robots' configured map-to-site transforms are their true ones plus a small
//! calibration error drawn per robot (`calibration_error_m`, `calibration_error_deg`);
//! one robot can be given a larger one (`bad_robot`).

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Isometry2, Point2};
use serde::Serialize;
use sitetrack_perception::{Mode, PlanarPose, TrackReport};
use sitetrack_proto::{Id, Label, keys};
use sitetrack_sim::{Experiment, MachineTruth, ModeRun, SceneSpec, ScoreConfig, Scores, TruthFrame, WorkerTruth};
use sitetrack_site::{CalibrationConfig, Ingest, IngestSetup, Metrics, ResumeState, SiteFusionConfig};

use crate::demo::{self, DemoOptions};

/// What to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteEvalOptions {
    /// Simulated robots (1..=32).
    pub robots: usize,
    /// Simulated seconds.
    pub duration_secs: f64,
    /// Scene seed (the workers' walks; each robot's walk has its own seed).
    pub seed: u64,
    /// What the robots see.
    pub scene: SceneSpec,
    /// The site's fusion settings.
    pub fusion: SiteFusionConfig,
    /// The online offset estimate's settings.
    pub calibration: CalibrationConfig,
    /// Largest calibration error of a robot's configured map-to-site transform, metres
    /// (drawn uniformly per robot and axis).
    pub calibration_error_m: f64,
    /// Largest calibration error of its heading, degrees.
    pub calibration_error_deg: f64,
    /// Robot 1's transform off by this much instead (metres, degrees).
    pub bad_robot: Option<(f64, f64)>,
    /// Each robot's network latency lies in this range, ms (drawn per robot; every frame
    /// adds up to a quarter of it again as jitter).
    pub latency_ms: (f64, f64),
    /// The site is sampled this long after each scan's stamp, ms.
    pub sample_delay_ms: f64,
    /// The robots' pipeline instead of robot-agent's defaults (its grid still placed over
    /// the scene).
    pub pipeline: Option<sitetrack_perception::PipelineConfig>,
}

impl Default for SiteEvalOptions {
    fn default() -> Self {
        Self {
            robots: 2,
            duration_secs: 60.0,
            seed: 7,
            scene: SceneSpec::default(),
            fusion: SiteFusionConfig::default(),
            calibration: CalibrationConfig::default(),
            calibration_error_m: 0.05,
            calibration_error_deg: 0.5,
            bad_robot: None,
            latency_ms: (20.0, 150.0),
            sample_delay_ms: 250.0,
            pipeline: None,
        }
    }
}

/// A run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SiteEvalReport {
    /// Robots.
    pub robots: usize,
    /// Scene seed.
    pub seed: u64,
    /// The site's person tracks against the workers any robot sees.
    pub site: Scores,
    /// Worker-seconds in which a worker had two or more site person tracks within 1 m.
    pub duplicate_worker_seconds: f64,
    /// Their share of the worker-seconds any robot saw.
    pub duplicate_share: f64,
    /// Each robot's own tracks against the workers it sees (its map frame).
    pub per_robot: Vec<Scores>,
    /// Each robot's tracks alone, put in the site frame through its configured transform
    /// as the server does, against the site's workers (`--out`: `mot/robot-K.txt`).
    pub per_robot_on_site: Vec<Scores>,
    /// The best single robot's coverage, MOTA, IDF1 and (lowest) position error, each
    /// against the workers it sees.
    pub best_robot: BestRobot,
    /// The same, each robot's tracks in the site frame against the site's workers (those
    /// any robot sees): what the site would show with that robot alone.
    pub best_robot_on_site: BestRobot,
    /// The site scored on one robot's view (the workers that robot sees; site tracks on
    /// the others are not counted), beside that robot's own figures: figure by figure,
    /// the view of the robot best in that figure, so each compares with `best_robot`.
    pub site_on_best_view: BestRobot,
    /// Figure by figure, the share of the robots whose own figure the site's on that
    /// robot's view matches or beats (position error: is at most). The best robot is the
    /// best of N draws: where two workers pass too close for anyone to tell them apart,
    /// each robot keeps or swaps their identities by chance and one of 32 is nearly
    /// always right; this says against how many of them the site holds.
    pub site_at_least_robots: RobotShares,
    /// The site's position error beside the best robot's on the worker-frames both cover.
    pub position_error_vs_best: SharedError,
    /// Each robot's online offset estimate against the truth (its configured transform's
    /// error).
    pub offsets: Vec<OffsetReport>,
    /// Frames the ingest refused.
    pub frames_rejected: u64,
    /// Frames the ingest took.
    pub frames_accepted: u64,
}

/// The best of the robots, figure by figure.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct BestRobot {
    /// Highest coverage of a robot.
    pub coverage: f64,
    /// Highest MOTA.
    pub mota: f64,
    /// Highest IDF1.
    pub idf1: f64,
    /// Lowest mean position error, metres.
    pub mean_position_error_m: f64,
}

/// Figure by figure, a share of the robots in `[0, 1]`.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RobotShares {
    /// Of coverage.
    pub coverage: f64,
    /// Of MOTA.
    pub mota: f64,
    /// Of IDF1.
    pub idf1: f64,
    /// Of mean position error (the site's at most the robot's), over the robots that
    /// covered someone.
    pub position_error: f64,
}

/// A small deterministic generator (splitmix64) for the per-robot draws.
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[-a, a]`.
    fn symmetric(&mut self, a: f64) -> f64 {
        (2.0 * self.next() - 1.0) * a
    }
}

/// One robot's run: its experiment (truth and tracks in its map frame), where its map
/// really is in the site, and what the server is told.
struct RobotRun {
    id: Id,
    exp: Experiment,
    site_from_map: Isometry2<f64>,
    configured: PlanarPose,
    latency_ms: f64,
}

fn to_site(t: &Isometry2<f64>, x: f64, y: f64) -> (f64, f64) {
    let p = t * Point2::new(x, y);
    (p.x, p.y)
}

/// One run of [`run`]: the report, and what its MOT files are written from.
#[derive(Debug)]
pub struct SiteEvalRun {
    /// The figures.
    pub report: SiteEvalReport,
    /// The workers any robot sees, in the site frame.
    pub site_truth: Experiment,
    /// The site's person tracks.
    pub site: ModeRun,
    /// Each robot's tracks alone in the site frame (`per_robot_on_site`).
    pub robots_on_site: Vec<ModeRun>,
}

/// Runs the evaluation.
pub fn run(o: &SiteEvalOptions) -> anyhow::Result<SiteEvalRun> {
    anyhow::ensure!((1..=32).contains(&o.robots), "robots must be 1..=32");
    anyhow::ensure!(o.duration_secs.is_finite() && o.duration_secs > 0.0, "duration must be > 0");
    let demo_options =
        DemoOptions { robots: o.robots, seed: o.seed, duration_secs: o.duration_secs, scene: o.scene.clone(), ..DemoOptions::default() };
    let site = Id::parse(&demo_options.site_id).ok_or_else(|| anyhow::anyhow!("bad site id"))?;
    let mut draws = Draws(o.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5EED);
    let mut runs = Vec::new();
    for k in 1..=o.robots {
        let agent = demo::agent_config_with(&demo_options, k, o.pipeline.clone().unwrap_or_default());
        let sitetrack_agent_sim = match &agent.source {
            robot_agent::SourceConfig::Sim { sim, .. } => (**sim).clone(),
            _ => anyhow::bail!("the demo's robots are simulated"),
        };
        let (true_pose, _, _) = demo::placement(k);
        let variants = [("fusion".to_string(), agent.pipeline.clone())];
        let mut exp = sitetrack_sim::run_variants(&sitetrack_agent_sim, &agent.pipeline.camera, &variants)?;
        let site_from_map = true_pose.isometry2();
        // The scorer wants the poster in the map frame, as the truth.
        let map_poster = site_from_map.inverse() * Point2::new(exp.poster[0], exp.poster[1]);
        exp.poster = [map_poster.x, map_poster.y];
        let (ex, ey, eyaw) = match (k, o.bad_robot) {
            (1, Some((m, deg))) => (m, 0.0, deg),
            _ => (draws.symmetric(o.calibration_error_m), draws.symmetric(o.calibration_error_m), draws.symmetric(o.calibration_error_deg)),
        };
        let configured = PlanarPose { x_m: true_pose.x_m + ex, y_m: true_pose.y_m + ey, yaw_deg: true_pose.yaw_deg + eyaw };
        let latency_ms = o.latency_ms.0 + draws.next() * (o.latency_ms.1 - o.latency_ms.0).max(0.0);
        let id = Id::parse(&demo::robot_id(k)).ok_or_else(|| anyhow::anyhow!("bad robot id"))?;
        runs.push(RobotRun { id, exp, site_from_map, configured, latency_ms });
    }

    // Every robot's frames, as the wire carries them, in the order they arrive.
    let mut arrivals: Vec<(i64, usize, usize)> = Vec::new();
    for (r, run) in runs.iter().enumerate() {
        for (i, t) in run.exp.truth.iter().enumerate() {
            let ms = run.latency_ms * (1.0 + 0.25 * draws.next());
            arrivals.push((t.stamp_ns + (ms * 1e6) as i64, r, i));
        }
    }
    arrivals.sort();
    let transforms = runs.iter().map(|r| (r.id.clone(), r.configured.isometry2())).collect();
    let setup = IngestSetup {
        site: site.clone(),
        transforms,
        accept_unknown: false,
        ingest: Default::default(),
        fusion: o.fusion.clone(),
        calibration: o.calibration.clone(),
    };
    let mut ingest = Ingest::new(&setup, &ResumeState::default(), Arc::new(Metrics::default()));

    let reference = &runs[0].exp.truth;
    let delay_ns = (o.sample_delay_ms * 1e6) as i64;
    let mut site_truth = Vec::with_capacity(reference.len());
    let mut site_tracks: Vec<Vec<TrackReport>> = Vec::with_capacity(reference.len());
    let (mut accepted, mut rejected) = (0u64, 0u64);
    let mut next = arrivals.iter().peekable();
    for (i, t) in reference.iter().enumerate() {
        let sample_ns = t.stamp_ns + delay_ns;
        while let Some(&&(arrival_ns, r, f)) = next.peek() {
            if arrival_ns > sample_ns {
                break;
            }
            next.next();
            let run = &runs[r];
            let truth = &run.exp.truth[f];
            let pose = nalgebra::Isometry3::translation(truth.robot_estimated[0], truth.robot_estimated[1], 0.0);
            let identity = robot_agent::Identity { site: site.clone(), robot: run.id.clone(), map_frame_id: format!("map-{}", r + 1) };
            let frame = robot_agent::to_wire(&identity, 1, f as u64, truth.stamp_ns, &pose, &run.exp.runs[0].tracks[f]);
            match ingest.frame(&keys::tracks(&site, &run.id), &frame.encode(), arrival_ns) {
                Ok(_) => accepted += 1,
                Err(_) => rejected += 1,
            }
        }
        ingest.tick(sample_ns);
        site_truth.push(site_truth_frame(&runs, i, t, None));
        let dt = |stamp: i64| (t.stamp_ns - stamp) as f64 * 1e-9;
        site_tracks.push(
            ingest
                .tracks()
                .into_iter()
                .filter(|s| s.label == Label::Person)
                .map(|s| TrackReport {
                    id: s.id,
                    label: s.label,
                    confidence: s.confidence,
                    x: s.position.x + s.velocity.x * dt(s.stamp_ns),
                    y: s.position.y + s.velocity.y * dt(s.stamp_ns),
                    vx: s.velocity.x,
                    vy: s.velocity.y,
                    half_width: s.half_width,
                    state: s.state,
                    life: 0,
                    covariance: [s.covariance[(0, 0)], s.covariance[(0, 1)], s.covariance[(1, 0)], s.covariance[(1, 1)]],
                    lidar: true,
                    camera: false,
                })
                .collect(),
        );
    }
    let first = &runs[0];
    let site_poster = first.site_from_map * Point2::new(first.exp.poster[0], first.exp.poster[1]);
    let site_exp = Experiment {
        sim: first.exp.sim.clone(),
        truth: site_truth,
        poster: [site_poster.x, site_poster.y],
        corridor: first.exp.corridor.clone(),
        runs: Vec::new(),
    };
    let site_run = ModeRun { name: "site".into(), mode: Mode::Fusion, tracks: site_tracks, ..ModeRun::default() };
    let cfg = ScoreConfig::default();
    let site_scores = sitetrack_sim::score(&site_exp, &site_run, &cfg);
    let per_robot: Vec<Scores> = runs.iter().map(|r| sitetrack_sim::score(&r.exp, &r.exp.runs[0], &cfg)).collect();
    // Each robot alone, its tracks put in the site frame as the server does, against the
    // same workers as the site (those any robot sees).
    let robots_on_site: Vec<ModeRun> = runs
        .iter()
        .map(|r| {
            let site_from_map = r.configured.isometry2();
            let tracks = r.exp.runs[0]
                .tracks
                .iter()
                .map(|frame| {
                    frame
                        .iter()
                        .map(|t| {
                            let (x, y) = to_site(&site_from_map, t.x, t.y);
                            TrackReport { x, y, ..*t }
                        })
                        .collect()
                })
                .collect();
            ModeRun { name: r.id.to_string(), mode: Mode::Fusion, tracks, ..ModeRun::default() }
        })
        .collect();
    let alone_on_site: Vec<Scores> = robots_on_site.iter().map(|run| sitetrack_sim::score(&site_exp, run, &cfg)).collect();
    let best_robot = best(&per_robot);
    let shared = shared_position_errors(&site_exp, &site_run, &runs, cfg.match_threshold_m);
    let best_on_site = best(&alone_on_site);
    let on_views: Vec<Scores> = (0..runs.len())
        .map(|k| {
            let view = Experiment {
                truth: reference.iter().enumerate().map(|(i, t)| site_truth_frame(&runs, i, t, Some(k))).collect(),
                ..site_exp.clone()
            };
            sitetrack_sim::score(&view, &site_run, &cfg)
        })
        .collect();
    let site_on_best_view = on_best_view(&per_robot, &on_views);
    let site_at_least_robots = at_least_robots(&per_robot, &on_views);
    let (dup_frames, seen_frames) = duplicates(&site_exp, &site_run, cfg.match_threshold_m);
    let frame_s = o.duration_secs / site_exp.truth.len().max(1) as f64;
    let report = SiteEvalReport {
        robots: o.robots,
        seed: o.seed,
        site: site_scores,
        duplicate_worker_seconds: dup_frames as f64 * frame_s,
        duplicate_share: if seen_frames > 0 { dup_frames as f64 / seen_frames as f64 } else { 0.0 },
        per_robot,
        best_robot,
        best_robot_on_site: best_on_site,
        per_robot_on_site: alone_on_site,
        site_on_best_view,
        site_at_least_robots,
        position_error_vs_best: shared,
        offsets: offset_reports(&ingest, &runs),
        frames_rejected: rejected,
        frames_accepted: accepted,
    };
    Ok(SiteEvalRun { report, site_truth: site_exp, site: site_run, robots_on_site })
}

/// A robot's online offset estimate at the end of the run, against the truth.
#[derive(Debug, Clone, Default, Serialize)]
pub struct OffsetReport {
    /// The robot (1-based).
    pub robot: usize,
    /// The estimate is observable (and applied).
    pub observable: bool,
    /// The correction's shift where the robot started, metres.
    pub shift_m: [f64; 2],
    /// Its heading correction, degrees.
    pub heading_deg: f64,
    /// How far the configured transform was off where the robot started (the correction
    /// it needed), metres...
    pub needed_m: f64,
    /// ...and in heading, degrees.
    pub needed_deg: f64,
    /// What is left after the correction (none until observable): the largest position
    /// error over points within 5 m of where it started, metres...
    pub error_m: f64,
    /// ...and the heading error, degrees.
    pub error_deg: f64,
}

/// Each robot's offset estimate against the correction it needed.
fn offset_reports(ingest: &Ingest, runs: &[RobotRun]) -> Vec<OffsetReport> {
    let views = ingest.robots();
    runs.iter()
        .enumerate()
        .map(|(k, r)| {
            let configured = r.configured.isometry2();
            // Prior site frame -> true site frame.
            let needed = r.site_from_map * configured.inverse();
            // No estimate, or one not yet observable: nothing is applied.
            let est = views.iter().find(|v| v.robot_id == r.id).and_then(|v| v.offset);
            let applied = est.filter(|e| e.observable).map_or(Isometry2::identity(), |e| e.correction.isometry());
            let c = est.map_or_else(|| r.configured.isometry2().translation.vector, |e| e.correction.centre);
            let probes = [(0.0, 0.0), (5.0, 0.0), (-5.0, 0.0), (0.0, 5.0), (0.0, -5.0)];
            let moved = |t: &Isometry2<f64>, dx: f64, dy: f64| t * Point2::new(c.x + dx, c.y + dy);
            let error_m = probes.iter().map(|&(dx, dy)| (moved(&applied, dx, dy) - moved(&needed, dx, dy)).norm()).fold(0.0, f64::max);
            let wrap = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            OffsetReport {
                robot: k + 1,
                observable: est.is_some_and(|e| e.observable),
                shift_m: est.map_or([0.0; 2], |e| [e.correction.shift.x, e.correction.shift.y]),
                heading_deg: est.map_or(0.0, |e| e.correction.theta_rad.to_degrees()),
                needed_m: (moved(&needed, 0.0, 0.0).coords - c).norm(),
                needed_deg: needed.rotation.angle().to_degrees(),
                error_m,
                error_deg: wrap(applied.rotation.angle() - needed.rotation.angle()).to_degrees().abs(),
            }
        })
        .collect()
}

/// Position errors of the site and of one robot alone on the worker-frames both cover.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SharedError {
    /// The robot (1-based), the one whose error on its shared frames is lowest.
    pub robot: usize,
    /// Worker-frames both cover.
    pub worker_frames: u64,
    /// The site's mean position error on them, metres.
    pub site_m: f64,
    /// The robot's, its tracks put in the site frame with its configured transform.
    pub robot_m: f64,
}

/// For each robot, the worker-frames (visible workers) where both the site and the robot
/// alone have a person track within `radius_m` (the nearest counts), and both mean errors
/// there; the robot with the lowest own error (over at least a tenth of the frames the
/// most-covering robot shares) is reported.
fn shared_position_errors(exp: &Experiment, site: &ModeRun, runs: &[RobotRun], radius_m: f64) -> SharedError {
    let nearest = |tracks: &[TrackReport], x: f64, y: f64, tf: Option<&Isometry2<f64>>| {
        tracks
            .iter()
            .filter(|t| sitetrack_sim::is_person_estimate(Mode::Fusion, t))
            .map(|t| {
                let (tx, ty) = tf.map_or((t.x, t.y), |tf| to_site(tf, t.x, t.y));
                (tx - x).hypot(ty - y)
            })
            .filter(|d| *d <= radius_m)
            .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.min(d))))
    };
    let per: Vec<SharedError> = runs
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let tf = r.configured.isometry2();
            let (mut n, mut se, mut re) = (0u64, 0.0, 0.0);
            for (i, truth) in exp.truth.iter().enumerate() {
                let (Some(st), Some(rt)) = (site.tracks.get(i), r.exp.runs[0].tracks.get(i)) else { continue };
                for w in truth.workers.iter().filter(|w| w.visible) {
                    if let (Some(a), Some(b)) = (nearest(st, w.x, w.y, None), nearest(rt, w.x, w.y, Some(&tf))) {
                        n += 1;
                        se += a;
                        re += b;
                    }
                }
            }
            let m = n.max(1) as f64;
            SharedError { robot: k + 1, worker_frames: n, site_m: se / m, robot_m: re / m }
        })
        .collect();
    let most = per.iter().map(|s| s.worker_frames).max().unwrap_or(0);
    per.into_iter()
        .filter(|s| s.worker_frames * 10 >= most && s.worker_frames > 0)
        .min_by(|a, b| a.robot_m.total_cmp(&b.robot_m))
        .unwrap_or_default()
}

/// The best of `scores`, figure by figure.
fn best(scores: &[Scores]) -> BestRobot {
    BestRobot {
        coverage: scores.iter().map(|s| s.coverage).fold(0.0, f64::max),
        mota: scores.iter().map(|s| s.mota).fold(f64::NEG_INFINITY, f64::max),
        idf1: scores.iter().map(|s| s.idf1).fold(0.0, f64::max),
        mean_position_error_m: scores.iter().map(|s| s.mean_position_error_m).filter(|e| *e > 0.0).fold(f64::INFINITY, f64::min),
    }
}

/// Figure by figure, the share of robots `k` whose own figure (`own[k]`) the site's on
/// their view (`on_views[k]`) matches or beats; a robot with no position error (it
/// covered nobody) is not counted in that figure.
fn at_least_robots(own: &[Scores], on_views: &[Scores]) -> RobotShares {
    let share = |key: fn(&Scores) -> f64, lowest: bool| {
        let counted: Vec<usize> = (0..own.len().min(on_views.len())).filter(|&k| !lowest || key(&own[k]) > 0.0).collect();
        let held = counted.iter().filter(|&&k| if lowest { key(&on_views[k]) <= key(&own[k]) } else { key(&on_views[k]) >= key(&own[k]) });
        if counted.is_empty() { 0.0 } else { held.count() as f64 / counted.len() as f64 }
    };
    RobotShares {
        coverage: share(|s| s.coverage, false),
        mota: share(|s| s.mota, false),
        idf1: share(|s| s.idf1, false),
        position_error: share(|s| s.mean_position_error_m, true),
    }
}

/// Figure by figure, the site's (`on_views[k]`: on robot `k`'s view) on the view of the
/// robot whose own figure (`own[k]`) is best.
fn on_best_view(own: &[Scores], on_views: &[Scores]) -> BestRobot {
    let of = |key: fn(&Scores) -> f64, lowest: bool| {
        let k = (0..own.len())
            .filter(|&k| !lowest || key(&own[k]) > 0.0)
            .max_by(|&a, &b| if lowest { key(&own[b]).total_cmp(&key(&own[a])) } else { key(&own[a]).total_cmp(&key(&own[b])) });
        k.map_or(0.0, |k| key(&on_views[k]))
    };
    BestRobot {
        coverage: of(|s| s.coverage, false),
        mota: of(|s| s.mota, false),
        idf1: of(|s| s.idf1, false),
        mean_position_error_m: of(|s| s.mean_position_error_m, true),
    }
}

/// The workers and machines of frame `i` in the site frame; a worker is visible when any
/// robot sees him (`view`: when robot `view` does).
fn site_truth_frame(runs: &[RobotRun], i: usize, reference: &TruthFrame, view: Option<usize>) -> TruthFrame {
    let first = &runs[0];
    let workers = reference
        .workers
        .iter()
        .map(|w| {
            let (x, y) = to_site(&first.site_from_map, w.x, w.y);
            let sees = |r: &RobotRun| r.exp.truth.get(i).is_some_and(|t| t.workers.iter().any(|o| o.id == w.id && o.visible));
            let visible = match view {
                Some(k) => sees(&runs[k]),
                None => runs.iter().any(sees),
            };
            WorkerTruth { x, y, visible, ..*w }
        })
        .collect();
    let yaw = first.site_from_map.rotation.angle();
    let machines = reference
        .machines
        .iter()
        .map(|m| {
            let (x, y) = to_site(&first.site_from_map, m.x, m.y);
            MachineTruth { x, y, heading_rad: m.heading_rad + yaw, ..*m }
        })
        .collect();
    // The robot's distance error means nothing for the site: both ends at the origin.
    TruthFrame {
        index: reference.index,
        stamp_ns: reference.stamp_ns,
        robot_estimated: [0.0; 2],
        robot_true: [0.0; 2],
        workers,
        machines,
        true_map_from_lidar: reference.true_map_from_lidar,
    }
}

/// Worker-frames with two or more person tracks within `radius_m` of a visible worker,
/// and visible worker-frames.
fn duplicates(exp: &Experiment, run: &ModeRun, radius_m: f64) -> (u64, u64) {
    let (mut dup, mut seen) = (0u64, 0u64);
    for (truth, tracks) in exp.truth.iter().zip(&run.tracks) {
        let (d, s) = duplicated(&truth.workers, tracks, radius_m);
        dup += d;
        seen += s;
    }
    (dup, seen)
}

/// One frame of [`duplicates`]: visible workers with a track beyond their own, and
/// visible workers. The tracks are first matched one to one to the workers (hidden ones
/// too) within `radius_m`, as many pairs as possible at the least total distance (as MOTA
/// matches them); a track left over that lies within `radius_m` of a visible worker, and
/// nearer him than any other worker, is a second track of his. Two workers side by side,
/// each with his own track, are not duplicated even where one track sits nearer the
/// other worker (a track pulled toward his neighbour is a position error, not a second
/// track); a third track beside them is.
fn duplicated(workers: &[WorkerTruth], tracks: &[TrackReport], radius_m: f64) -> (u64, u64) {
    let distance = |t: &TrackReport, w: &WorkerTruth| (t.x - w.x).hypot(t.y - w.y);
    let mut costs = sitetrack_perception::CostMatrix::new(tracks.len(), workers.len());
    for (i, t) in tracks.iter().enumerate() {
        for (k, w) in workers.iter().enumerate() {
            let d = distance(t, w);
            if d <= radius_m {
                costs.set(i, k, d);
            }
        }
    }
    let mut matched = vec![false; tracks.len()];
    for (i, _) in sitetrack_perception::solve_assignment(&costs) {
        matched[i] = true;
    }
    let mut duplicated = vec![false; workers.len()];
    for (t, _) in tracks.iter().zip(&matched).filter(|(_, m)| !**m) {
        let nearest = (0..workers.len()).min_by(|&a, &b| distance(t, &workers[a]).total_cmp(&distance(t, &workers[b])));
        if let Some(k) = nearest
            && workers[k].visible
            && distance(t, &workers[k]) <= radius_m
        {
            duplicated[k] = true;
        }
    }
    (duplicated.iter().filter(|d| **d).count() as u64, workers.iter().filter(|w| w.visible).count() as u64)
}

/// A figure of a report, by name.
type Figure = (&'static str, fn(&SiteEvalReport) -> f64);

/// Mean, standard deviation, min and max of the named figures over several reports.
pub fn summarise(reports: &[SiteEvalReport]) -> BTreeMap<String, [f64; 4]> {
    let figures: [Figure; 28] = [
        ("site_coverage", |r| r.site.coverage),
        ("site_mota", |r| r.site.mota),
        ("site_idf1", |r| r.site.idf1),
        ("site_id_switches", |r| r.site.id_switches as f64),
        ("site_position_error_m", |r| r.site.mean_position_error_m),
        ("site_person_tracks", |r| r.site.person_tracks as f64),
        ("duplicate_share", |r| r.duplicate_share),
        ("best_robot_coverage", |r| r.best_robot.coverage),
        ("best_robot_mota", |r| r.best_robot.mota),
        ("best_robot_idf1", |r| r.best_robot.idf1),
        ("best_robot_position_error_m", |r| r.best_robot.mean_position_error_m),
        ("site_on_best_view_coverage", |r| r.site_on_best_view.coverage),
        ("site_on_best_view_mota", |r| r.site_on_best_view.mota),
        ("site_on_best_view_idf1", |r| r.site_on_best_view.idf1),
        ("site_on_best_view_position_error_m", |r| r.site_on_best_view.mean_position_error_m),
        ("site_at_least_robots_coverage", |r| r.site_at_least_robots.coverage),
        ("site_at_least_robots_mota", |r| r.site_at_least_robots.mota),
        ("site_at_least_robots_idf1", |r| r.site_at_least_robots.idf1),
        ("site_at_least_robots_position_error", |r| r.site_at_least_robots.position_error),
        ("best_alone_on_site_coverage", |r| r.best_robot_on_site.coverage),
        ("best_alone_on_site_mota", |r| r.best_robot_on_site.mota),
        ("best_alone_on_site_idf1", |r| r.best_robot_on_site.idf1),
        ("best_alone_on_site_position_error_m", |r| r.best_robot_on_site.mean_position_error_m),
        ("shared_frames_site_position_error_m", |r| r.position_error_vs_best.site_m),
        ("shared_frames_best_robot_position_error_m", |r| r.position_error_vs_best.robot_m),
        ("robot1_offset_needed_m", |r| r.offsets.first().map_or(0.0, |o| o.needed_m)),
        ("robot1_offset_error_m", |r| r.offsets.first().map_or(0.0, |o| o.error_m)),
        ("robot1_offset_error_deg", |r| r.offsets.first().map_or(0.0, |o| o.error_deg)),
    ];
    figures
        .iter()
        .map(|(name, f)| {
            let v: Vec<f64> = reports.iter().map(f).collect();
            let n = v.len().max(1) as f64;
            let mean = v.iter().sum::<f64>() / n;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            let min = v.iter().copied().fold(f64::INFINITY, f64::min);
            let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (name.to_string(), [mean, sd, min, max])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_proto::MotionState;

    fn track(id: u64, x: f64, y: f64) -> TrackReport {
        TrackReport {
            id,
            label: Label::Person,
            confidence: 1.0,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            half_width: 0.2,
            state: MotionState::Stationary,
            life: 10,
            covariance: [0.01, 0.0, 0.0, 0.01],
            lidar: true,
            camera: true,
        }
    }

    fn worker(id: u32, x: f64, y: f64, visible: bool) -> WorkerTruth {
        WorkerTruth { id, x, y, moving: false, visible }
    }

    #[test]
    fn the_site_is_ranked_against_each_robot_on_that_robots_view() {
        let scores = |idf1: f64, coverage: f64, error: f64| Scores { idf1, coverage, mean_position_error_m: error, ..Scores::default() };
        // Four robots; the site on their views: above robot 1, level with robot 2, under
        // robots 3 and 4 in IDF1. Robot 4 covered nobody: no position error to beat.
        let own = [scores(0.70, 0.9, 0.10), scores(0.90, 0.9, 0.08), scores(0.99, 1.0, 0.05), scores(0.98, 0.0, 0.0)];
        let site = [scores(0.95, 0.95, 0.07), scores(0.90, 0.95, 0.07), scores(0.95, 0.95, 0.07), scores(0.95, 0.95, 0.0)];
        let share = at_least_robots(&own, &site);
        assert_eq!(share.idf1, 0.5);
        assert_eq!(share.coverage, 0.75);
        // Position error: the site is at most robots 1 and 2's, above robot 3's.
        assert!((share.position_error - 2.0 / 3.0).abs() < 1e-12);
        // The best robot's IDF1 (0.99) is above the site's on its view: one of four.
        assert!(on_best_view(&own, &site).idf1 < best(&own).idf1);
        assert_eq!(at_least_robots(&[], &[]).idf1, 0.0);
    }

    #[test]
    fn a_worker_beside_another_is_not_a_duplicate_but_two_tracks_on_one_are() {
        // Two workers 0.7 m apart, each with his own track: no duplicate, though each has
        // both tracks within 1 m.
        let workers = [worker(1, 0.0, 0.0, true), worker(2, 0.0, 0.7, true)];
        assert_eq!(duplicated(&workers, &[track(1, 0.05, 0.0), track(2, 0.0, 0.72)], 1.0), (0, 2));
        // A second track on worker 1, 0.3 m off him: one duplicated worker.
        let three = [track(1, 0.05, 0.0), track(2, 0.0, 0.72), track(3, -0.3, -0.1)];
        assert_eq!(duplicated(&workers, &three, 1.0), (1, 2));
        // A hidden worker is not counted, and owns the tracks nearest him.
        let hidden = [worker(1, 0.0, 0.0, true), worker(2, 0.0, 0.7, false)];
        assert_eq!(duplicated(&hidden, &[track(1, 0.05, 0.0), track(2, 0.0, 0.72)], 1.0), (0, 1));
        // Two workers 0.55 m apart, worker 2's track pulled 0.3 m toward worker 1 (it lies
        // nearer him): each still has one track, no duplicate.
        let close = [worker(1, 0.0, 0.0, true), worker(2, 0.0, 0.55, true)];
        assert_eq!(duplicated(&close, &[track(1, 0.0, 0.02), track(2, 0.0, 0.25)], 0.5), (0, 2));
        // ... but with a third track there, one of them has two.
        assert_eq!(duplicated(&close, &[track(1, 0.0, 0.02), track(2, 0.0, 0.25), track(3, 0.1, 0.6)], 0.5), (1, 2));
        // Two tracks on worker 1, neither within the radius of worker 2: worker 1 has two.
        assert_eq!(duplicated(&close, &[track(1, 0.0, 0.0), track(2, 0.1, -0.2)], 0.5), (1, 2));
        // No worker: nothing.
        assert_eq!(duplicated(&[], &[track(1, 0.0, 0.0)], 1.0), (0, 0));
    }
}
