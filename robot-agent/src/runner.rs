//! The robot's run loop: a [`Source`]'s frames through the pipeline to a [`Sink`], with
//! the periodic RobotStatus — the part every source shares.
//!
//! [`Runner`] owns the pipeline, the run's identity and seq numbers, and builds the wire
//! messages; it is generic over where they go (Zenoh's [`Publisher`], or a test's
//! vector) and is given its clock, so status timing, seq numbering and what a status
//! reports are tested without a network. [`drive`] is the one loop of every source;
//! [`pace`] is the one pacing rule of paced sources.

use std::future::Future;
use std::time::Duration;

use nalgebra::Isometry3;
use sitetrack_common::{Clock, OffsetClock, WallClock};
use sitetrack_perception::{ConfigError, Frame, FrameOutput, Pipeline, SafetyOutput, TrackReport};
use sitetrack_proto as wire;

use crate::config::{AgentConfig, AgentConfigError, Identity, SourceConfig};
use crate::publish::{PublishError, Publisher};
use crate::ros_out::{RosOutputs, WithRos};
use crate::source::{LiveRosSource, SimSource, Source};

/// Where a runner's messages go.
pub trait Sink {
    /// Sends one processed frame's tracks.
    fn send_frame(&mut self, frame: &wire::TrackFrame) -> impl Future<Output = Result<(), PublishError>> + Send;
    /// Sends a status message.
    fn send_status(&mut self, status: &wire::RobotStatus) -> impl Future<Output = Result<(), PublishError>> + Send;
    /// Sends one scan's safety state (every scan, processed or rejected).
    fn send_safety(&mut self, state: &wire::SafetyState) -> impl Future<Output = Result<(), PublishError>> + Send;
    /// Ends the run (withdraws the robot's presence).
    fn close(self) -> impl Future<Output = Result<(), PublishError>> + Send;
}

/// A sink that drops everything: the pipeline alone (replay to CSV).
#[derive(Debug, Clone, Copy, Default)]
pub struct NullSink;

