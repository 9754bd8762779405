//! Subcommands: `sim` and `eval` (DESIGN.md §3.5).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Parser, Subcommand};
use robot_agent::{AgentConfig, pipeline_from_toml, sim_from_toml};
use serde_json::json;
use sitetrack_perception::{Label, Mode, Pipeline, PipelineConfig, RewardKeying};
use sitetrack_sim::{self as eval, Experiment, SceneExport, SceneSpec, ScoreConfig, Scores, SimConfig, Simulator};

/// Input that cannot be used (bad file, bad value): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

#[derive(Debug, Parser)]
#[command(
    name = "robot-agent",
    version,
    about = "sitetrack onboard perception: LiDAR occupancy-grid dynamic objects, fisheye-camera labels, Kalman tracking"
)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the simulated bricklaying experiment in one mode and report its tracks.
    Sim(SimArgs),
    /// Run the simulated experiment in both modes and compare them with ground truth.
    Eval(EvalArgs),
    /// Run live: a source through the pipeline, published over Zenoh until Ctrl-C.
    Run(RunArgs),
    /// Replay a ROS 2 bag (MCAP): pair scans with poses and detections, run the
    /// pipeline, write the tracks as CSV and/or publish them.
    Replay(ReplayArgs),
    /// Turn a fisheye image into the cylindrical panorama of [pipeline.camera].
    #[cfg(feature = "camera")]
    Panorama(PanoramaArgs),
    /// Run the ONNX person detector on a panorama (or on a fisheye image, turned into
    /// the panorama first when a calibration is given) and draw the boxes it finds.
    #[cfg(feature = "onnx")]
    Detect(DetectArgs),
}

#[cfg(feature = "onnx")]
#[derive(Debug, clap::Args)]
struct DetectArgs {
    /// The ONNX model (YOLOv8-style output); default: [detector] model of --config.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Agent configuration (TOML): [detector] thresholds and classes, the panorama of
    /// [pipeline.camera]; default: the built-in defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The fisheye's camera_info YAML: the image is a fisheye image, made into the
    /// panorama first; default: [pipeline.camera] camera_info of --config, else the
    /// image is taken as the panorama.
    #[arg(long)]
    camera_info: Option<PathBuf>,
    /// The image, PNG or JPEG.
    #[arg(long)]
    image: PathBuf,
    /// Where the panorama with its boxes drawn goes (PNG).
    #[arg(long)]
    out: PathBuf,
}

#[cfg(feature = "onnx")]
fn detect_cmd(a: DetectArgs) -> anyhow::Result<()> {
    let config = match &a.config {
        Some(path) => load_agent_config(path)?,
        None => AgentConfig::default(),
    };
    let model = a
        .model
        .as_ref()
        .or(config.detector.model.as_ref())
        .ok_or_else(|| BadInput("give --model FILE.onnx (or model in [detector] of --config)".into()))?;
    let info = a.camera_info.as_ref().or(config.pipeline.camera.camera_info.as_ref());
    let found = crate::panorama::detect_file(model, &config, info.map(PathBuf::as_path), &a.image, &a.out)?;
    for b in &found {
        println!("{}", json!({"label": b.label, "score": b.score, "u_min": b.u_min, "u_max": b.u_max, "rows": b.rows}));
    }
    eprintln!("{} boxes; drawn on {}", found.len(), a.out.display());
    Ok(())
}

#[cfg(feature = "camera")]
#[derive(Debug, clap::Args)]
struct PanoramaArgs {
    /// The fisheye's ROS camera_info YAML (distortion_model: equidistant); default:
    /// [pipeline.camera] camera_info of --config.
    #[arg(long)]
    camera_info: Option<PathBuf>,
    /// Agent configuration (TOML): the panorama's size, columns and elevations from
    /// [pipeline.camera]; default: the built-in defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The fisheye image, PNG or JPEG, of the calibration's size.
    #[arg(long)]
    image: PathBuf,
    /// Where the panorama goes (PNG).
    #[arg(long)]
    out: PathBuf,
}

