//! The paper's experiment, scored against ground truth (paper §IV-B).
//!
//! [`run`] drives one simulated run through a LiDAR-only and a fusion pipeline fed the
//! very same frames, and [`score`] computes per mode: the number of human position
//! estimates and the mean robot–human distance error (the paper's Figs. 7 and 8), plus
//! coverage, CLEAR-MOT MOTA/MOTP, IDF1, ID switches and false person tracks.
//!
//! What counts as a person estimate: in fusion mode a reported track labelled `person`;
//! in LiDAR-only mode there are no labels, and as in the paper every reported track is
//! taken for a person. Ground truth is every worker in LiDAR range and line of sight of
//! the robot; an estimate matched to a worker that is out of sight is neither a hit nor a
//! false positive (a "don't care" region, as in MOTChallenge).

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;

use serde::Serialize;

use nalgebra::Isometry3;
use sitetrack_perception::{
    CameraConfig, ConfigError, CostMatrix, Counters, Label, Mode, Pipeline, PipelineConfig, SafetyConfig, SafetyLevel, SafetyOutput,
    TrackReport, footprint_gap, solve_assignment,
};

use crate::sim::{MachineTruth, SimConfig, Simulator, WorkerTruth};

/// Matching thresholds of the scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScoreConfig {
    /// Estimate <-> worker match distance for MOTA, IDF1 and distance error, metres.
    pub match_threshold_m: f64,
    /// A worker-frame is covered when a person estimate is this close, metres.
    pub coverage_threshold_m: f64,
    /// A person estimate this close to the poster and not to a worker counts against it;
    /// a person track this close to the poster or to a machine's footprint for
    /// `on_object_min_s` is a person track on it (DESIGN.md §4), metres.
    pub poster_radius_m: f64,
    /// How long a person track must stay on the poster or a machine to count, seconds.
    pub on_object_min_s: f64,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        Self { match_threshold_m: 1.0, coverage_threshold_m: 0.5, poster_radius_m: 1.0, on_object_min_s: 1.0 }
    }
}

/// Truth of one frame, kept for scoring.
#[derive(Debug, Clone)]
pub struct TruthFrame {
    /// Frame number from 0.
    pub index: u32,
    /// The scan's stamp, ns.
    pub stamp_ns: i64,
    /// Estimated and true LiDAR position (x, y).
    pub robot_estimated: [f64; 2],
    /// The robot's true position in the map frame.
    pub robot_true: [f64; 2],
    /// The workers' true positions.
    pub workers: Vec<WorkerTruth>,
    /// The machines' true footprints.
    pub machines: Vec<MachineTruth>,
    /// The true LiDAR pose in the map frame (the safety output's truth).
    pub true_map_from_lidar: Isometry3<f64>,
}

/// One mode's output over the run.
#[derive(Debug, Clone, Default)]
pub struct ModeRun {
    /// Key of this run in reports (`lidar_only`, `fusion`, ...).
    pub name: String,
    /// The mode the run's pipeline was in.
    pub mode: Mode,
    /// Reported tracks per frame (same indexing as the truth).
    pub tracks: Vec<Vec<TrackReport>>,
    /// The pipeline's counters at the end.
    pub counters: Counters,
    /// Frames the pipeline rejected.
    pub rejected_frames: u64,
    /// The safety output per frame (same indexing as the truth; empty: not scored).
    pub safety: Vec<SafetyOutput>,
    /// The safety configuration the run used.
    pub safety_config: SafetyConfig,
}

/// A whole experiment.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The simulation that made the frames.
    pub sim: SimConfig,
    /// Ground truth per frame.
    pub truth: Vec<TruthFrame>,
    /// The poster's position (the image false positive), map frame.
    pub poster: [f64; 2],
    /// Centre line of the corridor, for the figures.
    pub corridor: Vec<[f64; 2]>,
    /// One run per variant.
    pub runs: Vec<ModeRun>,
}

/// Runs the simulated experiment once through both modes (`lidar_only`, `fusion`).
pub fn run_experiment(sim_config: &SimConfig, pipeline_config: &PipelineConfig) -> Result<Experiment, ConfigError> {
    let variants = [Mode::LidarOnly, Mode::Fusion].map(|mode| (mode.key().to_string(), PipelineConfig { mode, ..pipeline_config.clone() }));
    run_variants(sim_config, &pipeline_config.camera, &variants)
}

