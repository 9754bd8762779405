//! The one scene description (DESIGN.md §4): structure, workers and machines with their
//! waypoints, speeds and dwells, the detector's behaviour, the camera's calibration error,
//! SLAM faults and the robot's own legs, as TOML.
//!
//! Ranges (`[lo, hi]`) are drawn per seed: a worker's speed per leg, his dwell per stop,
//! where in his round he starts, the waypoints' jitter. The named scenes of
//! `robot-agent eval --scenes` are files in `sim/scenes/`, compiled in; a path to a
//! `.toml` file of the same form works wherever a name does.

use serde::{Deserialize, Serialize};

use crate::sim::Scene;

/// A route walked back and forth along its waypoints (0, 1, .., n-1, n-2, .., 0, 1, ..).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Route {
    /// Waypoints on the floor, scene frame, metres (one waypoint: stands there).
    pub path: Vec<[f64; 2]>,
    /// Walking speed, drawn per leg, m/s.
    pub speed_mps: [f64; 2],
    /// Dwell at each waypoint, drawn per stop, seconds (one range per waypoint; the last
    /// range serves waypoints without one).
    pub dwell_s: Vec<[f64; 2]>,
    /// How far into his round he is at the first frame, drawn per seed, seconds.
    pub phase_s: [f64; 2],
    /// Stands at the first waypoint from the first frame for this long, then goes on
    /// (seconds; 0: starts at the drawn phase instead).
    pub start_still_s: f64,
}

impl Default for Route {
    fn default() -> Self {
        Self { path: Vec::new(), speed_mps: [0.7, 1.0], dwell_s: vec![[2.0, 4.0]], phase_s: [0.0, 8.0], start_still_s: 0.0 }
    }
}

/// A moving machine (a dumper, a forklift): an upright box driven along its route, never a
/// person. The detector gives it no box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MachineSpec {
    /// Where it drives; it faces along its leg.
    pub route: Route,
    /// Length along its heading, metres.
    pub length_m: f64,
    /// Width across its heading, metres.
    pub width_m: f64,
    /// Height, metres.
    pub height_m: f64,
}

impl Default for MachineSpec {
    fn default() -> Self {
        Self {
            route: Route { speed_mps: [0.8, 1.2], dwell_s: vec![[3.0, 6.0]], ..Route::default() },
            length_m: 2.0,
            width_m: 1.2,
            height_m: 1.8,
        }
    }
}

/// A worker bent over at his work: the detector misses him for seconds at a time (misses
/// correlated in time) and the LiDAR sees a lower body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BentOverSpec {
    /// Bends per second while a worker dwells (Poisson; 0: never).
    pub rate_hz: f64,
    /// How long a bend lasts, drawn per bend, seconds.
    pub duration_s: [f64; 2],
    /// His height while bent, metres.
    pub height_m: f64,
}

impl Default for BentOverSpec {
    fn default() -> Self {
        Self { rate_hz: 0.0, duration_s: [1.0, 3.0], height_m: 1.1 }
    }
}

/// How the camera really sits compared with the calibration the pipeline is given: the
/// simulator renders boxes with the calibration moved by this (camera frame, z up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CameraErrorSpec {
    /// Rotation about the camera's optical axis (up), radians.
    pub yaw_rad: f64,
    /// Height above the calibrated position, metres.
    pub height_m: f64,
}

/// SLAM faults on top of the per-frame noise: drift that grows, then a loop closure that
/// takes it back at once (a pose jump).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SlamFaultSpec {
    /// Drift of the SLAM position, m/s (0: none), along `drift_heading_deg` (map frame).
    pub drift_mps: f64,
    /// Direction of the drift, degrees.
    pub drift_heading_deg: f64,
    /// At this time the SLAM closes its loop: the accumulated drift is gone in one frame
    /// and `jump_m` is left instead (seconds; 0: never).
    pub jump_at_s: f64,
    /// Offset left after the jump, metres (x, y, map frame).
    pub jump_m: [f64; 2],
}

/// The robot's legs in its own scan: four legs beside the LiDAR that swing as it walks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LegsSpec {
    /// Whether the scan sees them (the paper's LiDAR sat high enough not to).
    pub enabled: bool,
    /// Hips ahead of and behind the LiDAR, metres.
    pub half_length_m: f64,
    /// Hips left and right of the LiDAR, metres.
    pub half_width_m: f64,
    /// A leg's thickness, metres.
    pub thickness_m: f64,
    /// Hip height below the LiDAR, metres.
    pub hip_below_lidar_m: f64,
    /// Fore-and-aft swing of a foot at a walk, metres.
    pub swing_m: f64,
}