impl Sink for NullSink {
    async fn send_frame(&mut self, _: &wire::TrackFrame) -> Result<(), PublishError> {
        Ok(())
    }
    async fn send_status(&mut self, _: &wire::RobotStatus) -> Result<(), PublishError> {
        Ok(())
    }
    async fn send_safety(&mut self, _: &wire::SafetyState) -> Result<(), PublishError> {
        Ok(())
    }
    async fn close(self) -> Result<(), PublishError> {
        Ok(())
    }
}

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The configuration cannot be used.
    #[error(transparent)]
    Config(#[from] AgentConfigError),
    /// The pipeline configuration cannot be used.
    #[error(transparent)]
    Pipeline(#[from] ConfigError),
    /// Zenoh failed to open or close.
    #[error(transparent)]
    Zenoh(#[from] PublishError),
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Frames the sink took.
    pub frames_published: u64,
    /// Frames the pipeline rejected (bad stamp, no usable point, bad pose).
    pub frames_rejected: u64,
    /// Frames the sink failed to send.
    pub publish_errors: u64,
    /// Status messages the sink took.
    pub status_published: u64,
    /// Safety states the sink took (one per scan, rejected scans included).
    pub safety_published: u64,
    /// Input the source dropped before the pipeline saw it (late frames of a paced
    /// source, bad messages, unpaired scans, a full queue).
    pub source_dropped: u64,
}

/// What to do with a frame of a paced source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Later than `late_after` past its due time: dropped, so what is published stays on
    /// the sensor's schedule with true stamps.
    Late,
    /// Wait this long (zero: now), then process.
    Wait(Duration),
}

/// The frame due at `due_ns`, at wall time `now_ns`: dropped when more than `late_after`
/// late (a sensor's period: after a stall every frame whose time has passed is dropped
/// at once, without waiting, and the next one is processed on time), else waited for.
pub fn pace(due_ns: i64, now_ns: i64, late_after: Duration) -> Pace {
    if now_ns.saturating_sub(due_ns) > sitetrack_common::nanos(late_after) {
        Pace::Late
    } else {
        Pace::Wait(Duration::from_nanos(due_ns.saturating_sub(now_ns).max(0).unsigned_abs()))
    }
}

/// A pose as sent on the wire.
pub fn pose_to_wire(p: &Isometry3<f64>) -> wire::Pose {
    let t = p.translation.vector;
    let q = p.rotation.coords; // [x, y, z, w]
    wire::Pose { position: [t.x, t.y, t.z], rotation_xyzw: [q[0], q[1], q[2], q[3]] }
}

/// One frame's tracks as a wire `TrackFrame`.
pub fn to_wire(
    id: &Identity,
    run_id: u64,
    seq: u64,
    stamp_ns: i64,
    map_from_lidar: &Isometry3<f64>,
    tracks: &[TrackReport],
) -> wire::TrackFrame {
    wire::TrackFrame {
        run_id,
        site_id: id.site.clone(),
        robot_id: id.robot.clone(),
        seq,
        stamp_ns,
        robot_pose: pose_to_wire(map_from_lidar),
        map_frame_id: id.map_frame_id.clone(),
        tracks: tracks
            .iter()
            .map(|t| wire::Track {
                track_id: t.id,
                label: t.label,
                label_confidence: t.confidence,
                position: [t.x, t.y],
                velocity: [t.vx, t.vy],
                half_width: t.half_width,
                motion_state: t.state,
                life: t.life,
                position_covariance: [t.covariance[0], t.covariance[1], t.covariance[3]],
                lidar_support: t.lidar,
                camera_support: t.camera,
            })
            .collect(),
    }
}

/// One scan's safety output as a wire `SafetyState`.
pub fn safety_to_wire(id: &Identity, run_id: u64, seq: u64, stamp_ns: i64, s: &SafetyOutput) -> wire::SafetyState {
    wire::SafetyState {
        site_id: id.site.clone(),
        robot_id: id.robot.clone(),
        run_id,
        seq,
        stamp_ns,
        level: s.level,
        reason: s.reason,
        nearest_distance_m: s.nearest.map(|n| n.distance_m),
        nearest_track_id: s.nearest.and_then(|n| n.track_id),
        nearest_position: s.nearest.map_or([0.0; 2], |n| [n.x, n.y]),
        time_to_contact_s: s.time_to_contact_s,
        speed_limit_mps: s.speed_limit_mps,
        robot_speed_mps: s.robot_speed_mps,
        persons_in_caution: s.persons_in_caution,
    }
}

/// Frames through the pipeline to the sink, with the periodic RobotStatus.
#[derive(Debug)]
pub struct Runner<S, C = WallClock> {
    pipeline: Pipeline,
    sink: S,
    clock: C,
    identity: Identity,
    run_id: u64,
    next_seq: u64,
    status_period: Duration,
    last_status_ns: i64,
    period_frames: u64,
    period_total_ms: f64,
    period_max_ms: f64,
    last_pose: Isometry3<f64>,
    last_stamp_ns: i64,
    summary: RunSummary,
}

impl<S: Sink, C: Clock> Runner<S, C> {
    /// A runner whose frames carry `run_id` and seq numbers from 0; the first status
    /// goes out one `status_period` after now.
    pub fn new(pipeline: Pipeline, sink: S, clock: C, identity: Identity, run_id: u64, status_period: Duration) -> Self {
        let now = clock.now_ns();
        Self {
            pipeline,
            sink,
            clock,
            identity,
            run_id,
            next_seq: 0,
            status_period,
            last_status_ns: now,
            period_frames: 0,
            period_total_ms: 0.0,
            period_max_ms: 0.0,
            last_pose: Isometry3::identity(),
            last_stamp_ns: 0,
            summary: RunSummary::default(),
        }
    }

    /// The pipeline, for its counters.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// What the run did so far.
    pub fn summary(&self) -> &RunSummary {
        &self.summary
    }

    /// The period of the status messages.
    pub fn status_period(&self) -> Duration {
        self.status_period
    }

    /// Runs one frame through the pipeline, sends its tracks, and sends a status when
    /// one is due. Rejected frames and send errors are counted and logged. Returns the
    /// pipeline's output, `None` for a rejected frame.
    pub async fn handle(&mut self, frame: &Frame<'_>) -> Option<FrameOutput> {
        let started = self.clock.now_ns();
        let output = match self.pipeline.process(frame) {
            Ok(out) => {
                let ms = self.clock.now_ns().saturating_sub(started).max(0) as f64 * 1e-6;
                self.period_frames += 1;
                self.period_total_ms += ms;
                self.period_max_ms = self.period_max_ms.max(ms);
                self.last_pose = *frame.map_from_lidar;
                self.last_stamp_ns = frame.stamp_ns;
                // The seq is used even if the send fails: it is never reused.
                let seq = self.next_seq;
                self.next_seq += 1;
                // The safety state first: it is what the robot's controller waits for.
                self.send_safety(seq, frame.stamp_ns, &out.safety).await;
                let wire = to_wire(&self.identity, self.run_id, seq, frame.stamp_ns, frame.map_from_lidar, &out.tracks);
                match self.sink.send_frame(&wire).await {
                    Ok(()) => self.summary.frames_published += 1,
                    Err(e) => {
                        self.summary.publish_errors += 1;
                        tracing::warn!("{e}");
                    }
                }
                Some(out)
            }
            Err(e) => {
                self.summary.frames_rejected += 1;
                tracing::warn!("frame at {} ns: {e}", frame.stamp_ns);
                let fault = self.pipeline.safety_fault();
                self.send_safety(self.next_seq, frame.stamp_ns, &fault).await;
                None
            }
        };
        self.status_if_due().await;
        output
    }

    async fn send_safety(&mut self, seq: u64, stamp_ns: i64, s: &SafetyOutput) {
        let state = safety_to_wire(&self.identity, self.run_id, seq, stamp_ns, s);
        match self.sink.send_safety(&state).await {
            Ok(()) => self.summary.safety_published += 1,
            Err(e) => tracing::warn!("safety state not sent: {e}"),
        }
    }

    /// What the source has dropped so far, for the status's `frames_dropped`.
    pub fn set_source_dropped(&mut self, dropped: u64) {
        self.summary.source_dropped = dropped;
    }

    /// The status message as of now.
    pub fn status(&self) -> wire::RobotStatus {
        let elapsed_s = (self.clock.now_ns().saturating_sub(self.last_status_ns).max(1)) as f64 * 1e-9;
        let c = self.pipeline.counters();
        wire::RobotStatus {
            site_id: self.identity.site.clone(),
            robot_id: self.identity.robot.clone(),
            stamp_ns: self.last_stamp_ns,
            robot_pose: pose_to_wire(&self.last_pose),
            map_frame_id: self.identity.map_frame_id.clone(),
            frame_rate_hz: self.period_frames as f64 / elapsed_s,
            latencies: vec![wire::StageLatency {
                stage: "pipeline".into(),
                mean_ms: if self.period_frames > 0 { self.period_total_ms / self.period_frames as f64 } else { 0.0 },
                max_ms: self.period_max_ms,
            }],
            counters: wire::InputCounters {
                frames_processed: c.frames_processed,
                frames_rejected: c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp,
                points_non_finite: c.points_non_finite,
                points_out_of_band: c.points_out_of_band,
                points_out_of_grid: c.points_out_of_grid,
                boxes_invalid: c.boxes_invalid,
                frames_dropped: self.summary.publish_errors + self.summary.source_dropped,
            },
            agent_version: env!("CARGO_PKG_VERSION").into(),
            last_seq: self.next_seq.saturating_sub(1),
            run_id: self.run_id,
        }
    }

    /// Sends a RobotStatus if its period has passed since the last one.
    pub async fn status_if_due(&mut self) {
        let now = self.clock.now_ns();
        if now.saturating_sub(self.last_status_ns) < sitetrack_common::nanos(self.status_period) {
            return;
        }
        let status = self.status();
        match self.sink.send_status(&status).await {
            Ok(()) => self.summary.status_published += 1,
            // Logged only: `publish_errors` counts frames, which statuses report as dropped.
            Err(e) => tracing::warn!("status not sent: {e}"),
        }
        self.last_status_ns = now;
        (self.period_frames, self.period_total_ms, self.period_max_ms) = (0, 0.0, 0.0);
    }

    /// Closes the sink (for Zenoh: the liveliness token goes away).
    pub async fn finish(self) -> Result<RunSummary, PublishError> {
        self.sink.close().await?;
        tracing::info!(summary = ?self.summary, "agent stopped");
        Ok(self.summary)
    }
}

/// Runs `source` through `runner` until the source ends or `stop` resolves; `each` sees
/// every frame the pipeline accepted. Statuses keep their period while the source is
/// silent (sources are cancel-safe).
pub async fn drive<So: Source, S: Sink, C: Clock>(
    runner: &mut Runner<S, C>,
    source: &mut So,
    stop: impl Future<Output = ()>,
    mut each: impl FnMut(&FrameOutput),
) {
    tokio::pin!(stop);
    loop {
        let tick = runner.status_period();
        tokio::select! {
            biased;
            _ = &mut stop => break,
            next = source.next() => match next {
                Some(p) => {
                    runner.set_source_dropped(source.dropped());
                    if let Some(out) = runner.handle(&p.frame()).await {
                        each(&out);
                    }
                }
                None => break,
            },
            _ = tokio::time::sleep(tick) => {}
        }
        runner.set_source_dropped(source.dropped());
        runner.status_if_due().await;
    }
    runner.set_source_dropped(source.dropped());
}

/// Runs the configured source until it ends or `stop` resolves, publishing every frame;
/// the run's id and the simulator's first stamp are the wall clock when the session is
/// open.
/// A process running one agent prints a [`sitetrack_common::listening_line`] on stdout
/// for every endpoint its session listens on.
pub async fn run(config: &AgentConfig, stop: impl Future<Output = ()>) -> Result<RunSummary, AgentError> {
    run_with(config, None, stop, true).await
}

/// [`run`] with frame `k` of the simulator due and stamped at `start_ns + k / rate`
/// (ns since the UNIX epoch; `None`: when the Zenoh session is open), which is also the
/// run's id. Robots of one simulated scene share a start so they see the same workers
/// at the same stamps; frames already due when the session opens are skipped.
pub async fn run_from(config: &AgentConfig, start_ns: Option<i64>, stop: impl Future<Output = ()>) -> Result<RunSummary, AgentError> {
    run_with(config, start_ns, stop, false).await
}

async fn run_with(
    config: &AgentConfig,
    start_ns: Option<i64>,
    stop: impl Future<Output = ()>,
    announce: bool,
) -> Result<RunSummary, AgentError> {
    let identity = config.identity()?;
    let pipeline = Pipeline::new(config.pipeline.clone())?;
    let clock = OffsetClock::new(WallClock, config.agent.clock_offset_ns());
    let start_ns = start_ns.map_or_else(|| clock.now_ns(), |s| s.saturating_add(config.agent.clock_offset_ns()));
    let publisher = Publisher::open(&config.zenoh, &identity, start_ns.max(0).unsigned_abs()).await?;
    if announce {
        for e in publisher.endpoints().await {
            println!("{}", sitetrack_common::listening_line("zenoh", &e));
        }
    }
    tracing::info!(site = %identity.site, robot = %identity.robot, "agent publishing");
    let run_id = start_ns.max(0).unsigned_abs();
    let period = config.agent.status_period();
    match &config.source {
        SourceConfig::Sim { sim, realtime } => {
            let mut source = SimSource::new(sim, &config.pipeline.camera, start_ns, realtime.then_some(clock));
            if config.panorama_thumbnail.enabled && sim.camera_render.enabled {
                let sink = publisher.thumbnail_sink(&identity).await?;
                source = source.with_thumbnails(crate::camera::ThumbnailTap::new(config.panorama_thumbnail.clone(), sink));
            }
            let mut runner = Runner::new(pipeline, publisher, clock, identity, run_id, period);
            drive(&mut runner, &mut source, stop, |_| {}).await;
            Ok(runner.finish().await?)
        }
        SourceConfig::Ros2 { namespace, zenoh, queue_messages } => {
            let thumbnails = if config.panorama_thumbnail.enabled {
                Some(crate::camera::ThumbnailTap::new(config.panorama_thumbnail.clone(), publisher.thumbnail_sink(&identity).await?))
            } else {
                None
            };
            let camera =
                crate::camera::camera_stage(config, thumbnails).map_err(|message| PublishError { context: "camera path", message })?;
            let mut source = LiveRosSource::open(&config.ros, namespace, zenoh, *queue_messages, camera).await?;
            let summary = if config.ros.publish_outputs {
                let height = config.pipeline.fusion.person_height_m;
                let outputs = RosOutputs::open(source.session(), &config.ros, namespace, height).await?;
                let sink = WithRos::new(publisher, outputs, &identity.map_frame_id);
                let mut runner = Runner::new(pipeline, sink, clock, identity, run_id, period);
                drive(&mut runner, &mut source, stop, |_| {}).await;
                runner.finish().await
            } else {
                let mut runner = Runner::new(pipeline, publisher, clock, identity, run_id, period);
                drive(&mut runner, &mut source, stop, |_| {}).await;
                runner.finish().await
            };
            source.close().await;
            Ok(summary?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_common::ManualClock;
    use sitetrack_perception::{Label, MotionState, PipelineConfig};

    const PERIOD: Duration = Duration::from_millis(100);

    #[test]
    fn pace_drops_what_a_stall_missed_and_then_keeps_the_schedule() {
        let period = 100_000_000;
        assert_eq!(pace(1_000, 0, PERIOD), Pace::Wait(Duration::from_nanos(1_000)));
        assert_eq!(pace(0, 50_000_000, PERIOD), Pace::Wait(Duration::ZERO), "half a period late: still processed");
        assert_eq!(pace(0, 250_000_000, PERIOD), Pace::Late);
        assert_eq!(pace(0, i64::MAX, Duration::MAX), Pace::Wait(Duration::ZERO), "never late");
        // A 1 s stall at frame 5 of a 10 Hz source, then frames that take 10 ms: the frames
        // due during the stall are dropped, and every later frame is processed.
        let (mut now, mut processed, mut dropped) = (0i64, Vec::new(), 0);
        for k in 0..40i64 {
            match pace(k * period, now, PERIOD) {
                Pace::Late => dropped += 1,
                Pace::Wait(w) => {
                    now += w.as_nanos() as i64 + 10_000_000 + if k == 5 { 1_000_000_000 } else { 0 };
                    processed.push(k);
                }
            }
        }
        assert_eq!(dropped, 9, "frames 6..=14, due while frame 5 took 1.01 s");
        assert!(processed.ends_with(&(15..40).collect::<Vec<_>>()), "{processed:?}");
    }

    #[test]
    fn wire_frame_carries_the_report() {
        let id = Identity { site: wire::Id::parse("s").unwrap(), robot: wire::Id::parse("r1").unwrap(), map_frame_id: "map".into() };
        let pose = Isometry3::new(nalgebra::Vector3::new(1.0, 2.0, 0.5), nalgebra::Vector3::new(0.0, 0.0, 0.3));
        let t = TrackReport {
            id: 4,
            label: Label::Person,
            confidence: 0.8,
            x: 3.0,
            y: 4.0,
            vx: 0.5,
            vy: -0.1,
            half_width: 0.3,
            state: MotionState::Moving,
            life: 9,
            covariance: [0.1, 0.01, 0.01, 0.2],
            lidar: true,
            camera: true,
        };
        let f = to_wire(&id, 5, 12, 99, &pose, &[t]);
        let back = wire::TrackFrame::decode(&f.encode()).unwrap();
        assert_eq!((back.run_id, back.seq), (5, 12));
        assert!((back.robot_pose.yaw() - 0.3).abs() < 1e-9);
        let w = back.tracks[0];
        assert_eq!((w.track_id, w.label, w.motion_state), (4, Label::Person, MotionState::Moving));
        assert_eq!(w.position_covariance, [0.1, 0.01, 0.2]);
    }

    /// Keeps what it is sent; fails the frames whose seq is listed.
    #[derive(Debug, Default)]
    struct VecSink {
        frames: Vec<wire::TrackFrame>,
        statuses: Vec<wire::RobotStatus>,
        safety: Vec<wire::SafetyState>,
        fail_seq: Vec<u64>,
    }

    impl Sink for &mut VecSink {
        async fn send_frame(&mut self, frame: &wire::TrackFrame) -> Result<(), PublishError> {
            if self.fail_seq.contains(&frame.seq) {
                return Err(PublishError { context: "test", message: "refused".into() });
            }
            self.frames.push(frame.clone());
            Ok(())
        }
        async fn send_status(&mut self, status: &wire::RobotStatus) -> Result<(), PublishError> {
            self.statuses.push(status.clone());
            Ok(())
        }
        async fn send_safety(&mut self, state: &wire::SafetyState) -> Result<(), PublishError> {
            self.safety.push(state.clone());
            Ok(())
        }
        async fn close(self) -> Result<(), PublishError> {
            Ok(())
        }
    }

    fn block_on<F: Future>(f: F) -> F::Output {
        tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime").block_on(f)
    }

    #[test]
    fn the_runner_numbers_frames_never_reuses_a_seq_and_reports_status_on_its_clock() {
        let sim = sitetrack_sim::SimConfig { duration_secs: 3.0, ..sitetrack_sim::SimConfig::default() };
        let config = PipelineConfig::default();
        let frames: Vec<_> = sitetrack_sim::Simulator::new(sim, &config.camera).collect();
        let clock = ManualClock::new(1_000);
        let id = Identity { site: wire::Id::parse("s").unwrap(), robot: wire::Id::parse("r").unwrap(), map_frame_id: "map".into() };
        let mut sink = VecSink { fail_seq: vec![3], ..VecSink::default() };
        let summary = block_on(async {
            let mut runner = Runner::new(Pipeline::new(config).unwrap(), &mut sink, clock.clone(), id, 77, Duration::from_secs(1));
            for (k, f) in frames.iter().enumerate() {
                clock.advance(PERIOD);
                runner.set_source_dropped(k as u64 / 10);
                runner.handle(&f.frame()).await;
                if k == 4 {
                    // A frame the pipeline rejects (its stamp goes back) takes no seq.
                    assert!(runner.handle(&frames[0].frame()).await.is_none());
                }
            }
            runner.finish().await.unwrap()
        });
        let n = frames.len() as u64;
        assert_eq!(summary.frames_published, n - 1, "seq 3 failed to send");
        // A safety state for every scan, the rejected one too (failing safe, with the seq
        // the next frame takes), and for the frame whose tracks failed to send.
        assert_eq!(summary.safety_published, n + 1);
        let safety_seqs: Vec<u64> = sink.safety.iter().map(|s| s.seq).collect();
        assert_eq!(&safety_seqs[..7], &[0, 1, 2, 3, 4, 5, 5]);
        assert_eq!((sink.safety[5].level, sink.safety[5].reason), (wire::SafetyLevel::Stop, wire::SafetyReason::InputFault));
        assert!(sink.safety.iter().all(|s| s.run_id == 77 && s.robot_id.as_str() == "r"));
        assert_eq!((summary.frames_rejected, summary.publish_errors), (1, 1));
        let seqs: Vec<u64> = sink.frames.iter().map(|f| f.seq).collect();
        assert_eq!(seqs, (0..n).filter(|&s| s != 3).collect::<Vec<_>>());
        assert!(sink.frames.iter().all(|f| f.run_id == 77));
        // 30 frames, 100 ms apart on the runner's clock, a status every second.
        assert_eq!(sink.statuses.len(), 3, "{:?}", sink.statuses.iter().map(|s| s.last_seq).collect::<Vec<_>>());
        let s = &sink.statuses[0];
        assert_eq!((s.last_seq, s.run_id), (9, 77), "10 frames in the first second");
        assert!((s.frame_rate_hz - 10.0).abs() < 1e-9, "10 frames were processed in the second: {}", s.frame_rate_hz);
        assert_eq!(s.counters.frames_rejected, 1);
        assert_eq!(s.counters.frames_dropped, 1, "the failed send; the source had dropped nothing yet");
        assert_eq!(sink.statuses[2].counters.frames_dropped, 1 + 2);
    }

    #[test]
    fn drive_runs_a_source_to_its_end_and_counts_what_it_dropped() {
        let sim = sitetrack_sim::SimConfig { duration_secs: 2.0, ..sitetrack_sim::SimConfig::default() };
        let config = PipelineConfig::default();
        let id = Identity { site: wire::Id::parse("s").unwrap(), robot: wire::Id::parse("r").unwrap(), map_frame_id: "map".into() };
        let mut sink = VecSink::default();
        let clock = ManualClock::new(0);
        let (outputs, summary) = block_on(async {
            let mut runner = Runner::new(Pipeline::new(config.clone()).unwrap(), &mut sink, clock, id, 1, Duration::from_secs(1));
            let mut source = SimSource::new(&sim, &config.camera, 5_000_000_000, None::<ManualClock>);
            let mut outputs = 0;
            drive(&mut runner, &mut source, std::future::pending(), |_| outputs += 1).await;
            (outputs, runner.finish().await.unwrap())
        });
        assert_eq!(outputs, 20);
        assert_eq!(summary.frames_published, 20);
        assert_eq!(summary.source_dropped, 0);
        assert_eq!(sink.frames[0].stamp_ns, 5_000_000_000, "restamped from the given start");
    }
}