/// Runs the simulated experiment once through each named pipeline configuration, all
/// fed the very same frames. The simulator's camera model is `camera`.
pub fn run_variants(
    sim_config: &SimConfig,
    camera: &CameraConfig,
    variants: &[(String, PipelineConfig)],
) -> Result<Experiment, ConfigError> {
    let mut pipelines = Vec::new();
    for (_, config) in variants {
        pipelines.push(Pipeline::new(config.clone())?);
    }
    let sim = Simulator::new(sim_config.clone(), camera);
    let poster = [sim.scene().poster[0], sim.scene().poster[1]];
    let corridor = sim.scene().corridor.clone();
    let mut runs: Vec<ModeRun> = variants
        .iter()
        .map(|(name, c)| ModeRun { name: name.clone(), mode: c.mode, safety_config: c.safety.clone(), ..ModeRun::default() })
        .collect();
    let mut truth = Vec::new();
    for f in sim {
        let est = f.map_from_lidar.translation.vector;
        let tru = f.true_map_from_lidar.translation.vector;
        truth.push(TruthFrame {
            index: f.index,
            stamp_ns: f.stamp_ns,
            robot_estimated: [est.x, est.y],
            robot_true: [tru.x, tru.y],
            workers: f.workers.clone(),
            machines: f.machines.clone(),
            true_map_from_lidar: f.true_map_from_lidar,
        });
        let frame = f.frame();
        for (p, r) in pipelines.iter_mut().zip(runs.iter_mut()) {
            match p.process(&frame) {
                Ok(out) => {
                    r.tracks.push(out.tracks);
                    r.safety.push(out.safety);
                }
                Err(_) => {
                    r.rejected_frames += 1;
                    r.tracks.push(Vec::new());
                    r.safety.push(p.safety_fault());
                }
            }
        }
    }
    for (p, r) in pipelines.iter().zip(runs.iter_mut()) {
        r.counters = *p.counters();
    }
    Ok(Experiment { sim: sim_config.clone(), truth, poster, corridor, runs })
}

/// Whether a report counts as a person estimate in its mode.
pub fn is_person_estimate(mode: Mode, t: &TrackReport) -> bool {
    match mode {
        Mode::LidarOnly => true,
        Mode::Fusion => t.label == Label::Person,
    }
}

/// Scores of one mode.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Scores {
    /// Person position estimates (track-frames), the paper's headline count.
    pub estimates: u64,
    /// Mean |estimated - true| robot–worker distance over matched estimates, metres.
    pub mean_distance_error_m: f64,
    /// Median distance from a person estimate to its worker, metres.
    pub median_distance_error_m: f64,
    /// Mean position error of matched estimates (MOTP), metres.
    pub mean_position_error_m: f64,
    /// Share of visible worker-frames with a person estimate within the coverage radius.
    pub coverage: f64,
    /// Multiple object tracking accuracy (CLEAR MOT).
    pub mota: f64,
    /// Identity F1 score.
    pub idf1: f64,
    /// Identity switches of matched workers.
    pub id_switches: u64,
    /// Person tracks matched to a worker in fewer than half of their frames.
    pub false_person_tracks: u64,
    /// Distinct person tracks.
    pub person_tracks: u64,
    /// Person estimates near the poster and near no worker.
    pub poster_person_estimates: u64,
    /// Person tracks that stayed on the poster, and on no worker, for `on_object_min_s` or
    /// more.
    pub poster_person_tracks: u64,
    /// Person tracks that stayed on a machine, and on no worker, for `on_object_min_s` or
    /// more.
    pub machine_person_tracks: u64,
    /// Track-frames matched to no worker.
    pub false_positives: u64,
    /// Worker-frames matched to no track.
    pub misses: u64,
    /// Visible worker-frames (the ground truth that counts).
    pub gt_worker_frames: u64,
    /// Frames scored.
    pub frames: u64,
    /// Frames in which a visible worker's body was inside the stop distance of the
    /// robot's true footprint.
    pub stop_required_frames: u64,
    /// Of those, frames whose safety level was not `stop` (target 0).
    pub missed_stops: u64,
    /// Frames in `stop`.
    pub stop_frames: u64,
    /// Frames in `caution`.
    pub caution_frames: u64,
    /// Frames in `stop` with no worker (seen or not) within the caution distance.
    pub false_stops: u64,
    /// `false_stops` over all frames.
    pub false_stop_rate: f64,
    /// Matched estimates' distance errors, for the histogram.
    #[serde(skip)]
    pub distance_errors_m: Vec<f64>,
}

