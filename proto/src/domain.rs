//! The domain vocabulary every crate shares (DESIGN.md §4): ids, labels, motion states.
//! Plain types with no wire detail; [`crate::pb`] converts to and from them.

use serde::{Deserialize, Serialize};

/// A site or robot id: `[a-z0-9_-]{1,64}`, as used in key expressions. Shared text: the
/// server keys many maps and every record by robot, and a clone is a count, not a copy.
#[derive(Debug, Clone, Eq, PartialOrd, Ord)]
pub struct Id(std::sync::Arc<str>);

impl std::hash::Hash for Id {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.0.hash(state);
    }
}

impl PartialEq for Id {
    fn eq(&self, other: &Self) -> bool {
        // The same text first (the server hands out one copy per robot), then the bytes.
        std::sync::Arc::ptr_eq(&self.0, &other.0) || self.0 == other.0
    }
}

impl Id {
    /// Checks `text` against `[a-z0-9_-]{1,64}`.
    pub fn parse(text: &str) -> Option<Self> {
        let ok = !text.is_empty()
            && text.len() <= 64
            && text.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
        ok.then(|| Self(text.into()))
    }

    /// The id's text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Id {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Semantic class of a box or a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// Not (yet) labelled by the camera.
    #[default]
    Unknown,
    /// A person: a worker.
    Person,
    /// A vehicle or machine.
    Vehicle,
    /// Any other class the detector reports.
    Other,
}

impl Label {
    /// Every label, in the order of [`Label::index`].
    pub const ALL: [Label; 4] = [Label::Unknown, Label::Person, Label::Vehicle, Label::Other];

    /// Lower-case word used in CSV and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Label::Unknown => "unknown",
            Label::Person => "person",
            Label::Vehicle => "vehicle",
            Label::Other => "other",
        }
    }

    /// Position in [`Label::ALL`], for per-label tables.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Whether a track moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionState {
    /// Faster than the tracker's stationary speed.
    Moving,
    /// Standing still (or held by the camera while the LiDAR lost it).
    Stationary,
}

impl MotionState {
    /// Lower-case word used in CSV and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            MotionState::Moving => "moving",
            MotionState::Stationary => "stationary",
        }
    }
}

/// The on-board safety level, in increasing order of severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyLevel {
    /// Nobody within the caution distance or time to contact.
    #[default]
    Clear,
    /// Someone within the caution distance or time to contact: slow down.
    Caution,
    /// Someone within the stop distance or stop time to contact, or no valid scan.
    Stop,
}

impl SafetyLevel {
    /// Lower-case word used in JSON and diagnostics.
    pub fn as_str(self) -> &'static str {
        match self {
            SafetyLevel::Clear => "clear",
            SafetyLevel::Caution => "caution",
            SafetyLevel::Stop => "stop",
        }
    }
}

/// What set a safety level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyReason {
    /// Nothing near.
    #[default]
    None,
    /// A person's distance to the footprint.
    Distance,
    /// A person's time to contact.
    TimeToContact,
    /// A moving object not (yet) tracked as a person, inside the stop distance.
    MovingObject,
    /// The scan was rejected: fail safe.
    InputFault,
    /// Held by hysteresis after its cause went away.
    Hold,
    /// A person box of the camera on LiDAR points inside the stop distance.
    CameraPerson,
    /// The run has just started: the grid has no memory yet.
    Warmup,
}

impl SafetyReason {
    /// Lower-case word used in JSON and diagnostics.
    pub fn as_str(self) -> &'static str {
        match self {
            SafetyReason::None => "none",
            SafetyReason::Distance => "distance",
            SafetyReason::TimeToContact => "time_to_contact",
            SafetyReason::MovingObject => "moving_object",
            SafetyReason::InputFault => "input_fault",
            SafetyReason::Hold => "hold",
            SafetyReason::CameraPerson => "camera_person",
            SafetyReason::Warmup => "warmup",
        }
    }
}
