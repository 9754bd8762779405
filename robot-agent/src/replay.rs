//! `robot-agent replay`: a ROS 2 bag through the same source, runner and pipeline as a
//! live robot, to a CSV and/or Zenoh, with a progress bar and a summary.

use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use robot_agent::{AgentConfig, Bag, BagSource, IntakeCounters, MessageCounters, NullSink, Publisher, Runner, Sink, drive};
use serde::Serialize;
use sitetrack_common::{Clock, WallClock};
use sitetrack_perception::{Label, Mode, PairingCounters, Pipeline};
use sitetrack_sim::{TRACK_CSV_HEADER, write_track_csv_rows};

use crate::cli::BadInput;

/// `robot-agent replay`'s arguments.
#[derive(Debug)]
pub struct ReplayOptions {
    /// A rosbag2 folder or an .mcap file.
    pub bag: PathBuf,
    /// The agent configuration file.
    pub config: Option<PathBuf>,
    /// Overrides the configuration's mode.
    pub mode: Option<Mode>,
    /// Where to write the tracks as CSV.
    pub tracks_csv: Option<PathBuf>,
    /// Publish over Zenoh as `run` does.
    pub publish: bool,
    /// Play at the recorded pace, restamped from now.
    pub realtime: bool,
    /// Print the summary as JSON.
    pub json: bool,
}

