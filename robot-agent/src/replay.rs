//! `robot-agent replay` and `sim --export-scene`: the adapters between files and the
//! library's ROS 2 path.

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use robot_agent::agent::{AgentConfig, Runner};
use robot_agent::config::{CameraConfig, Mode};
use robot_agent::eval;
use robot_agent::fusion::Label;
use robot_agent::pipeline::{Frame, FrameOutput, Pipeline};
use robot_agent::publish::Publisher;
use robot_agent::ros::bag::Bag;
use robot_agent::ros::replay::{Replay, ReplaySummary};
use robot_agent::sim::SimFrame;
use serde::Serialize;

use crate::cli::BadInput;

/// Where the frames go: the pipeline alone, or the pipeline and Zenoh.
enum Sink {
    Local(Box<Pipeline>),
    Publish(Box<Runner>, tokio::runtime::Runtime),
}

impl Sink {
    fn process(&mut self, frame: &Frame<'_>) -> Option<FrameOutput> {
        match self {
            Sink::Local(p) => match p.process(frame) {
                Ok(o) => Some(o),
                Err(e) => {
                    tracing::warn!("scan at {} ns: {e}", frame.stamp_ns);
                    None
                }
            },
            Sink::Publish(runner, rt) => rt.block_on(runner.handle(frame)),
        }
    }

    fn pipeline(&self) -> &Pipeline {
        match self {
            Sink::Local(p) => p,
            Sink::Publish(r, _) => r.pipeline(),
        }
    }
}

/// `robot-agent replay`'s arguments.
#[derive(Debug)]
pub struct ReplayOptions {
    pub bag: PathBuf,
    pub config: Option<PathBuf>,
    pub mode: Option<Mode>,
    pub tracks_csv: Option<PathBuf>,
    pub publish: bool,
    pub realtime: bool,
    pub json: bool,
}

pub fn replay(o: ReplayOptions) -> anyhow::Result<()> {
    let ReplayOptions { bag: bag_path, config: config_path, mode, tracks_csv, publish, realtime, json } = o;
    let mut config = match &config_path {
        Some(p) => crate::cli::load_agent_config(p)?,
        None => AgentConfig::default(),
    };
    if let Some(m) = mode {
        config.pipeline.mode = m;
    }
    let bag = Bag::open(&bag_path).map_err(|e| BadInput(e.to_string()))?;
    let pipeline = Pipeline::new(config.pipeline.clone()).map_err(|e| BadInput(e.to_string()))?;
    let mut sink = if publish {
        let identity = config.identity().map_err(|e| BadInput(e.to_string()))?;
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
        let run_id = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
        let publisher = rt.block_on(Publisher::open(&config.zenoh, identity, run_id))?;
        if !rt.block_on(publisher.wait_for_subscriber(std::time::Duration::from_secs(5))) {
            tracing::warn!("no subscriber on the tracks key after 5 s; publishing anyway (late subscribers recover from the cache)");
        }
        Sink::Publish(Box::new(Runner::new(pipeline, publisher, config.agent.status_period_ms)), rt)
    } else {
        Sink::Local(Box::new(pipeline))
    };
    let mut csv = match &tracks_csv {
        Some(p) => {
            let mut w = BufWriter::new(File::create(p).with_context(|| format!("cannot create {}", p.display()))?);
            writeln!(w, "{}", eval::TRACK_CSV_HEADER)?;
            Some(w)
        }
        None => None,
    };
    let mut progress = Progress::new(bag.total_bytes());
    let started = Instant::now();
    let mut replay = Replay::new(&bag, &config.ros);
    let mut clock = Playback::default();
    let mut s = ReplaySummary { bag: bag_path.display().to_string(), ..ReplaySummary::default() };
    let (mut ids, mut person_ids) = (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
    for p in replay.by_ref() {
        let mut frame = p.frame();
        if realtime {
            frame.stamp_ns = clock.pace(p.stamp_ns);
        }
        let Some(out) = sink.process(&frame) else { continue };
        s.first_stamp_ns.get_or_insert(p.stamp_ns);
        s.last_stamp_ns = Some(p.stamp_ns);
        s.track_rows += out.tracks.len() as u64;
        for t in &out.tracks {
            ids.insert(t.id);
            if t.label == Label::Person {
                person_ids.insert(t.id);
            }
        }
        if let Some(w) = csv.as_mut() {
            eval::write_csv_rows(w, out.stamp_ns, &config.agent.robot_id, &out.tracks)?;
        }
        progress.tick(bag.read_bytes(), sink.pipeline().counters().frames_processed);
    }
    progress.done(sink.pipeline().counters().frames_processed);
    if let Some(mut w) = csv {
        w.flush()?;
    }
    let c = sink.pipeline().counters();
    s.frames_processed = c.frames_processed;
    s.frames_rejected = c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp;
    s.messages = *replay.messages();
    s.intake = *replay.intake();
    s.pairing = *replay.pairing();
    s.tracks = ids.len();
    s.person_tracks = person_ids.len();
    s.wall_secs = started.elapsed().as_secs_f64();
    s.scans_per_sec = s.pairing.paired as f64 / s.wall_secs.max(1e-9);
    s.bag_error = replay.error().map(|e| e.to_string());
    if let Sink::Publish(runner, rt) = sink {
        let summary = rt.block_on(runner.finish())?;
        tracing::info!(published = summary.frames_published, errors = summary.publish_errors, "published");
    }
    if json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        s.print();
        if let Some(p) = &tracks_csv {
            println!("tracks written to {}", p.display());
        }
    }
    if s.pairing.paired == 0
        && let Some(e) = &s.bag_error
    {
        return Err(BadInput(format!("no scan could be read: {e}")).into());
    }
    Ok(())
}