#[cfg(feature = "camera")]
fn panorama_cmd(a: PanoramaArgs) -> anyhow::Result<()> {
    let camera = match &a.config {
        Some(path) => load_agent_config(path)?.pipeline.camera,
        None => sitetrack_perception::CameraConfig::default(),
    };
    let info = a
        .camera_info
        .as_ref()
        .or(camera.camera_info.as_ref())
        .ok_or_else(|| BadInput("give --camera-info FILE.yaml (or camera_info in [pipeline.camera] of --config)".into()))?;
    let model = crate::panorama::load_camera_info(info)?;
    let (w, h) = crate::panorama::panorama_file(&model, &camera, &a.image, &a.out)?;
    println!("wrote {} ({w}x{h})", a.out.display());
    Ok(())
}

#[derive(Debug, clap::Args)]
struct ReplayArgs {
    /// A rosbag2 folder (with metadata.yaml) or an .mcap file.
    #[arg(long)]
    bag: PathBuf,
    /// Agent configuration (TOML; see robot-agent/config/agent.toml): [ros] topics,
    /// frames and tolerances, [pipeline], and [agent]/[zenoh] for --publish.
    #[arg(long)]
    config: Option<PathBuf>,
    /// fusion or lidar-only (overrides the configuration file).
    #[arg(long)]
    mode: Option<Mode>,
    /// Write every reported track of every frame as CSV (DESIGN.md §3.3).
    #[arg(long)]
    tracks_csv: Option<PathBuf>,
    /// Publish the tracks over Zenoh as `run` does ([agent], [zenoh]).
    #[arg(long)]
    publish: bool,
    /// Play at the recorded pace, restamped so the first scan is now (as a live robot
    /// would send them to a site server); the CSV gets the new stamps too.
    #[arg(long)]
    realtime: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Agent configuration (TOML; see robot-agent/config/agent.toml).
    #[arg(long)]
    config: PathBuf,
}

#[derive(Debug, clap::Args)]
struct Common {
    /// Length of the simulated run, seconds [default: the --sim-config file's, else 150].
    #[arg(long, value_parser = parse_duration)]
    duration_secs: Option<f64>,
    /// Seed of the simulation (trajectories, LiDAR noise, detector) [default: the
    /// --sim-config file's, else 7].
    #[arg(long)]
    seed: Option<u64>,
    /// Pipeline configuration file (TOML; see robot-agent/config/default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulator configuration file (TOML: LiDAR beams and samples, noise, detector);
    /// --duration-secs and --seed, when given, override its values.
    #[arg(long)]
    sim_config: Option<PathBuf>,
    /// Render the upward fisheye and take the boxes from it (the panorama remap and a
    /// colour-blob stand-in detector) instead of the simulated detector's; the same as
    /// `[camera_render] enabled = true` in --sim-config.
    #[arg(long)]
    rendered_camera: bool,
}

#[derive(Debug, clap::Args)]
struct SimArgs {
    #[command(flatten)]
    common: Common,
    /// fusion or lidar-only (overrides the configuration file).
    #[arg(long)]
    mode: Option<Mode>,
    /// Write every reported track of every frame as CSV (DESIGN.md §3.3).
    #[arg(long)]
    tracks_csv: Option<PathBuf>,
    /// Robot id written into the CSV.
    #[arg(long, default_value = "robot-1")]
    robot_id: String,
    /// Write the simulated sensor data to this folder (scene.json and points.bin, for
    /// tests/ros/write_bag.py to turn into a ROS 2 bag).
    #[arg(long)]
    export_scene: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    #[command(flatten)]
    common: Common,
    /// Directory for the figures, the track CSVs, MOTChallenge files and metrics.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Also run fusion with the paper's literal reward keying (previous state).
    #[arg(long)]
    keying_study: bool,
    /// Run once per seed (`101-105`, or `1,4,9`) and report each metric's mean, standard
    /// deviation, min and max over them; --out then gets one folder per seed.
    #[arg(long, value_parser = parse_seeds, conflicts_with = "seed")]
    seeds: Option<SeedList>,
    /// Run each scene over the seeds of --seeds (or --seed), one table each: `all`, names
    /// of the compiled-in scenes (corridor, slow, standing, long-work, crossing, occlusion,
    /// bent-over, machine, legs, drift-jump, calibration) or paths to `.toml` scene files.
    #[arg(long, value_delimiter = ',')]
    scenes: Vec<String>,
}

/// Seeds of a multi-seed evaluation.
#[derive(Debug, Clone)]
struct SeedList(Vec<u64>);