/// Runs a replay.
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
    let identity = config.identity().map_err(|e| BadInput(e.to_string()))?;
    let mut csv = match &tracks_csv {
        Some(p) => {
            let mut w = BufWriter::new(File::create(p).with_context(|| format!("cannot create {}", p.display()))?);
            writeln!(w, "{TRACK_CSV_HEADER}")?;
            Some(w)
        }
        None => None,
    };
    // Zenoh's runtime needs tokio's multi-thread scheduler.
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let period = config.agent.status_period();
    let mut s = rt.block_on(async {
        if publish {
            let run_id = WallClock.now_ns().max(0).unsigned_abs();
            let publisher = Publisher::open(&config.zenoh, &identity, run_id).await?;
            if !publisher.wait_for_subscriber(Duration::from_secs(5)).await {
                tracing::warn!("no subscriber on the tracks key after 5 s; publishing anyway (late subscribers recover from the cache)");
            }
            // The camera's thumbnails (`[panorama_thumbnail]`), as `run` sends them.
            let thumbnails = match config.panorama_thumbnail.enabled {
                true => Some(robot_agent::camera::ThumbnailTap::new(
                    config.panorama_thumbnail.clone(),
                    publisher.thumbnail_sink(&identity).await?,
                )),
                false => None,
            };
            let runner = Runner::new(pipeline, publisher, WallClock, identity, run_id, period);
            play(runner, &bag, &config, realtime, csv.as_mut(), thumbnails).await
        } else {
            let runner = Runner::new(pipeline, NullSink, WallClock, identity, 0, period);
            play(runner, &bag, &config, realtime, csv.as_mut(), None).await
        }
    })?;
    s.bag = bag_path.display().to_string();
    if let Some(mut w) = csv {
        w.flush()?;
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

/// The bag through the runner; the summary of what was used and dropped.
async fn play<S: Sink>(
    mut runner: Runner<S>,
    bag: &Bag,
    config: &AgentConfig,
    realtime: bool,
    mut csv: Option<&mut BufWriter<File>>,
    thumbnails: Option<robot_agent::camera::ThumbnailTap>,
) -> anyhow::Result<ReplaySummary> {
    let mut source = BagSource::new(bag, &config.ros, realtime.then_some(WallClock));
    if let Some(stage) = robot_agent::camera::camera_stage(config, thumbnails).map_err(BadInput)? {
        source.set_camera(stage);
    }
    let mut progress = Progress::new(bag.total_bytes());
    let started = Instant::now();
    let mut s = ReplaySummary::default();
    let (mut ids, mut person_ids) = (BTreeSet::new(), BTreeSet::new());
    let mut write_error = None;
    let mut scans = 0u64;
    drive(&mut runner, &mut source, std::future::pending(), |out| {
        scans += 1;
        s.first_stamp_ns.get_or_insert(out.stamp_ns);
        s.last_stamp_ns = Some(out.stamp_ns);
        s.track_rows += out.tracks.len() as u64;
        for t in &out.tracks {
            ids.insert(t.id);
            if t.label == Label::Person {
                person_ids.insert(t.id);
            }
        }
        if let Some(w) = csv.as_mut()
            && write_error.is_none()
            && let Err(e) = write_track_csv_rows(w, out.stamp_ns, &config.agent.robot_id, &out.tracks)
        {
            write_error = Some(e);
        }
        progress.tick(bag.read_bytes(), scans);
    })
    .await;
    if let Some(e) = write_error {
        return Err(anyhow::Error::new(e).context("cannot write the tracks CSV"));
    }
    let c = *runner.pipeline().counters();
    progress.done(c.frames_processed);
    s.frames_processed = c.frames_processed;
    s.frames_rejected = c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp;
    s.messages = *source.messages();
    s.intake = *source.intake();
    s.pairing = *source.pairing();
    s.tracks = ids.len();
    s.person_tracks = person_ids.len();
    s.wall_secs = started.elapsed().as_secs_f64();
    s.scans_per_sec = s.pairing.paired as f64 / s.wall_secs.max(1e-9);
    s.bag_error = source.error().map(|e| e.to_string());
    let summary = runner.finish().await?;
    tracing::info!(published = summary.frames_published, errors = summary.publish_errors, "replay done");
    Ok(s)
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

/// What a replay did, printed at the end (and as JSON with `--json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplaySummary {
    pub bag: String,
    pub messages: MessageCounters,
    pub intake: IntakeCounters,
    pub pairing: PairingCounters,
    pub frames_processed: u64,
    pub frames_rejected: u64,
    pub track_rows: u64,
    pub tracks: usize,
    pub person_tracks: usize,
    /// Stamps of the first and last scan processed, ns.
    pub first_stamp_ns: Option<i64>,
    pub last_stamp_ns: Option<i64>,
    pub wall_secs: f64,
    pub scans_per_sec: f64,
    /// Why the bag ended early, if it did.
    pub bag_error: Option<String>,
}

impl ReplaySummary {
    fn print(&self) {
        let span = match (self.first_stamp_ns, self.last_stamp_ns) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
            _ => 0.0,
        };
        let (m, i, p) = (&self.messages, &self.intake, &self.pairing);
        println!(
            "replayed {}: {} messages ({} on other topics, {} not CDR), {:.1} s of scans in {:.2} s ({:.0} scans/s)",
            self.bag, m.messages, m.other_topics, m.not_cdr, span, self.wall_secs, self.scans_per_sec
        );
        println!(
            "scans: {} read, {} paired ({} with detections); dropped: {} without a pose, {} in a pose gap, {} out of order",
            p.scans, p.paired, p.with_detections, p.dropped_no_pose, p.dropped_pose_gap, p.dropped_out_of_order
        );
        println!(
            "skipped messages: {} clouds, {} poses, {} detection arrays undecodable, {} of the wrong type; {} invalid and {} out-of-order poses; {} of {} points not finite",
            i.clouds_bad, i.poses_bad, i.detections_bad, i.wrong_type, p.poses_invalid, p.poses_out_of_order, i.points_non_finite, i.points
        );
        println!(
            "pipeline: {} frames, {} rejected; {} tracks ({} labelled person), {} track rows",
            self.frames_processed, self.frames_rejected, self.tracks, self.person_tracks, self.track_rows
        );
        let c = &i.camera;
        if c.images > 0 {
            println!(
                "camera: {} images, {} detected, {} unreadable, {} detector errors",
                c.images, c.detected, c.images_bad, c.detector_errors
            );
        }
        if i.cloud_frame_mismatch > 0 {
            println!("warning: {} clouds are not in the poses' map frame (is the cloud topic registered?)", i.cloud_frame_mismatch);
        }
        if let Some(e) = &self.bag_error {
            println!("warning: the bag ends early: {e}");
        }
    }
}
