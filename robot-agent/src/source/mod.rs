//! Where frames come from: one [`Source`] trait for the simulator ([`SimSource`]), a
//! ROS 2 bag ([`BagSource`]) and live ROS 2 topics ([`LiveRosSource`]), all driven by
//! the same [`crate::drive`] loop.

mod bag;
mod live;

use std::future::Future;
use std::time::Duration;

use sitetrack_common::Clock;
use sitetrack_perception::{CameraConfig, Paired};
use sitetrack_sim::{SimConfig, SimFrame, Simulator};

pub use bag::{Bag, BagError, BagSource, Compression, MessageCounters};
pub use live::{LiveRosSource, bridge_key};

use crate::runner::{Pace, pace};

/// A stream of frames for the pipeline.
pub trait Source {
    /// The next frame, waiting for it if the source paces or listens; `None` once the
    /// source has ended. Cancel-safe: a call dropped before it returns loses no frame.
    fn next(&mut self) -> impl Future<Output = Option<Paired>> + Send;
    /// Input dropped so far before the pipeline saw it: late frames of a paced source,
    /// undecodable messages, scans that could not be paired, a full queue.
    fn dropped(&self) -> u64;
}

/// The simulator as a sensor: frame `k` due and stamped at `start_ns + k / rate`, paced
/// on `clock` when one is given (a frame more than one period late is dropped and
/// counted, so what is published keeps the sensor's schedule), else as fast as the
/// pipeline goes.
#[derive(Debug)]
pub struct SimSource<C> {
    frames: Simulator,
    pending: Option<SimFrame>,
    offset_ns: i64,
    period: Duration,
    clock: Option<C>,
    dropped: u64,
    /// Thumbnails of the rendered camera's panoramas (`[camera_render]`).
    thumbnails: Option<crate::camera::ThumbnailTap>,
    #[cfg_attr(not(feature = "camera"), allow(dead_code))] // no thumbnails without the camera
    panorama_size: (usize, usize),
}

impl<C: Clock> SimSource<C> {
    /// Sends thumbnails of the rendered camera's panoramas to `tap` (the simulator must
    /// render: `[camera_render] enabled`).
    pub fn with_thumbnails(mut self, tap: crate::camera::ThumbnailTap) -> Self {
        self.thumbnails = Some(tap);
        self
    }

    /// A frame leaving the source: its thumbnail is offered, its ground truth dropped.
    fn emit(&mut self, frame: SimFrame) -> Paired {
        #[cfg(feature = "camera")]
        if let (Some(tap), Some(pano)) = (&mut self.thumbnails, &frame.panorama) {
            tap.offer(frame.stamp_ns, pano, self.panorama_size.0, self.panorama_size.1, &frame.boxes);
        }
        frame.into_paired()
    }

    /// Frames of `sim` restamped to start at `start_ns`; with a clock, the frames already
    /// due at more than one period are skipped now, without being processed.
    pub fn new(sim: &SimConfig, camera: &CameraConfig, start_ns: i64, clock: Option<C>) -> Self {
        let period = Duration::from_secs_f64(1.0 / sim.rate_hz);
        let mut frames = Simulator::new(sim.clone(), camera);
        let total = frames.frame_count();
        if let Some(c) = &clock {
            let late_ns = c.now_ns().saturating_sub(start_ns).max(0);
            let skip = (late_ns as f64 * 1e-9 * sim.rate_hz).floor() as usize;
            if skip > 0 {
                frames.by_ref().take(skip).for_each(drop);
            }
            tracing::info!(frames = total, skipped = skip, "simulated source");
        }
        let panorama_size = (camera.panorama_width_px.round().max(1.0) as usize, camera.panorama_height_px.round().max(1.0) as usize);
        Self { frames, pending: None, offset_ns: start_ns - sim.start_stamp_ns, period, clock, dropped: 0, thumbnails: None, panorama_size }
    }
}

impl<C: Clock> Source for SimSource<C> {
    async fn next(&mut self) -> Option<Paired> {
        loop {
            if self.pending.is_none() {
                let mut f = self.frames.next()?;
                f.stamp_ns += self.offset_ns;
                self.pending = Some(f);
            }
            let due_ns = self.pending.as_ref().map_or(0, |f| f.stamp_ns);
            match self.clock.as_ref().map(|c| pace(due_ns, c.now_ns(), self.period)) {
                Some(Pace::Late) => {
                    self.pending = None;
                    self.dropped += 1;
                    // Never hold the thread: a source slower than its own rate would
                    // otherwise drop frames here for ever without seeing a stop.
                    tokio::task::yield_now().await;
                }
                Some(Pace::Wait(w)) => {
                    tokio::time::sleep(w).await;
                    return self.pending.take().map(|f| self.emit(f));
                }
                None => {
                    tokio::task::yield_now().await;
                    return self.pending.take().map(|f| self.emit(f));
                }
            }
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }
}