fn parse_seeds(text: &str) -> Result<SeedList, String> {
    sitetrack_sim::parse_seeds(text).map(SeedList)
}

fn parse_duration(text: &str) -> Result<f64, String> {
    let v: f64 = text.parse().map_err(|_| format!("not a number: {text:?}"))?;
    if v.is_finite() && v > 0.0 && v <= 86_400.0 { Ok(v) } else { Err("must be in (0, 86400] seconds".into()) }
}

fn load_config(path: Option<&Path>) -> anyhow::Result<PipelineConfig> {
    let Some(path) = path else { return Ok(PipelineConfig::default()) };
    let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
    pipeline_from_toml(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())).into())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Sim(a) => sim(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Run(a) => run_live(a),
        Command::Replay(a) => crate::replay::replay(crate::replay::ReplayOptions {
            bag: a.bag,
            config: a.config,
            mode: a.mode,
            tracks_csv: a.tracks_csv,
            publish: a.publish,
            realtime: a.realtime,
            json: a.json,
        }),
        #[cfg(feature = "camera")]
        Command::Panorama(a) => panorama_cmd(a),
        #[cfg(feature = "onnx")]
        Command::Detect(a) => detect_cmd(a),
    }
}

pub fn load_agent_config(path: &Path) -> anyhow::Result<AgentConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
    Ok(AgentConfig::from_toml(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())))?)
}

fn run_live(a: RunArgs) -> anyhow::Result<()> {
    let config = load_agent_config(&a.config)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let summary = runtime.block_on(robot_agent::run(&config, async {
        let _ = tokio::signal::ctrl_c().await;
    }))?;
    println!(
        "published {} frames, {} safety states and {} status messages ({} frames rejected, {} publish errors, {} dropped by the source)",
        summary.frames_published,
        summary.safety_published,
        summary.status_published,
        summary.frames_rejected,
        summary.publish_errors,
        summary.source_dropped
    );
    Ok(())
}

/// The simulation of the flags: the `--sim-config` file (or the defaults), with the
/// flags that were given on top. This is the one place flags meet the file.
fn sim_config(c: &Common) -> anyhow::Result<SimConfig> {
    let mut config = match &c.sim_config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
            sim_from_toml(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())))?
        }
        None => SimConfig::default(),
    };
    if let Some(d) = c.duration_secs {
        config.duration_secs = d;
    }
    if let Some(s) = c.seed {
        config.seed = s;
    }
    if c.rendered_camera {
        config.camera_render.enabled = true;
    }
    Ok(config)
}

fn sim(a: SimArgs) -> anyhow::Result<()> {
    let mut config = load_config(a.common.config.as_deref())?;
    if let Some(mode) = a.mode {
        config.mode = mode;
    }
    if !a.robot_id.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-') || a.robot_id.is_empty() {
        return Err(BadInput(format!("robot id {:?} must match [a-z0-9_-]+", a.robot_id)).into());
    }
    let mut pipeline = Pipeline::new(config.clone()).map_err(|e| BadInput(e.to_string()))?;
    let sim = Simulator::new(sim_config(&a.common)?, &config.camera);
    let mut csv = match &a.tracks_csv {
        Some(p) => {
            let mut w = BufWriter::new(File::create(p).with_context(|| format!("cannot create {}", p.display()))?);
            writeln!(w, "{}", eval::TRACK_CSV_HEADER)?;
            Some(w)
        }
        None => None,
    };
    let frames = sim.frame_count();
    tracing::info!(frames, mode = config.mode.key(), "simulating");
    let mut export = match &a.export_scene {
        Some(dir) => Some(SceneExport::create(dir, &config.camera, frames)?),
        None => None,
    };
    let (mut rows, mut ids, mut person_ids) = (0u64, std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
    for f in sim {
        if let Some(e) = export.as_mut() {
            e.frame(&f)?;
        }
        let frame = f.frame();
        let out = match pipeline.process(&frame) {
            Ok(o) => o,
            Err(e) => {
                tracing::warn!("frame {}: {e}", f.index);
                continue;
            }
        };
        rows += out.tracks.len() as u64;
        for t in &out.tracks {
            ids.insert(t.id);
            if t.label == Label::Person {
                person_ids.insert(t.id);
            }
        }
        if let Some(w) = csv.as_mut() {
            eval::write_track_csv_rows(w, out.stamp_ns, &a.robot_id, &out.tracks)?;
        }
    }
    if let Some(mut w) = csv {
        w.flush()?;
    }
    if let Some(e) = export {
        e.finish()?;
    }
    let c = pipeline.counters();
    println!(
        "mode {}: {} frames, {} track rows, {} tracks ({} labelled person)",
        config.mode.key(),
        c.frames_processed,
        rows,
        ids.len(),
        person_ids.len()
    );
    println!(
        "skipped: {} non-finite points, {} outside the height band, {} outside the grid, {} invalid boxes, {} rejected frames",
        c.points_non_finite,
        c.points_out_of_band,
        c.points_out_of_grid,
        c.boxes_invalid,
        c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp
    );
    if let Some(p) = &a.tracks_csv {
        println!("tracks written to {}", p.display());
    }
    Ok(())
}

