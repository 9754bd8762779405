//! The domain vocabulary every crate shares (DESIGN.md §4): ids, labels, motion states.
//! Plain types with no wire detail; [`crate::pb`] converts to and from them.

use serde::{Deserialize, Serialize};

/// A site or robot id: `[a-z0-9_-]{1,64}`, as used in key expressions.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(String);

impl Id {
    /// Checks `text` against `[a-z0-9_-]{1,64}`.
    pub fn parse(text: &str) -> Option<Self> {
        let ok = !text.is_empty()
            && text.len() <= 64
            && text.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
        ok.then(|| Self(text.to_string()))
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