impl Default for LegsSpec {
    fn default() -> Self {
        Self { enabled: false, half_length_m: 0.3, half_width_m: 0.17, thickness_m: 0.08, hip_below_lidar_m: 0.03, swing_m: 0.1 }
    }
}

/// One scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneSpec {
    /// Name in reports.
    pub name: String,
    /// Walls, piles, the poster, the size of people (default: the paper's corridor).
    pub structure: Scene,
    /// Every waypoint moved per seed by up to this much in x and in y, metres.
    pub position_jitter_m: f64,
    /// The workers, numbered from 1 in this order.
    pub workers: Vec<Route>,
    /// Machines.
    pub machines: Vec<MachineSpec>,
    /// Workers bent over at work.
    pub bent_over: BentOverSpec,
    /// Camera calibration error.
    pub camera_error: CameraErrorSpec,
    /// SLAM drift and pose jump.
    pub slam_faults: SlamFaultSpec,
    /// The robot's legs in the scan.
    pub legs: LegsSpec,
}

/// The named scenes, in the order `--scenes all` runs them.
const NAMED: [(&str, &str); 11] = [
    ("corridor", include_str!("../scenes/corridor.toml")),
    ("slow", include_str!("../scenes/slow.toml")),
    ("standing", include_str!("../scenes/standing.toml")),
    ("long-work", include_str!("../scenes/long-work.toml")),
    ("crossing", include_str!("../scenes/crossing.toml")),
    ("occlusion", include_str!("../scenes/occlusion.toml")),
    ("bent-over", include_str!("../scenes/bent-over.toml")),
    ("machine", include_str!("../scenes/machine.toml")),
    ("legs", include_str!("../scenes/legs.toml")),
    ("drift-jump", include_str!("../scenes/drift-jump.toml")),
    ("calibration", include_str!("../scenes/calibration.toml")),
];

impl Default for SceneSpec {
    /// The paper's corridor: worker 1 between the pile by the crossing and the wall at the
    /// end of the long arm, worker 2 between the pile in the north arm and its wall.
    fn default() -> Self {
        Self {
            name: "corridor".into(),
            structure: Scene::bricklaying(),
            position_jitter_m: 0.0,
            workers: vec![
                Route {
                    path: vec![[4.7, 5.55], [1.4, 5.3]],
                    speed_mps: [0.7, 1.0],
                    dwell_s: vec![[2.0, 4.0], [8.0, 12.0]],
                    ..Route::default()
                },
                Route {
                    path: vec![[7.5, 7.0], [7.2, 8.6]],
                    speed_mps: [0.6, 0.9],
                    dwell_s: vec![[2.0, 4.0], [8.0, 12.0]],
                    ..Route::default()
                },
            ],
            machines: Vec::new(),
            bent_over: BentOverSpec::default(),
            camera_error: CameraErrorSpec::default(),
            slam_faults: SlamFaultSpec::default(),
            legs: LegsSpec::default(),
        }
    }
}

