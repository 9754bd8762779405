//! `robot-agent replay`: a bag's scans, paired, in stamp order ([`Replay`] is an
//! iterator of [`Paired`] scans) and the summary of what was used and dropped.

use serde::Serialize;

use super::bag::{Bag, BagError, BagMessage};
use super::pairing::{Paired, PairingCounters};
use super::{Intake, IntakeCounters, RosConfig};

/// Messages of a bag by what became of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct MessageCounters {
    pub messages: u64,
    /// Messages on topics the configuration does not name (skipped).
    pub other_topics: u64,
    /// Messages on our topics in another encoding than CDR.
    pub not_cdr: u64,
}

/// The paired scans of a bag.
pub struct Replay<'b> {
    messages: Box<dyn Iterator<Item = Result<BagMessage, BagError>> + 'b>,
    intake: Intake,
    counters: MessageCounters,
    done: bool,
    error: Option<BagError>,
    warned: u64,
}

impl std::fmt::Debug for Replay<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Replay")
            .field("intake", &self.intake)
            .field("counters", &self.counters)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl<'b> Replay<'b> {
    pub fn new(bag: &'b Bag, config: &RosConfig) -> Self {
        Self {
            messages: Box::new(bag.messages()),
            intake: Intake::new(config),
            counters: MessageCounters::default(),
            done: false,
            error: None,
            warned: 0,
        }
    }

    pub fn messages(&self) -> &MessageCounters {
        &self.counters
    }

    pub fn intake(&self) -> &IntakeCounters {
        self.intake.counters()
    }

    pub fn pairing(&self) -> &PairingCounters {
        self.intake.pairing()
    }

    /// The error that ended the bag early (a truncated or corrupt file), if any; the
    /// scans before it were all yielded.
    pub fn error(&self) -> Option<&BagError> {
        self.error.as_ref()
    }

    fn take(&mut self, m: BagMessage) {
        self.counters.messages += 1;
        let Some(topic) = self.intake.topic(&m.topic) else {
            self.counters.other_topics += 1;
            return;
        };
        if m.encoding != "cdr" {
            self.counters.not_cdr += 1;
            return;
        }
        if let Err(e) = self.intake.message(topic, m.schema.as_deref(), &m.data) {
            self.warned += 1;
            if self.warned <= 10 {
                tracing::warn!("message at log time {} ns skipped: {e}", m.log_time_ns);
            }
        }
    }
}

impl Iterator for Replay<'_> {
    type Item = Paired;

    fn next(&mut self) -> Option<Paired> {
        loop {
            if let Some(p) = self.intake.next(self.done) {
                return Some(p);
            }
            if self.done {
                return None;
            }
            match self.messages.next() {
                Some(Ok(m)) => self.take(m),
                Some(Err(e)) => {
                    self.error = Some(e);
                    self.done = true;
                }
                None => self.done = true,
            }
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
    pub fn print(&self) {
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
        if i.cloud_frame_mismatch > 0 {
            println!("warning: {} clouds are not in the poses' map frame (is the cloud topic registered?)", i.cloud_frame_mismatch);
        }
        if let Some(e) = &self.bag_error {
            println!("warning: the bag ends early: {e}");
        }
    }
}