/// Scores one mode's run, as py-motmetrics scores the MOTChallenge files it writes.
///
/// Per frame: estimates that an optimal assignment over all workers (hidden ones too)
/// gives to a hidden worker are dropped ("don't care"). The rest are matched to the
/// visible workers as CLEAR MOT says: a worker keeps the track it was last matched to
/// while that track is within the threshold, the others by an optimal assignment; a
/// worker matched to another track than last time is an identity switch. IDF1 uses one
/// global worker <-> track map maximising the frames in which the pair is within the
/// threshold (co-occurrence, not only per-frame matches), as py-motmetrics does.
pub fn score(exp: &Experiment, run: &ModeRun, cfg: &ScoreConfig) -> Scores {
    let mut m = Scores { frames: exp.truth.len() as u64, ..Scores::default() };
    let mut last_match: BTreeMap<u32, u64> = BTreeMap::new();
    // Frames in which a worker and a track were within the threshold (IDF1).
    let mut pair_frames: BTreeMap<(u32, u64), u64> = BTreeMap::new();
    let mut gt_ids = BTreeSet::new();
    let mut track_frames: BTreeMap<u64, (u64, u64)> = BTreeMap::new(); // (frames, matched)
    let mut position_error_sum = 0.0;
    let mut matches = 0u64;
    let mut pred_dets = 0u64;
    // Per track: consecutive frames on the poster / on a machine, and whether it counted.
    let mut on_poster: BTreeMap<u64, (u32, bool)> = BTreeMap::new();
    let mut on_machine: BTreeMap<u64, (u32, bool)> = BTreeMap::new();
    let frame_s = if exp.truth.len() > 1 {
        (exp.truth[exp.truth.len() - 1].stamp_ns - exp.truth[0].stamp_ns) as f64 / 1e9 / (exp.truth.len() - 1) as f64
    } else {
        0.1
    };
    let min_frames = ((cfg.on_object_min_s / frame_s.max(1e-6)).round() as u32).max(1);
    let within = |g: &WorkerTruth, e: &TrackReport| {
        let d = (g.x - e.x).hypot(g.y - e.y);
        (d <= cfg.match_threshold_m).then_some(d)
    };
    for (truth, tracks) in exp.truth.iter().zip(&run.tracks) {
        let all: Vec<&TrackReport> = tracks.iter().filter(|t| is_person_estimate(run.mode, t)).collect();
        m.estimates += all.len() as u64;
        if run.mode == Mode::Fusion {
            let count = |runs: &mut BTreeMap<u64, (u32, bool)>, on: &dyn Fn(&TrackReport) -> bool| {
                for e in &all {
                    let r = runs.entry(e.id).or_default();
                    r.0 = if on(e) { r.0 + 1 } else { 0 };
                    r.1 |= r.0 >= min_frames;
                }
                // A track that is gone starts over.
                runs.retain(|id, r| r.1 || all.iter().any(|e| e.id == *id));
            };
            // On the object and not on a worker beside it (a worker passing the poster or
            // working next to the machine is tracked rightly).
            let on_worker = |e: &TrackReport| truth.workers.iter().any(|g| (g.x - e.x).hypot(g.y - e.y) <= cfg.coverage_threshold_m);
            count(&mut on_poster, &|e| (e.x - exp.poster[0]).hypot(e.y - exp.poster[1]) <= cfg.poster_radius_m && !on_worker(e));
            count(&mut on_machine, &|e| truth.machines.iter().any(|mt| mt.distance_to(e.x, e.y) <= cfg.poster_radius_m) && !on_worker(e));
        }
        // 1. Don't care: estimates the assignment over all workers gives to a hidden one.
        let gts = &truth.workers;
        let mut costs = CostMatrix::new(gts.len(), all.len());
        for (i, g) in gts.iter().enumerate() {
            for (j, e) in all.iter().enumerate() {
                if let Some(d) = within(g, e) {
                    costs.set(i, j, d);
                }
            }
        }
        let dropped: BTreeSet<usize> = solve_assignment(&costs).into_iter().filter(|&(i, _)| !gts[i].visible).map(|(_, j)| j).collect();
        let est: Vec<&TrackReport> = all.iter().enumerate().filter(|(j, _)| !dropped.contains(j)).map(|(_, e)| *e).collect();
        let visible: Vec<&WorkerTruth> = gts.iter().filter(|g| g.visible).collect();

        // 2. CLEAR MOT: continued matches first, then an optimal assignment of the rest.
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        let mut gt_matched = vec![false; visible.len()];
        let mut est_matched = vec![false; est.len()];
        for (i, g) in visible.iter().enumerate() {
            if let Some(&prev) = last_match.get(&g.id)
                && let Some(j) = est.iter().position(|e| e.id == prev)
                && !est_matched[j]
                && within(g, est[j]).is_some()
            {
                pairs.push((i, j));
                gt_matched[i] = true;
                est_matched[j] = true;
            }
        }
        let mut rest = CostMatrix::new(visible.len(), est.len());
        for (i, g) in visible.iter().enumerate() {
            for (j, e) in est.iter().enumerate() {
                if let Some(d) = within(g, e)
                    && !gt_matched[i]
                    && !est_matched[j]
                {
                    rest.set(i, j, d);
                }
            }
        }
        for (i, j) in solve_assignment(&rest) {
            if let Some(&prev) = last_match.get(&visible[i].id)
                && prev != est[j].id
            {
                m.id_switches += 1;
            }
            pairs.push((i, j));
            gt_matched[i] = true;
            est_matched[j] = true;
        }
        for &(i, j) in &pairs {
            let (g, e) = (visible[i], est[j]);
            matches += 1;
            position_error_sum += (g.x - e.x).hypot(g.y - e.y);
            let d_est = (e.x - truth.robot_estimated[0]).hypot(e.y - truth.robot_estimated[1]);
            let d_true = (g.x - truth.robot_true[0]).hypot(g.y - truth.robot_true[1]);
            m.distance_errors_m.push((d_est - d_true).abs());
            last_match.insert(g.id, e.id);
            track_frames.entry(e.id).or_default().1 += 1;
        }
        for (j, e) in est.iter().enumerate() {
            pred_dets += 1;
            track_frames.entry(e.id).or_default().0 += 1;
            for g in &visible {
                if within(g, e).is_some() {
                    *pair_frames.entry((g.id, e.id)).or_default() += 1;
                }
            }
            if !est_matched[j] {
                m.false_positives += 1;
                let near_poster = (e.x - exp.poster[0]).hypot(e.y - exp.poster[1]) <= cfg.poster_radius_m;
                if near_poster {
                    m.poster_person_estimates += 1;
                }
            }
        }
        for (i, g) in visible.iter().enumerate() {
            gt_ids.insert(g.id);
            m.gt_worker_frames += 1;
            if !gt_matched[i] {
                m.misses += 1;
            }
            if all.iter().any(|e| (g.x - e.x).hypot(g.y - e.y) <= cfg.coverage_threshold_m) {
                m.coverage += 1.0;
            }
        }
    }
    let gt_n = m.gt_worker_frames.max(1) as f64;
    m.coverage /= gt_n;
    m.mota = 1.0 - (m.misses + m.false_positives + m.id_switches) as f64 / gt_n;
    m.mean_position_error_m = if matches > 0 { position_error_sum / matches as f64 } else { 0.0 };
    if !m.distance_errors_m.is_empty() {
        m.mean_distance_error_m = m.distance_errors_m.iter().sum::<f64>() / m.distance_errors_m.len() as f64;
        let mut sorted = m.distance_errors_m.clone();
        sorted.sort_by(f64::total_cmp);
        m.median_distance_error_m = sorted[sorted.len() / 2];
    }
    m.idf1 = idf1(&gt_ids, &track_frames, &pair_frames, m.gt_worker_frames + pred_dets);
    m.person_tracks = track_frames.len() as u64;
    m.poster_person_tracks = on_poster.values().filter(|r| r.1).count() as u64;
    m.machine_person_tracks = on_machine.values().filter(|r| r.1).count() as u64;
    m.false_person_tracks = track_frames.values().filter(|(frames, matched)| *frames > 0 && 2 * matched < *frames).count() as u64;
    score_safety(exp, run, &mut m);
    m
}