fn eval_cmd(a: EvalArgs) -> anyhow::Result<()> {
    let config = load_config(a.common.config.as_deref())?;
    let sim = sim_config(&a.common)?;
    let mut variants: Vec<(String, PipelineConfig)> =
        [Mode::LidarOnly, Mode::Fusion].iter().map(|&mode| (mode.key().to_string(), PipelineConfig { mode, ..config.clone() })).collect();
    if a.keying_study {
        let mut literal = PipelineConfig { mode: Mode::Fusion, ..config.clone() };
        literal.grid.keying = RewardKeying::Previous;
        variants.push(("fusion_literal_keying".to_string(), literal));
    }
    if !a.scenes.is_empty() {
        let names: Vec<String> =
            if a.scenes.iter().any(|n| n == "all") { SceneSpec::names().map(str::to_string).collect() } else { a.scenes.clone() };
        let seeds = a.seeds.as_ref().map_or_else(|| vec![sim.seed], |s| s.0.clone());
        let mut report = serde_json::Map::new();
        for name in &names {
            let scene = SceneSpec::load(name).map_err(BadInput)?;
            let key = scene.name.clone();
            let scene_sim = SimConfig { scene, ..sim.clone() };
            scene_sim.validate().map_err(BadInput)?;
            let folder: String = key.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
            let out = a.out.as_ref().map(|d| d.join(folder));
            let summary = eval_seeds(&scene_sim, &config, &variants, &seeds, out.as_deref(), (!a.json).then_some(key.as_str()))?;
            report.insert(key, summary);
        }
        if a.json {
            println!("{}", serde_json::Value::Object(report));
        }
        return Ok(());
    }
    if let Some(SeedList(seeds)) = &a.seeds {
        let summary = eval_seeds(&sim, &config, &variants, seeds, a.out.as_deref(), (!a.json).then_some(sim.scene.name.as_str()))?;
        if a.json {
            println!("{summary}");
        }
        return Ok(());
    }
    let exp = eval::run_variants(&sim, &config.camera, &variants).map_err(|e| BadInput(e.to_string()))?;
    let score_config = ScoreConfig::default();
    let metrics: Vec<Scores> = exp.runs.iter().map(|r| eval::score(&exp, r, &score_config)).collect();
    let report = run_report(&exp, &metrics, &score_config)?;
    if let Some(dir) = &a.out {
        write_outputs(dir, &exp, &metrics, &report)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&exp, &metrics);
        if let Some(dir) = &a.out {
            println!("\nfigures, CSV and MOTChallenge files written to {}", dir.display());
        }
    }
    Ok(())
}

/// One run's scores per variant, and what the run was (metrics.json, `--json`).
fn run_report(exp: &Experiment, metrics: &[Scores], score_config: &ScoreConfig) -> anyhow::Result<serde_json::Value> {
    let mut report = serde_json::Map::new();
    for (r, m) in exp.runs.iter().zip(metrics) {
        let mut scores = serde_json::to_value(m)?;
        // What the pipeline counted and skipped, beside what it scored.
        if let serde_json::Value::Object(fields) = &mut scores {
            fields.insert("counters".into(), serde_json::to_value(r.counters)?);
        }
        report.insert(r.name.clone(), scores);
    }
    report.insert(
        "run".into(),
        json!({ "duration_secs": exp.sim.duration_secs, "seed": exp.sim.seed, "frames": exp.truth.len(), "score": score_config }),
    );
    Ok(serde_json::Value::Object(report))
}