impl SceneSpec {
    /// Names of the compiled-in scenes.
    pub fn names() -> impl Iterator<Item = &'static str> {
        NAMED.iter().map(|(n, _)| *n)
    }

    /// A compiled-in scene by name.
    pub fn named(name: &str) -> Option<Self> {
        let (_, text) = NAMED.iter().find(|(n, _)| *n == name)?;
        // The files are tested to parse and validate (tests below).
        Self::from_toml(text).ok()
    }

    /// A scene from its TOML text, validated.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let spec: Self = toml::from_str(text).map_err(|e| format!("scene: {e}"))?;
        spec.validate()?;
        Ok(spec)
    }

    /// A compiled-in scene's name, or a path to a `.toml` scene file.
    pub fn load(name_or_path: &str) -> Result<Self, String> {
        if let Some(spec) = Self::named(name_or_path) {
            return Ok(spec);
        }
        if name_or_path.ends_with(".toml") {
            let text = std::fs::read_to_string(name_or_path).map_err(|e| format!("cannot read scene {name_or_path}: {e}"))?;
            let mut spec = Self::from_toml(&text).map_err(|e| format!("{name_or_path}: {e}"))?;
            if spec.name.is_empty() {
                spec.name = name_or_path.to_string();
            }
            return Ok(spec);
        }
        Err(format!(
            "unknown scene {name_or_path:?}: one of {}, all, or a path to a .toml scene file",
            Self::names().collect::<Vec<_>>().join(", ")
        ))
    }

    /// Rejects scenes the simulator cannot run.
    pub fn validate(&self) -> Result<(), String> {
        let range = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] >= 0.0 && r[0] <= r[1];
        let point = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let route = |r: &Route, what: &str| -> Result<(), String> {
            let ok = !r.path.is_empty()
                && r.path.iter().all(point)
                && range(r.speed_mps)
                && r.speed_mps[0] > 0.0
                && !r.dwell_s.is_empty()
                && r.dwell_s.iter().all(|d| range(*d))
                && range(r.phase_s)
                && r.start_still_s.is_finite()
                && r.start_still_s >= 0.0;
            if ok { Ok(()) } else { Err(format!("{what}: a route needs waypoints, speeds > 0 and ordered ranges >= 0")) }
        };
        for (k, w) in self.workers.iter().enumerate() {
            route(w, &format!("workers[{k}]"))?;
        }
        for (k, m) in self.machines.iter().enumerate() {
            route(&m.route, &format!("machines[{k}]"))?;
            if ![m.length_m, m.width_m, m.height_m].iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(format!("machines[{k}]: sizes must be > 0"));
            }
        }
        let s = &self.structure;
        let checks = [
            (s.corridor.len() >= 3 && s.corridor.iter().all(point), "structure.corridor needs 3 or more finite corners"),
            (s.wall_height_m > 0.0 && s.worker_radius_m > 0.0 && s.worker_height_m > 0.0, "structure sizes must be > 0"),
            (self.position_jitter_m.is_finite() && self.position_jitter_m >= 0.0, "position_jitter_m must be >= 0"),
            (
                self.bent_over.rate_hz.is_finite()
                    && self.bent_over.rate_hz >= 0.0
                    && range(self.bent_over.duration_s)
                    && self.bent_over.height_m > 0.0,
                "bent_over: rate_hz >= 0, an ordered duration_s, height_m > 0",
            ),
            (self.camera_error.yaw_rad.is_finite() && self.camera_error.height_m.is_finite(), "camera_error must be finite"),
            (
                [self.slam_faults.drift_mps, self.slam_faults.drift_heading_deg, self.slam_faults.jump_m[0], self.slam_faults.jump_m[1]]
                    .iter()
                    .all(|v| v.is_finite())
                    && self.slam_faults.drift_mps >= 0.0
                    && self.slam_faults.jump_at_s.is_finite()
                    && self.slam_faults.jump_at_s >= 0.0,
                "slam_faults: finite, drift_mps and jump_at_s >= 0",
            ),
            (
                [self.legs.half_length_m, self.legs.half_width_m, self.legs.thickness_m, self.legs.swing_m, self.legs.hip_below_lidar_m]
                    .iter()
                    .all(|v| v.is_finite() && *v >= 0.0),
                "legs sizes must be >= 0",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, reason)) => Err(reason.to_string()),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_scene_parses_validates_and_is_named_as_its_file() {
        for (name, text) in NAMED {
            let spec = SceneSpec::from_toml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(spec.name, name);
            assert!(!spec.workers.is_empty(), "{name} has workers");
        }
        assert_eq!(SceneSpec::names().count(), NAMED.len());
    }

    #[test]
    fn the_corridor_file_is_the_default_scene() {
        assert_eq!(SceneSpec::named("corridor"), Some(SceneSpec::default()));
    }

    #[test]
    fn bad_scenes_are_refused_with_a_reason() {
        assert!(SceneSpec::load("nowhere").unwrap_err().contains("unknown scene"));
        let bad = "name = \"x\"\n[[workers]]\npath = [[0.0, 0.0]]\nspeed_mps = [1.0, 0.5]\n";
        assert!(SceneSpec::from_toml(bad).unwrap_err().contains("workers[0]"));
        assert!(SceneSpec::from_toml("name = 3").is_err());
        assert!(SceneSpec::from_toml("colour = \"red\"").unwrap_err().contains("unknown field"));
    }
}