/// Header of [`write_safety_csv`].
pub const SAFETY_CSV_HEADER: &str =
    "stamp_ns,level,reason,nearest_track_id,nearest_distance_m,time_to_contact_s,speed_limit_mps,true_gap_m,true_gap_visible";

/// One row per frame: the run's safety output beside the truth (the nearest worker's
/// body to the true footprint, and whether the LiDAR sees him), for finding where a stop
/// was missed or made in vain.
pub fn write_safety_csv(out: &mut impl Write, exp: &Experiment, run: &ModeRun) -> std::io::Result<()> {
    writeln!(out, "{SAFETY_CSV_HEADER}")?;
    let c = &run.safety_config;
    let radius = exp.sim.scene.structure.worker_radius_m;
    let opt = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.3}"));
    for (truth, s) in exp.truth.iter().zip(&run.safety) {
        let nearest = truth
            .workers
            .iter()
            .map(|w| (footprint_gap(&c.footprint_m, &truth.true_map_from_lidar, w.x, w.y, radius), w.visible))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        writeln!(
            out,
            "{},{},{},{},{},{},{:.3},{},{}",
            truth.stamp_ns,
            s.level.as_str(),
            s.reason.as_str(),
            s.nearest.and_then(|n| n.track_id).map_or_else(String::new, |t| t.to_string()),
            opt(s.nearest.map(|n| n.distance_m)),
            opt(s.time_to_contact_s),
            s.speed_limit_mps,
            opt(nearest.map(|n| n.0)),
            nearest.is_some_and(|n| n.1),
        )?;
    }
    Ok(())
}