/// The experiment once per seed, every numeric score summarised over the seeds (and
/// printed as a table headed `table` when given); `out` gets one folder per seed.
fn eval_seeds(
    sim: &SimConfig,
    config: &PipelineConfig,
    variants: &[(String, PipelineConfig)],
    seeds: &[u64],
    out: Option<&Path>,
    table: Option<&str>,
) -> anyhow::Result<serde_json::Value> {
    let score_config = ScoreConfig::default();
    // Per variant, per numeric score: its value on each seed.
    let mut values: Vec<BTreeMap<String, Vec<f64>>> = vec![BTreeMap::new(); variants.len()];
    let mut ratios = Vec::new();
    for &seed in seeds {
        let sim = SimConfig { seed, ..sim.clone() };
        let exp = eval::run_variants(&sim, &config.camera, variants).map_err(|e| BadInput(e.to_string()))?;
        let metrics: Vec<Scores> = exp.runs.iter().map(|r| eval::score(&exp, r, &score_config)).collect();
        for (k, m) in metrics.iter().enumerate() {
            if let serde_json::Value::Object(fields) = serde_json::to_value(m)? {
                for (key, v) in fields {
                    if let Some(x) = v.as_f64() {
                        values[k].entry(key).or_default().push(x);
                    }
                }
            }
        }
        if let (Some(l), Some(f)) = (metrics.first(), metrics.get(1)) {
            ratios.push(f.estimates as f64 / l.estimates.max(1) as f64);
        }
        if let Some(dir) = out {
            write_outputs(&dir.join(format!("seed-{seed}")), &exp, &metrics, &run_report(&exp, &metrics, &score_config)?)?;
        }
    }
    let summary = |v: &[f64]| {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
        let (min, max) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        json!({ "mean": mean, "sd": sd, "min": min, "max": max })
    };
    let mut report = serde_json::Map::new();
    for ((name, _), scores) in variants.iter().zip(&values) {
        report.insert(name.clone(), serde_json::Value::Object(scores.iter().map(|(k, v)| (k.clone(), summary(v))).collect()));
    }
    report.insert("fusion_over_lidar_only_estimates".into(), summary(&ratios));
    report.insert("seeds".into(), json!(seeds));
    report.insert("duration_secs".into(), json!(sim.duration_secs));
    report.insert("scene".into(), serde_json::to_value(&sim.scene)?);
    let report = serde_json::Value::Object(report);
    let Some(scene) = table else { return Ok(report) };
    println!("sitetrack eval: scene {scene}, {:.0} s, {} seeds ({:?}); mean ± sd (min..max)", sim.duration_secs, seeds.len(), seeds);
    print!("{:<26}", "metric");
    for (name, _) in variants {
        print!(" {name:>37}");
    }
    println!();
    let rows = [
        "estimates",
        "coverage",
        "mota",
        "idf1",
        "id_switches",
        "false_person_tracks",
        "poster_person_tracks",
        "machine_person_tracks",
        "mean_distance_error_m",
        "stop_required_frames",
        "missed_stops",
        "stop_frames",
        "false_stop_rate",
    ];
    for key in rows {
        print!("{key:<26}");
        for scores in &values {
            let v = scores.get(key).map(Vec::as_slice).unwrap_or(&[]);
            if v.is_empty() {
                print!(" {:>37}", "-");
                continue;
            }
            let s = summary(v);
            let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
            print!(" {:>37}", format!("{:.3} ± {:.3} ({:.3}..{:.3})", f("mean"), f("sd"), f("min"), f("max")));
        }
        println!();
    }
    if !ratios.is_empty() {
        let s = summary(&ratios);
        println!(
            "\nfusion / lidar-only person estimates: {:.2}x ± {:.2} (min {:.2}x)",
            s["mean"].as_f64().unwrap_or(0.0),
            s["sd"].as_f64().unwrap_or(0.0),
            s["min"].as_f64().unwrap_or(0.0)
        );
    }
    println!();
    Ok(report)
}