/// `--realtime`: waits until a scan's time has come at the recorded pace and gives its
/// new stamp, the wall clock at which the first scan was played plus its offset.
#[derive(Debug, Default)]
struct Playback {
    /// Wall time and bag stamp of the first scan.
    start: Option<(Instant, i64, i64)>,
}

impl Playback {
    fn pace(&mut self, stamp_ns: i64) -> i64 {
        let now_ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0);
        let &mut (wall, first, first_now) = self.start.get_or_insert((Instant::now(), stamp_ns, now_ns));
        let offset = stamp_ns.saturating_sub(first).max(0) as u64;
        let due = wall + std::time::Duration::from_nanos(offset);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        first_now.saturating_add(offset as i64)
    }
}

/// A one-line progress bar on stderr when it is a terminal.
struct Progress {
    total: u64,
    on: bool,
    started: Instant,
    last: Option<Instant>,
}

impl Progress {
    fn new(total: u64) -> Self {
        Self { total: total.max(1), on: std::io::stderr().is_terminal(), started: Instant::now(), last: None }
    }

    fn tick(&mut self, read: u64, scans: u64) {
        if !self.on || self.last.is_some_and(|t| t.elapsed().as_millis() < 100) {
            return;
        }
        self.draw(read, scans);
    }

    fn draw(&mut self, read: u64, scans: u64) {
        self.last = Some(Instant::now());
        let f = (read as f64 / self.total as f64).clamp(0.0, 1.0);
        let filled = (f * 30.0).round() as usize;
        let rate = scans as f64 / self.started.elapsed().as_secs_f64().max(1e-3);
        eprint!("\r[{}{}] {:5.1}%  {scans} scans  {rate:.0} scans/s ", "#".repeat(filled), "-".repeat(30 - filled), f * 100.0);
    }

    /// The last state, then a new line.
    fn done(&mut self, scans: u64) {
        if self.on {
            self.draw(self.total, scans);
            eprintln!();
        }
    }
}

/// `scene.json` of an export: what the bag's messages are made from.
#[derive(Debug, Serialize)]
struct SceneFile {
    /// The panorama the boxes are on.
    panorama_width_px: f64,
    /// Little-endian f32 x, y, z of every frame's points, in order, in `points.bin`.
    points_file: &'static str,
    frames: Vec<SceneFrame>,
}

#[derive(Debug, Serialize)]
struct SceneFrame {
    stamp_ns: i64,
    /// The SLAM pose of the LiDAR in the map frame.
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
    points: usize,
    boxes: Vec<SceneBox>,
}

#[derive(Debug, Serialize)]
struct SceneBox {
    u_min: f64,
    u_max: f64,
    label: &'static str,
    score: f32,
}

/// The simulated sensor data, written for an outside tool to turn into a bag.
pub struct SceneExport {
    dir: PathBuf,
    points: BufWriter<File>,
    scene: SceneFile,
}

impl SceneExport {
    pub fn create(dir: &Path, camera: &CameraConfig, frames: u32) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join("points.bin");
        let points = BufWriter::new(File::create(&path).with_context(|| format!("cannot create {}", path.display()))?);
        let scene = SceneFile {
            panorama_width_px: camera.panorama_width_px,
            points_file: "points.bin",
            frames: Vec::with_capacity(frames as usize),
        };
        Ok(Self { dir: dir.to_path_buf(), points, scene })
    }

    pub fn frame(&mut self, f: &SimFrame) -> anyhow::Result<()> {
        for p in &f.points_in_map {
            for v in p {
                self.points.write_all(&v.to_le_bytes())?;
            }
        }
        let t = f.map_from_lidar.translation.vector;
        let q = f.map_from_lidar.rotation.coords;
        self.scene.frames.push(SceneFrame {
            stamp_ns: f.stamp_ns,
            position: [t.x, t.y, t.z],
            orientation_xyzw: [q.x, q.y, q.z, q.w],
            points: f.points_in_map.len(),
            boxes: f.boxes.iter().map(|b| SceneBox { u_min: b.u_min, u_max: b.u_max, label: b.label.as_str(), score: b.score }).collect(),
        });
        Ok(())
    }

    pub fn finish(mut self) -> anyhow::Result<()> {
        self.points.flush()?;
        let path = self.dir.join("scene.json");
        std::fs::write(&path, serde_json::to_vec(&self.scene)?).with_context(|| format!("cannot write {}", path.display()))?;
        Ok(())
    }
}