/// The safety output against the truth: a visible worker whose body is inside the stop
/// distance of the robot's true footprint needs `stop`; `stop` with no worker within the
/// caution distance is a false stop.
fn score_safety(exp: &Experiment, run: &ModeRun, m: &mut Scores) {
    if run.safety.len() != exp.truth.len() {
        return;
    }
    let c = &run.safety_config;
    let radius = exp.sim.scene.structure.worker_radius_m;
    for (truth, out) in exp.truth.iter().zip(&run.safety) {
        let gap = |w: &WorkerTruth| footprint_gap(&c.footprint_m, &truth.true_map_from_lidar, w.x, w.y, radius);
        let stop = out.level == SafetyLevel::Stop;
        if truth.workers.iter().any(|w| w.visible && gap(w) < c.stop_distance_m) {
            m.stop_required_frames += 1;
            m.missed_stops += u64::from(!stop);
        }
        m.stop_frames += u64::from(stop);
        m.caution_frames += u64::from(out.level == SafetyLevel::Caution);
        if stop && !truth.workers.iter().any(|w| gap(w) < c.caution_distance_m) {
            m.false_stops += 1;
        }
    }
    m.false_stop_rate = m.false_stops as f64 / m.frames.max(1) as f64;
}

/// IDF1 = 2 IDTP / (worker-frames + estimates), IDTP from the one-to-one worker <-> track
/// map with the most co-occurring frames. Every pair is feasible (a pair that never
/// co-occurs adds nothing), so the assignment maximises IDTP and nothing else.
fn idf1(
    gt_ids: &BTreeSet<u32>,
    track_frames: &BTreeMap<u64, (u64, u64)>,
    pair_frames: &BTreeMap<(u32, u64), u64>,
    denominator: u64,
) -> f64 {
    let gts: Vec<u32> = gt_ids.iter().copied().collect();
    let tids: Vec<u64> = track_frames.keys().copied().collect();
    let max_pair = pair_frames.values().copied().max().unwrap_or(0) as f64;
    let mut costs = CostMatrix::new(gts.len(), tids.len());
    for (i, g) in gts.iter().enumerate() {
        for (j, t) in tids.iter().enumerate() {
            costs.set(i, j, max_pair - pair_frames.get(&(*g, *t)).copied().unwrap_or(0) as f64);
        }
    }
    let idtp: u64 = solve_assignment(&costs).iter().map(|&(i, j)| pair_frames.get(&(gts[i], tids[j])).copied().unwrap_or(0)).sum();
    if denominator > 0 { 2.0 * idtp as f64 / denominator as f64 } else { 0.0 }
}

/// Seeds of a multi-seed evaluation from `101-105`, `1,4,9` or a mix, in order: 1 to
/// 1000 of them.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let mut seeds = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        let bad = || format!("not a seed or a range of seeds: {part:?} (e.g. 101-105 or 1,4,9)");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                if a > b || b - a >= 1000 {
                    return Err(format!("range {part:?} must go up, by at most 1000 seeds"));
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(part.parse().map_err(|_| bad())?),
        }
    }
    if seeds.is_empty() || seeds.len() > 1000 {
        return Err("give 1 to 1000 seeds".into());
    }
    Ok(seeds)
}