fn write_outputs(dir: &Path, exp: &Experiment, metrics: &[Scores], report: &serde_json::Value) -> anyhow::Result<()> {
    let mot = dir.join("mot");
    std::fs::create_dir_all(&mot).with_context(|| format!("cannot create {}", mot.display()))?;
    let create = |p: PathBuf| -> anyhow::Result<BufWriter<File>> {
        Ok(BufWriter::new(File::create(&p).with_context(|| format!("cannot create {}", p.display()))?))
    };
    let mut gt = create(mot.join("gt.txt"))?;
    eval::write_mot_ground_truth(&mut gt, exp)?;
    gt.flush()?;
    for run in &exp.runs {
        let mut w = create(mot.join(format!("{}.txt", run.name)))?;
        eval::write_mot_tracks(&mut w, exp, run)?;
        w.flush()?;
        let mut csv = create(dir.join(format!("tracks_{}.csv", run.name)))?;
        writeln!(csv, "{}", eval::TRACK_CSV_HEADER)?;
        for (t, tracks) in exp.truth.iter().zip(&run.tracks) {
            eval::write_track_csv_rows(&mut csv, t.stamp_ns, "robot-1", tracks)?;
        }
        csv.flush()?;
        let mut safety = create(dir.join(format!("safety_{}.csv", run.name)))?;
        eval::write_safety_csv(&mut safety, exp, run)?;
        safety.flush()?;
    }
    // Figures compare the paper's two modes.
    let pick: Vec<usize> =
        exp.runs.iter().enumerate().filter(|(_, r)| r.name == "lidar_only" || r.name == "fusion").map(|(k, _)| k).collect();
    let fig_exp = Experiment { runs: pick.iter().map(|&k| exp.runs[k].clone()).collect(), ..exp.clone() };
    let fig_metrics: Vec<Scores> = pick.iter().map(|&k| metrics[k].clone()).collect();
    #[cfg(feature = "figures")]
    {
        eval::positions_figure(&dir.join("fig7_positions.png"), &fig_exp, &fig_metrics)?;
        eval::distance_error_figure(&dir.join("fig8_distance_error.png"), &fig_exp, &fig_metrics)?;
    }
    #[cfg(not(feature = "figures"))]
    tracing::info!(runs = fig_exp.runs.len(), scored = fig_metrics.len(), "built without the figures feature: no PNG figures");
    std::fs::write(dir.join("metrics.json"), serde_json::to_string_pretty(report)?)?;
    Ok(())
}

/// A table row: its name and how to format one mode's value.
type Row = (&'static str, fn(&Scores) -> String);

fn print_table(exp: &Experiment, metrics: &[Scores]) {
    println!(
        "sitetrack eval: simulated bricklaying, {:.0} s, seed {}, {} frames, {} visible worker-frames",
        exp.sim.duration_secs,
        exp.sim.seed,
        exp.truth.len(),
        metrics.first().map_or(0, |m| m.gt_worker_frames)
    );
    print!("{:<34}", "metric");
    for r in &exp.runs {
        print!("{:>22}", r.name);
    }
    println!();
    let rows: [Row; 14] = [
        ("person estimates", |m| m.estimates.to_string()),
        ("mean distance error (m)", |m| format!("{:.3}", m.mean_distance_error_m)),
        ("median distance error (m)", |m| format!("{:.3}", m.median_distance_error_m)),
        ("mean position error (m)", |m| format!("{:.3}", m.mean_position_error_m)),
        ("coverage (within 0.5 m)", |m| format!("{:.3}", m.coverage)),
        ("MOTA", |m| format!("{:.3}", m.mota)),
        ("IDF1", |m| format!("{:.3}", m.idf1)),
        ("ID switches", |m| m.id_switches.to_string()),
        ("false positives (track-frames)", |m| m.false_positives.to_string()),
        ("misses (worker-frames)", |m| m.misses.to_string()),
        ("person tracks", |m| m.person_tracks.to_string()),
        ("false person tracks", |m| m.false_person_tracks.to_string()),
        ("person estimates at the poster", |m| m.poster_person_estimates.to_string()),
        ("frames", |m| m.frames.to_string()),
    ];
    for (name, f) in rows {
        print!("{name:<34}");
        for m in metrics {
            print!("{:>22}", f(m));
        }
        println!();
    }
    if let (Some(l), Some(f)) = (metrics.first(), metrics.get(1))
        && l.estimates > 0
    {
        println!("\nfusion / lidar-only person estimates: {:.2}x", f.estimates as f64 / l.estimates as f64);
    }
}