/// The CSV of DESIGN.md §3.3, header first.
pub const TRACK_CSV_HEADER: &str = "stamp_ns,robot_id,track_id,label,x,y,vx,vy,half_width,state,confidence";

/// Writes one frame's tracks as CSV rows.
pub fn write_track_csv_rows(out: &mut impl Write, stamp_ns: i64, robot_id: &str, tracks: &[TrackReport]) -> std::io::Result<()> {
    for t in tracks {
        writeln!(
            out,
            "{stamp_ns},{robot_id},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.3}",
            t.id,
            t.label.as_str(),
            t.x,
            t.y,
            t.vx,
            t.vy,
            t.half_width,
            t.state.as_str(),
            t.confidence
        )?;
    }
    Ok(())
}

/// MOTChallenge-3D ground truth: `frame,id,-1,-1,-1,-1,conf,x,y,z` (frames from 1;
/// `conf` 0 marks a worker out of sight, which evaluators treat as "don't care").
/// Positions are written in full (shortest round-trip) precision, so an outside scorer
/// reads the very numbers scored here.
pub fn write_mot_ground_truth(out: &mut impl Write, exp: &Experiment) -> std::io::Result<()> {
    for t in &exp.truth {
        for w in &t.workers {
            writeln!(out, "{},{},-1,-1,-1,-1,{},{},{},0", t.index + 1, w.id, u8::from(w.visible), w.x, w.y)?;
        }
    }
    Ok(())
}

/// MOTChallenge-3D tracker output of one mode (person estimates only).
pub fn write_mot_tracks(out: &mut impl Write, exp: &Experiment, run: &ModeRun) -> std::io::Result<()> {
    for (t, tracks) in exp.truth.iter().zip(&run.tracks) {
        for e in tracks.iter().filter(|e| is_person_estimate(run.mode, e)) {
            writeln!(out, "{},{},-1,-1,-1,-1,{:.3},{},{},0", t.index + 1, e.id, e.confidence.max(0.01), e.x, e.y)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_perception::MotionState;

    fn report(id: u64, x: f64, y: f64) -> TrackReport {
        TrackReport {
            id,
            label: Label::Person,
            confidence: 1.0,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            half_width: 0.3,
            state: MotionState::Stationary,
            life: 10,
            covariance: [0.01, 0.0, 0.0, 0.01],
            lidar: true,
            camera: true,
        }
    }

    fn truth(index: u32, workers: &[(u32, f64, f64, bool)]) -> TruthFrame {
        TruthFrame {
            index,
            stamp_ns: i64::from(index),
            robot_estimated: [0.0, 0.0],
            robot_true: [0.0, 0.0],
            workers: workers.iter().map(|&(id, x, y, visible)| WorkerTruth { id, x, y, moving: false, visible }).collect(),
            machines: Vec::new(),
            true_map_from_lidar: Isometry3::identity(),
        }
    }

    #[test]
    fn safety_scores_count_missed_and_false_stops_against_the_true_footprint() {
        use sitetrack_perception::SafetyOutput;
        let sim = SimConfig::default();
        let radius = sim.scene.structure.worker_radius_m;
        // The default footprint's front edge is at x = 0.45: a worker centred at
        // 0.45 + radius + g has a body g metres from it.
        let at = |g: f64, visible: bool| truth(0, &[(1, 0.45 + radius + g, 0.0, visible)]);
        let frames = [at(0.3, true), at(0.3, true), at(0.3, false), at(1.0, true), at(3.0, true), at(3.0, true)];
        let level = |l| SafetyOutput { level: l, ..SafetyOutput::default() };
        let levels =
            [SafetyLevel::Stop, SafetyLevel::Caution, SafetyLevel::Clear, SafetyLevel::Stop, SafetyLevel::Stop, SafetyLevel::Clear];
        let exp = Experiment { sim, truth: frames.to_vec(), poster: [0.0; 2], corridor: Vec::new(), runs: Vec::new() };
        let run = ModeRun { safety: levels.map(level).to_vec(), ..ModeRun::default() };
        let m = score(&exp, &run, &ScoreConfig::default());
        assert_eq!(m.stop_required_frames, 2, "the hidden worker at 0.3 m needs no stop");
        assert_eq!(m.missed_stops, 1, "caution with a worker 0.3 m away");
        assert_eq!((m.stop_frames, m.caution_frames), (3, 1));
        assert_eq!(m.false_stops, 1, "stop with the worker 3 m away; at 1 m it is inside the caution distance");
        assert!((m.false_stop_rate - 1.0 / 6.0).abs() < 1e-12);
        let mut csv = Vec::new();
        write_safety_csv(&mut csv, &exp, &run).unwrap();
        let text = String::from_utf8(csv).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!((lines[0], lines.len()), (SAFETY_CSV_HEADER, 7));
        assert!(lines[2].starts_with("0,caution,none,") && lines[2].ends_with(",0.300,true"), "{}", lines[2]);
    }

    #[test]
    fn metrics_on_a_hand_made_sequence() {
        // Worker 1 at (3, 0) for 4 frames; the track switches id at frame 2 and a false
        // track appears at frame 3; worker 2 is out of sight (don't care) with a track on it.
        let truth = vec![
            truth(0, &[(1, 3.0, 0.0, true), (2, 0.0, 5.0, false)]),
            truth(1, &[(1, 3.0, 0.0, true), (2, 0.0, 5.0, false)]),
            truth(2, &[(1, 3.0, 0.0, true), (2, 0.0, 5.0, false)]),
            truth(3, &[(1, 3.0, 0.0, true), (2, 0.0, 5.0, false)]),
        ];
        let tracks = vec![
            vec![report(10, 3.2, 0.0), report(30, 0.0, 5.0)],
            vec![report(10, 3.2, 0.0)],
            vec![report(11, 2.9, 0.0)],
            vec![report(11, 2.9, 0.0), report(12, 8.0, 8.0)],
        ];
        let exp = Experiment { sim: SimConfig::default(), truth, poster: [8.0, 8.5], corridor: Vec::new(), runs: Vec::new() };
        let run = ModeRun { name: "fusion".into(), mode: Mode::Fusion, tracks, ..ModeRun::default() };
        let m = score(&exp, &run, &ScoreConfig::default());
        assert_eq!(m.estimates, 6);
        assert_eq!(m.gt_worker_frames, 4);
        assert_eq!(m.id_switches, 1);
        assert_eq!(m.false_positives, 1);
        assert_eq!(m.misses, 0);
        assert_eq!(m.poster_person_estimates, 1);
        assert!((m.mota - (1.0 - 2.0 / 4.0)).abs() < 1e-12);
        assert!((m.coverage - 1.0).abs() < 1e-12);
        // Distance errors: 0.2, 0.2, 0.1, 0.1.
        assert!((m.mean_distance_error_m - 0.15).abs() < 1e-9);
        // IDF1: best map 1<->10 (2 frames) or 1<->11 (2): IDTP 2, GT 4, predictions 5.
        assert!((m.idf1 - 4.0 / 9.0).abs() < 1e-12, "{}", m.idf1);
        assert_eq!(m.person_tracks, 3);
        assert_eq!(m.false_person_tracks, 1);
    }

    #[test]
    fn a_person_track_on_the_machine_counts_and_the_worker_beside_it_does_not() {
        let machine = MachineTruth { id: 1, x: 5.0, y: 0.0, heading_rad: 0.0, half_length_m: 1.0, half_width_m: 0.6, moving: true };
        // 20 frames at 10 Hz: track 40 sits on the machine's side, track 41 on worker 1
        // working 0.8 m from it; track 42 touches the machine for 5 frames only.
        let truth: Vec<TruthFrame> = (0..20)
            .map(|k| TruthFrame { machines: vec![machine], stamp_ns: i64::from(k) * 100_000_000, ..truth(k, &[(1, 5.0, 1.4, true)]) })
            .collect();
        let tracks = (0..20)
            .map(|k| {
                let mut t = vec![report(40, 6.1, 0.0), report(41, 5.0, 1.35)];
                if k < 5 {
                    t.push(report(42, 4.0, -0.9));
                }
                t
            })
            .collect();
        let exp = Experiment { sim: SimConfig::default(), truth, poster: [50.0, 50.0], corridor: Vec::new(), runs: Vec::new() };
        let run = ModeRun { name: "fusion".into(), mode: Mode::Fusion, tracks, ..ModeRun::default() };
        let m = score(&exp, &run, &ScoreConfig::default());
        assert_eq!(m.machine_person_tracks, 1);
        assert_eq!(m.poster_person_tracks, 0);
    }
}
