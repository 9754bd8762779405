//! Typed configuration of the perception pipeline.
//!
//! Every tunable of DESIGN.md §1 lives here, with its default. A TOML file may set any
//! subset of fields; the rest keep their defaults (`#[serde(default)]`). Unknown fields
//! are an error so that a typo does not silently fall back to a default.
//! robot-agent's `config/default.toml` is the fully commented default and is parsed by
//! a test there (this crate reads no files).

use serde::{Deserialize, Serialize};

use crate::geometry::Extrinsic;

/// Whether camera boxes take part in the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// LiDAR + camera: labels, camera confirmation of temporarily static workers.
    #[default]
    Fusion,
    /// LiDAR only: boxes are ignored, every track stays `unknown`.
    LidarOnly,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "fusion" => Ok(Mode::Fusion),
            "lidar-only" | "lidar_only" => Ok(Mode::LidarOnly),
            other => Err(format!("unknown mode {other:?}: expected fusion or lidar-only")),
        }
    }
}

impl Mode {
    /// The name used in files and JSON (`fusion`, `lidar_only`).
    pub fn key(self) -> &'static str {
        match self {
            Mode::Fusion => "fusion",
            Mode::LidarOnly => "lidar_only",
        }
    }
}

/// The whole pipeline's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// LiDAR + camera, or LiDAR only.
    pub mode: Mode,
    /// The occupancy grid.
    pub grid: GridConfig,
    /// Clustering of dynamic cells.
    pub cluster: ClusterConfig,
    /// The fisheye camera and its panorama.
    pub camera: CameraConfig,
    /// Matching of camera boxes to objects and tracks (`[pipeline.fusion]`).
    pub fusion: CameraMatchConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// Workers found standing still (fusion mode).
    pub still: StillConfig,
    /// Person tracks held by the still body the LiDAR sees where they stand (fusion mode).
    pub hold: HoldConfig,
    /// The robot's own body in its scan (`[pipeline.own_body]`).
    pub own_body: OwnBodyConfig,
    /// The on-board safety output (`[pipeline.safety]`): levels, distances, speed limit.
    pub safety: crate::safety::SafetyConfig,
}

/// The robot's own body (legs, arm, payload) as a box in the LiDAR frame: points inside it
/// are dropped before the grid, or the legs swinging under a low LiDAR move with the robot
/// and are flagged dynamic in every frame. The default fits the simulator's quadruped
/// (hips 0.3 m ahead and behind, 0.17 m beside the LiDAR, feet 0.45 m below it); size it to
/// your robot, and keep it inside the body (a worker cannot stand where the robot is).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OwnBodyConfig {
    /// Drop the points inside the box.
    pub enabled: bool,
    /// Rear end of the box along the LiDAR's x (forward), metres.
    pub x_min_m: f64,
    /// Front end along x, metres.
    pub x_max_m: f64,
    /// Right side along the LiDAR's y (left), metres.
    pub y_min_m: f64,
    /// Left side along y, metres.
    pub y_max_m: f64,
    /// Bottom along the LiDAR's z (up), metres.
    pub z_min_m: f64,
    /// Top along z, metres.
    pub z_max_m: f64,
}

impl Default for OwnBodyConfig {
    fn default() -> Self {
        Self { enabled: true, x_min_m: -0.45, x_max_m: 0.45, y_min_m: -0.22, y_max_m: 0.22, z_min_m: -0.6, z_max_m: 0.0 }
    }
}

/// Which cell state a cell's reward is keyed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKeying {
    /// Every observed cell is rewarded by its state in this frame (DESIGN.md default).
    #[default]
    Current,
    /// The literal reading of the paper: only cells occupied now are updated, rewarded
    /// by the state they had in the previous frame.
    Previous,
}

/// Rewards per cell state, in units of `R` (so `-1` means `-R`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardTable {
    /// Reward of a free cell (`-1`: `-R`).
    pub free: f32,
    /// Reward of an occupied cell.
    pub occupied: f32,
    /// Reward of an unobserved cell.
    pub unobserved: f32,
    /// Reward of a neighbour of an occupied cell.
    pub neighbor: f32,
}

impl Default for RewardTable {
    fn default() -> Self {
        Self { free: -1.0, occupied: 1.0, unobserved: 0.0, neighbor: 1.0 }
    }
}

/// Occupancy grid of DESIGN.md §1.1, in the SLAM map frame: fixed (the paper's), or a
/// window that follows the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Map-frame x of the grid's lower-left corner, metres.
    pub origin_x_m: f64,
    /// Map-frame y of the grid's lower-left corner, metres.
    pub origin_y_m: f64,
    /// Cells along x.
    pub cells_x: u32,
    /// Cells along y.
    pub cells_y: u32,
    /// Cell edge, metres.
    pub resolution_m: f64,
    /// Map-frame z of the floor, metres.
    pub floor_z_m: f64,
    /// Points lower than this above the floor are ignored (floor returns), metres.
    pub min_height_m: f64,
    /// Points higher than this above the floor are ignored (ceiling), metres.
    pub max_height_m: f64,
    /// Discount rate `gamma` of eq. (1), in [0, 1).
    pub gamma: f32,
    /// Reward per state, in units of the reward magnitude `R` (eq. 1 normalises by `R`,
    /// so only these ratios matter).
    pub rewards: RewardTable,
    /// Which state a cell's reward is keyed on.
    pub keying: RewardKeying,
    /// A cell occupied now whose value before this frame is below this is dynamic.
    pub tau_dynamic: f32,
    /// A cell occupied now (and in the frame before) whose slow value, a second return
    /// discounted by `arrival_gamma` instead of `gamma`, was below `arrival_value` is
    /// dynamic too: it was seen free for long, something arrived. The neighbour reward
    /// lifts the cells ahead of a walker before he enters them, so `tau_dynamic` alone
    /// flags only walkers above about 0.45 m/s on 0.3 m cells at 10 Hz (0 = off, the
    /// paper's rule).
    pub arrival_gamma: f32,
    /// The slow value below which a cell counts as long seen free.
    pub arrival_value: f32,
    /// The slow value's reward for a neighbour cell (the others are `rewards`'). Below 0,
    /// a cell beside a wall, lifted by the wall's neighbour reward in every frame, still
    /// counts as long empty, so a worker stepping up to the wall arrives.
    pub arrival_neighbor_reward: f32,
    /// Frames in a row a cell must be occupied (this one included) to have arrived: a
    /// wall seen at a grazing angle, or a wall's range noise in the next cell, is hit in
    /// scattered frames; a body stays.
    pub arrival_occupied_frames: u32,
    /// The slow value's reward for a neighbour cell a free ray also passed through in
    /// this frame: the cells in front of a wall, which the LiDAR sees through to it (the
    /// cells behind it, where the wall's range noise spills, are never seen through).
    /// Below 0, a worker walking along a wall, closer to it than a cell (so in the cells
    /// the wall's neighbour reward lifts), arrives; 1 = as any neighbour cell.
    pub arrival_seen_through_reward: f32,
    /// A cell counts as seen through only where the scan's points lie at most this many
    /// cells apart (range times the angular size of one point of the scan, learned from
    /// the scans), so the LiDAR resolves what is in it: farther out a wall's own cell,
    /// whose centre lies in front of the wall, is seen through by the rays along the
    /// wall, and would arrive whenever a beam hits it. 0 = no cell is.
    pub arrival_seen_through_spacing: f64,
    /// The grid is a window centred on the LiDAR, moved by whole cells when the LiDAR
    /// strays more than `recenter_m` from its centre (cells that stay keep their memory;
    /// `origin_*` is then ignored). For SLAM maps whose origin is where the robot started
    /// (FAST-LIO): a fixed grid would leave most of the robot's surroundings outside.
    pub follow_robot: bool,
    /// How far the LiDAR may stray from the window's centre before it moves, metres
    /// (0 = a quarter of the window's smaller side).
    pub recenter_m: f64,
    /// A pose that moves farther than this between two frames beyond what the robot can
    /// walk in the time between them (`max_robot_speed_mps`), a SLAM relocalisation or
    /// loop closure, clears the grid's memory, metres (0 = never): the walls would show
    /// up in cells the grid had seen free, as ghost objects.
    pub reset_on_jump_m: f64,
    /// The fastest the robot walks, m/s (a quadruped: 1.5-2; the allowance of
    /// `reset_on_jump_m`).
    pub max_robot_speed_mps: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            cells_x: 42,
            cells_y: 42,
            resolution_m: 0.25,
            floor_z_m: 0.0,
            min_height_m: 0.15,
            max_height_m: 2.2,
            gamma: 0.9,
            rewards: RewardTable::default(),
            keying: RewardKeying::Current,
            tau_dynamic: 0.0,
            arrival_gamma: 0.995,
            arrival_value: -0.2,
            arrival_neighbor_reward: 1.0,
            arrival_occupied_frames: 2,
            arrival_seen_through_reward: -1.0,
            arrival_seen_through_spacing: 0.4,
            follow_robot: false,
            recenter_m: 0.0,
            reset_on_jump_m: 0.15,
            max_robot_speed_mps: 1.5,
        }
    }
}

/// Clustering of dynamic cells into objects (DESIGN.md §1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    /// Components whose larger extent exceeds this are not person-sized and dropped, m.
    pub max_extent_m: f64,
    /// Components with fewer points are noise and dropped.
    pub min_points: u32,
    /// A component on which two or more tracks' predicted positions lie is split between
    /// them, each cell to the nearest (two workers side by side, or crossing, touch in
    /// the grid and would be one object).
    pub split_by_tracks: bool,
    /// Tracks closer together than this, metres, are one seed (two tracks on one worker
    /// must not cut him in halves).
    pub split_min_separation_m: f64,
    /// The LiDAR sees only the near side of a body, so the mean of an object's points lies
    /// short of its centre by about pi/4 of the body's radius along the line of sight.
    /// Each object's position is moved this far away from the sensor, metres (0: the
    /// points' centroid, as the paper). 0.12: a torso's half-depth 0.12 m and half-width
    /// 0.2 m, averaged over the viewing direction, times pi/4.
    pub surface_offset_m: f64,
    /// An object no box labels and no track lies near (within `tracker.gate_m`) starts a
    /// track only where it coincides (within `hold.gate_m`) with a body of the range
    /// profile that stands clear of what lies beside it (`still.line_margin_m`): a wall
    /// the robot sees at a grazing angle comes into view cell by cell, and its new cells
    /// look like something moving along it (a ghost that walks the wall and may take up a
    /// worker, and his identity). false: every object may start one (the paper).
    pub births_clear_of_structure: bool,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self {
            max_extent_m: 1.5,
            min_points: 2,
            split_by_tracks: true,
            split_min_separation_m: 0.4,
            surface_offset_m: 0.12,
            births_clear_of_structure: true,
        }
    }
}

/// Direction in which panorama columns grow with azimuth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PanoramaDirection {
    /// `u = W * wrap(theta0 - theta) / 2pi`: columns grow clockwise seen from above.
    #[default]
    Clockwise,
    /// `u = W * wrap(theta - theta0) / 2pi`.
    CounterClockwise,
}

/// The upward-facing fisheye camera and its cylindrical panorama (DESIGN.md §1.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Pose of the camera in the LiDAR frame (`lidar_from_camera`); the camera's z axis
    /// points up.
    pub lidar_from_camera: Extrinsic,
    /// Width of the panorama in pixels (one full turn).
    pub panorama_width_px: f64,
    /// Camera-frame azimuth that maps to column 0, radians.
    pub theta0_rad: f64,
    /// Whether panorama columns grow clockwise or counter-clockwise.
    pub direction: PanoramaDirection,
    /// Height of the panorama in pixels; rows are linear in elevation (DESIGN.md §4).
    pub panorama_height_px: f64,
    /// Elevation of the last row (the lowest), radians.
    pub elevation_min_rad: f64,
    /// Elevation of row 0 (the highest), radians.
    pub elevation_max_rad: f64,
    /// The fisheye's calibration: the ROS `camera_info` YAML `camera_calibration` writes
    /// (`distortion_model: equidistant`), from which `robot-agent panorama` makes this
    /// panorama. None: boxes arrive already on a panorama.
    pub camera_info: Option<std::path::PathBuf>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            lidar_from_camera: Extrinsic { translation_m: [0.05, 0.0, 0.12], rpy_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_2] },
            panorama_width_px: 1920.0,
            theta0_rad: 0.0,
            direction: PanoramaDirection::Clockwise,
            panorama_height_px: 640.0,
            elevation_min_rad: -0.6,
            elevation_max_rad: 1.0,
            camera_info: None,
        }
    }
}

/// Matching of camera boxes to LiDAR objects and tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraMatchConfig {
    /// Boxes below this detector score are ignored.
    pub min_box_score: f32,
    /// Added to a box's angular half-width to gate object azimuths, radians.
    pub gate_margin_rad: f64,
    /// Objects and tracks farther than this from the camera are not matched, metres.
    pub max_range_m: f64,
    /// A box shows the front-most body along it: an object or track is not matched to a
    /// box when another one lies in the box's span more than this much nearer, metres.
    pub occlusion_margin_m: f64,
    /// Gate in range too, for boxes with rows: the box's bottom row gives the range of
    /// the feet (the camera's height above the floor from the extrinsic and the pose).
    /// A box as tall as a standing person there is gated both ways; a shorter one (bent
    /// over, cut by the image's edge, legs hidden) only farther out, since the feet are
    /// then at or below the bottom row.
    pub range_gate: bool,
    /// The height of a standing person, metres.
    pub person_height_m: f64,
    /// Relative tolerance of the range from rows (0.3: +-30 %).
    pub range_tolerance: f64,
    /// Added to the range gate both ways, metres.
    pub range_margin_m: f64,
    /// A box at least this share of a standing person's angular height at the range of
    /// its bottom row is a whole person (gated both ways).
    pub full_height_fraction: f64,
    /// A moving object wider than one body (`split_min_half_width_m`) whose bearings
    /// hold, besides the box it took, person boxes no object took (their range gates
    /// admitting it) is that many people walking together, whom the grid's cells merged:
    /// it becomes one observation per box, on the box's bearing at the object's range.
    pub split_by_boxes: bool,
    /// Half-width above which an object may hold more than one body, metres.
    pub split_min_half_width_m: f64,
    /// A person box as tall as a standing person on the bearing of a person track standing
    /// more than this behind the object (farther from the camera, metres), whose rows put
    /// its feet nearer that track than the object, is that track's, not a second body in
    /// the object: a worker seen past the shoulder of the one in front. Negative: off (the
    /// object is split by every box on it).
    pub split_behind_margin_m: f64,
    /// A box with rows whose bottom lies above the camera's horizon (by more than
    /// `horizon_margin_rad`) and not on the image's edge shows no one standing on the
    /// robot's floor: a person's feet are below a camera at knee height. It is a picture
    /// on a wall, or clutter; it labels nothing and feeds no track.
    pub drop_above_horizon: bool,
    /// Elevation above the horizon a box's bottom may reach, radians (the rows' noise;
    /// the feet of a worker 20 m away are 0.03 rad below it).
    pub horizon_margin_rad: f64,
}

impl Default for CameraMatchConfig {
    fn default() -> Self {
        Self {
            min_box_score: 0.25,
            gate_margin_rad: 0.05,
            max_range_m: 15.0,
            occlusion_margin_m: 1.5,
            range_gate: true,
            person_height_m: 1.75,
            range_tolerance: 0.3,
            range_margin_m: 0.5,
            full_height_fraction: 0.8,
            split_by_boxes: true,
            split_min_half_width_m: 0.3,
            split_behind_margin_m: 0.5,
            drop_above_horizon: true,
            horizon_margin_rad: 0.02,
        }
    }
}

/// Workers found while they stand still (fusion mode): the grid flags only what moves,
/// so a worker never seen walking, or one the grid has absorbed, is found as a cluster of
/// occupied, non-dynamic cells whose highest points are at a person's height, narrow as a
/// person, on the bearing of a camera box that no moving object took. Walls and columns
/// (reaching above `top_max_m`), piles (below `top_min_m`) and wide things (above
/// `max_extent_m`) never qualify, so a false box on structure finds nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StillConfig {
    /// Look for still workers at all: a worker standing when he comes into view (or at
    /// the start) is never flagged dynamic by the grid. Off in `paper()`.
    pub enabled: bool,
    /// Lowest top of a person's cells above the floor, metres.
    pub top_min_m: f64,
    /// Highest top of a person's cells above the floor, metres.
    pub top_max_m: f64,
    /// Largest footprint of a person's cells, metres.
    pub max_extent_m: f64,
    /// Fewest points of a person's cells.
    pub min_points: u32,
    /// Occupied cells up to this many cells apart belong to one thing (2 bridges the
    /// gaps in a wall a sparse LiDAR hits in patches; a person must stand that clear of
    /// structure to be found).
    pub reach_cells: u32,
    /// A new track is born from a still cluster only where the LiDAR could have seen
    /// above it: its top at least this angle under the highest beam (learned from the
    /// scans, in the LiDAR frame). A wall, a column or a stack taller than the beams
    /// reach shows its top at the highest beam and never qualifies. 1.5 beam spacings is
    /// right (a 16-beam, 30-degree LiDAR: 3 degrees); larger only shortens the range at
    /// which still workers are found. A still cluster within `tracker.gate_m` of a
    /// person track feeds it without this test.
    pub top_clearance_deg: f64,
    /// A cluster whose top the LiDAR could not see over (near the robot) may still start
    /// a track when the box that takes it is as tall as a standing person there and its
    /// two-sided range gate admits the cluster (`fusion.range_gate`): a false box on a
    /// column rarely has a person's rows at the column's range.
    pub whole_box_births: bool,
    /// A still cluster must stand in front of what lies beside it: every return within
    /// `side_window_deg` of its bearings on either side at least this much farther, m
    /// (0 = off). A worker off his wall passes; a wall's patch or a corner does not.
    pub background_margin_m: f64,
    /// Width of the bearing window beside the cluster that must lie behind it, degrees:
    /// at least two of the LiDAR's azimuth steps.
    pub side_window_deg: f64,
    /// A still cluster within this distance of a moving object of the frame is that
    /// object's body, already observed (a worker stopping is both for a frame or two),
    /// and is dropped, m (0 = off).
    pub object_gate_m: f64,
    /// The object gate applies only to a moving object on the box's own bearings (its
    /// half-width plus `fusion.gate_margin_rad`): a moving object that took another
    /// worker's box is that worker, and the still body on a box of its own beside him is
    /// a second worker (two workers standing half a metre apart, one still and one
    /// shuffling). false: any moving object within the gate (stop 37).
    pub object_gate_on_box: bool,
    /// Boxes no cluster of cells took are tried on the scan's surfaces by bearing: a run
    /// of adjacent returns at about one range, narrow as a person (`max_extent_m`), that
    /// stands off the line of the returns beside it (`line_margin_m`). It finds the
    /// worker whose cells run into his wall (3 cm off it) or his neighbour's, which the
    /// cell clusters merge with them.
    pub segments: bool,
    /// Adjacent returns lie on one surface when their ranges differ by at most this, m
    /// (more than a body's curvature between two azimuth steps, less than its depth).
    pub segment_depth_m: f64,
    /// ... and their bearings by at most this, degrees: more than one of the LiDAR's
    /// azimuth steps (3.6 degrees at 100 points a beam), less than two.
    pub segment_gap_deg: f64,
    /// A segment stands off what lies beside it when it is at least this far in front
    /// of the line through the returns beside it (within `side_window_deg`), toward the
    /// sensor, m: a wall's patch lies on its wall's line at any angle, a worker at his
    /// wall stands in front of it by his body's depth.
    pub line_margin_m: f64,
}

impl Default for StillConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            top_min_m: 1.2,
            top_max_m: 2.0,
            max_extent_m: 0.9,
            min_points: 4,
            reach_cells: 2,
            top_clearance_deg: 3.0,
            whole_box_births: true,
            background_margin_m: 0.3,
            side_window_deg: 8.0,
            object_gate_m: 0.8,
            object_gate_on_box: true,
            segments: true,
            segment_depth_m: 0.2,
            segment_gap_deg: 5.0,
            line_margin_m: 0.15,
        }
    }
}

/// A person track that no moving object matched is fed by the person-sized cluster of the
/// frame's occupied cells it stands on (fusion mode): the grid stops flagging a worker
/// who stops, and the camera misses one bent over at his work for seconds at a time, but
/// the LiDAR still sees his body. The cluster only feeds a track that exists (it never
/// starts one), must stand clear of structure (8-connected cells, no larger than a
/// person) and reach a bent worker's height, and feeds it for a bounded time after the
/// last moving object or box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoldConfig {
    /// Feed person tracks from still clusters.
    pub enabled: bool,
    /// Farthest a cluster's body centre may lie from the track's predicted position, m.
    pub gate_m: f64,
    /// Lowest top of the cluster above the floor, metres (a worker bent over at his wall
    /// is about 1.1 m high).
    pub top_min_m: f64,
    /// Highest top above the floor, metres (higher is structure).
    pub top_max_m: f64,
    /// Largest footprint of the cluster, metres (larger is structure, or the worker
    /// against it: then the camera alone holds him).
    pub max_extent_m: f64,
    /// Fewest points of the cluster.
    pub min_points: u32,
    /// Longest a track is fed by still clusters alone since its last moving object or
    /// camera box, ms: a track left on a pallet stack fades.
    pub max_ms: u64,
    /// A cluster no box confirms must also be a body standing off what lies beside it: on
    /// a segment of the scan's nearest returns that stands clear of the line of the
    /// returns beside it (`still.segment_depth_m`, `still.line_margin_m`). A person-sized
    /// patch of a wall seen at an angle otherwise holds a track that lost its worker on
    /// the wall.
    pub clear_of_structure: bool,
    /// Time constant of a track's velocity while still clusters feed it, s: the grid does
    /// not see the cluster's cells move, so its worker stands, and noise in the cluster's
    /// centre (a worker at his wall, whose cells take some of the wall's points) must not
    /// walk the track off him. 0 keeps the velocity the filter learns from them.
    pub velocity_fade_s: f64,
}

impl Default for HoldConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            gate_m: 0.6,
            top_min_m: 0.8,
            top_max_m: 2.0,
            max_extent_m: 0.9,
            min_points: 3,
            max_ms: 10_000,
            clear_of_structure: true,
            velocity_fade_s: 0.5,
        }
    }
}

/// The modified Kalman tracker (DESIGN.md §1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Association gate between a track's predicted position and an object, metres. A
    /// walker moves 0.1 m a frame; a wider gate lets a track jump onto the worker beside
    /// its own or onto a ghost of the grid (the paper's method: 1 m).
    pub gate_m: f64,
    /// Full life, in frames; a track reaching 0 is deleted.
    pub life_max: u32,
    /// Life added when a camera box confirms a track no LiDAR object matched.
    pub camera_life_bonus: u32,
    /// Associations before a track is confirmed and reported.
    pub min_hits: u32,
    /// White-noise acceleration of the constant-velocity model, m/s^2.
    pub sigma_accel_mps2: f64,
    /// Standard deviation of a LiDAR centroid measurement, metres.
    pub sigma_measurement_m: f64,
    /// Initial velocity standard deviation of a new track, m/s.
    pub sigma_initial_velocity_mps: f64,
    /// Position standard deviation of the static (camera-confirmed) update, metres.
    pub sigma_static_position_m: f64,
    /// Velocity standard deviation of the static update's zero-velocity observation, m/s.
    pub sigma_static_velocity_mps: f64,
    /// Below this speed a track is reported `stationary`, m/s.
    pub stationary_speed_mps: f64,
    /// Smoothing factor of the half-width (0 keeps the first, 1 takes the latest).
    pub half_width_alpha: f64,
    /// Votes a label needs before a track carries it.
    pub min_label_votes: u32,
    /// Mahalanobis gate of an association (squared, chi-square with 2 degrees of
    /// freedom; 0 = off): a pair within `gate_m` is also refused when the object lies
    /// this far outside the track's predicted position uncertainty. 13.8 is the 99.9%
    /// point.
    pub gate_chi2: f64,
    /// A tentative track is confirmed once it has `min_hits` associations within this
    /// many frames of its birth (k of n), and dropped when it cannot get them any more;
    /// `min_hits` here is the paper's reading (dropped at its first miss).
    pub confirm_window_frames: u32,
    /// A track no LiDAR object matched but a camera box confirmed gets the static update
    /// (held at its last position, velocity driven to zero) at once only below this
    /// speed, m/s; a faster one is first predicted for `moving_coast_frames` frames: a
    /// walker the LiDAR missed for a frame is not pulled back and stopped.
    pub static_hold_max_speed_mps: f64,
    /// Frames a fast camera-confirmed track is predicted through LiDAR misses before the
    /// static update holds it (a worker who stopped and went static in the grid).
    pub moving_coast_frames: u32,
    /// A walking track the LiDAR lost but a box confirms is updated with the box's
    /// bearing (and, for a box as tall as a standing person, its range from the rows),
    /// not only predicted, and goes on walking while the box keeps nearer its walking
    /// bearing than its last one: a worker walking along his wall, whose cells the grid
    /// merges with it, is followed by the camera (false: predicted for
    /// `moving_coast_frames` frames, then held).
    pub camera_update: bool,
    /// A stopped track (not faster than `static_hold_max_speed_mps`) a box as tall as a
    /// standing person holds where the scan sees through (every return on the bearings of
    /// a body there lies more than `occlusion_gap_m` beyond it) is moved onto the body the
    /// scan sees beyond it on the box's bearing, where the box's range gate admits it: the camera gives the bearing, the LiDAR the range. A
    /// track left short of its worker along his bearing (dragged by the worker who passed
    /// in front of him) otherwise holds his box in empty space.
    pub held_scan_range: bool,
    /// Standard deviation of a box's bearing in that update, degrees.
    pub camera_sigma_bearing_deg: f64,
    /// A confirmed person track that nothing fed this frame, while a person track that
    /// an object of the frame fed stands in front of it on its bearing (the worker is
    /// hidden behind another), is held without losing life for up to this long after its
    /// last object or box, ms (0 = off), if it has been hidden so on every frame since it
    /// was last fed (one lost in the open and then crossed by someone is not). The
    /// detector misses a worker behind another one and the LiDAR sees only the front
    /// one, for as long as the two stand lined up.
    pub occlusion_hold_ms: u64,
    /// The body in front must be at least this much nearer the sensor, metres (more than
    /// a body's depth): a worker's own second object, or his neighbour at his side, is
    /// no occluder.
    pub occlusion_gap_m: f64,
    /// The body in front hides at least this far either side of its centre, metres (half
    /// a person's shoulder width): its cells often show less of it.
    pub occlusion_half_width_m: f64,
    /// While hidden a track is predicted with its velocity fading with this time
    /// constant, s: a walker overtaken on the robot's line of sight walks on behind the
    /// other (about speed x this far), one who stopped there is not walked away.
    pub occlusion_velocity_s: f64,
    /// The hold of `occlusion_hold_ms` also for a track that the scan itself shows hidden
    /// behind something short: over most of the bearings his body spans, the LiDAR's
    /// nearest return lies at least `occlusion_gap_m` nearer, on a surface at most
    /// `occlusion_max_extent_m` long (a machine, a pallet stack, a column; not a wall he
    /// walked behind into another arm). Where the scan sees through the spot, he has gone.
    pub occlusion_by_scan: bool,
    /// See `occlusion_by_scan`, metres.
    pub occlusion_max_extent_m: f64,
    /// While the scan holds a track hidden, its velocity fades with this time constant, s
    /// (`occlusion_velocity_s` for one behind a tracked person): the short surface may be
    /// the end wall of a corridor he stopped at, which he does not walk through.
    pub occlusion_scan_velocity_s: f64,
    /// A track held hidden that a box then confirms as stopped is held where the hold
    /// predicted it, not pulled back to where the LiDAR last saw it: a worker who walked
    /// on behind another and stopped there is found where he stopped (false: the last
    /// LiDAR position, as for any other track the camera holds).
    pub occlusion_hold_where_predicted: bool,
    /// Longest a track lives on camera confirmations alone, ms (0 = no bound): after it,
    /// boxes no longer raise its life and it fades like any track the LiDAR lost.
    pub camera_hold_max_ms: u64,
    /// Whether a box may hold a track that is not labelled a person (false: only person
    /// tracks are held by boxes alone). The camera saw an unlabelled track without a
    /// person box on it; a box on its bearing once the LiDAR lost it is most likely a
    /// worker behind or beside it (a dumper that stopped in front of one), not a sign it
    /// was a person. True: the paper's hold, any camera-confirmed track.
    pub camera_hold_unlabelled: bool,
    /// Factor on a track's label votes at each new observation (1 = never forget): the
    /// label follows what the camera has said lately.
    pub label_vote_decay: f32,
    /// A confirmed track that died is remembered this long, ms (0 = never): a track
    /// confirmed within reach of where it died takes its id back (the worker was lost
    /// for a while and found again, not a new worker), not its label.
    pub reacquire_ms: u64,
    /// Reach of a remembered track: this far from where it died, metres...
    pub reacquire_gate_m: f64,
    /// ...plus this walking speed times the time since, m/s (capped at
    /// `reacquire_max_m`): a worker out of sight may have walked on at a walking pace.
    /// Between a track labelled a person when it died and one labelled a person when it
    /// takes the id.
    pub reacquire_speed_mps: f64,
    /// The same for any other pair, m/s: an unlabelled track may be a machine driving past
    /// where the worker was lost, and a machine's or a ghost's lost track is no worker
    /// walking on out of sight.
    pub reacquire_unlabelled_speed_mps: f64,
    /// A track confirmed unlabelled, and given no lost id then, may still take a lost
    /// person's id (at `reacquire_speed_mps`) if the camera labels it a person within this
    /// many frames after (0 = only when confirmed): a worker come out from behind another
    /// is often confirmed by the LiDAR a frame or two before his first boxes.
    pub reacquire_label_frames: u32,
    /// Added to the distance of a reacquire pair from a track not labelled a person when
    /// it died to one labelled a person, metres (0: the nearest remembered track wins): a
    /// worker found takes a lost person's id over that of a machine's track that died
    /// nearer him. (A track found unlabelled keeps the nearest: it may be a worker the
    /// camera has not yet boxed.)
    pub reacquire_mixed_penalty_m: f64,
    /// Largest reach of a remembered track, metres (also the widest gate of a track held
    /// hidden, `hidden_gate_speed_mps`).
    pub reacquire_max_m: f64,
    /// The association gate of a track held hidden (`occlusion_hold_ms`) widens from
    /// `gate_m` by this speed times the time it has been hidden, m/s (at most
    /// `reacquire_max_m`): a live track that widens at a walking pace takes the next large
    /// object that passes the spot where it is held (a machine), so it widens slower than
    /// a remembered track's reach.
    pub hidden_gate_speed_mps: f64,
    /// A track confirmed within that reach of a confirmed track lost in the open, which
    /// has coasted for at least this many frames (nothing fed it, nothing hides it),
    /// takes that track's id, and the coasting one goes (0 = off): a worker found again
    /// before his old track's life ran out keeps his identity, as he would after it.
    pub reacquire_coasting_frames: u32,
    /// Confirmed tracks are associated first, tentative ones with the objects left (a
    /// cascade): a worker who stops splits into two objects for a frame or two, and a
    /// tentative track born on the second would otherwise take the next object from his
    /// confirmed track, a nearer fit, and his identity with it. false: one assignment over
    /// all tracks (the paper's reading).
    pub confirmed_first: bool,
    /// An object no track took, within this distance (metres) of a confirmed person track
    /// an object fed this frame, starts no track (0 = off): a body the grid cut in two
    /// shows as two objects a few decimetres apart, and a track born on the second would
    /// take the worker's next object, and his identity, from his track. Two people's
    /// centres lie farther apart than their bodies are deep.
    pub birth_clearance_m: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            gate_m: 0.8,
            life_max: 10,
            camera_life_bonus: 2,
            min_hits: 3,
            sigma_accel_mps2: 1.5,
            sigma_measurement_m: 0.15,
            sigma_initial_velocity_mps: 1.0,
            sigma_static_position_m: 0.15,
            sigma_static_velocity_mps: 0.05,
            stationary_speed_mps: 0.2,
            half_width_alpha: 0.3,
            min_label_votes: 2,
            gate_chi2: 0.0,
            confirm_window_frames: 5,
            static_hold_max_speed_mps: 0.5,
            moving_coast_frames: 3,
            camera_update: true,
            held_scan_range: true,
            camera_sigma_bearing_deg: 1.5,
            occlusion_hold_ms: 10_000,
            occlusion_gap_m: 0.6,
            occlusion_half_width_m: 0.25,
            occlusion_velocity_s: 2.0,
            occlusion_by_scan: true,
            occlusion_max_extent_m: 3.0,
            occlusion_scan_velocity_s: 0.3,
            occlusion_hold_where_predicted: true,
            camera_hold_max_ms: 60_000,
            camera_hold_unlabelled: false,
            label_vote_decay: 0.98,
            reacquire_ms: 30_000,
            reacquire_gate_m: 1.0,
            reacquire_speed_mps: 1.0,
            reacquire_unlabelled_speed_mps: 0.3,
            reacquire_label_frames: 10,
            reacquire_mixed_penalty_m: 3.0,
            reacquire_max_m: 3.0,
            hidden_gate_speed_mps: 0.3,
            reacquire_coasting_frames: 2,
            confirmed_first: true,
            birth_clearance_m: 0.45,
        }
    }
}

impl TrackerConfig {
    /// The tracker as the paper describes it (DESIGN.md §1.4): a tentative track dies at
    /// its first miss, every camera-confirmed track the LiDAR missed is held in place, the
    /// camera may hold a track for ever, and label votes never fade.
    pub fn paper() -> Self {
        Self {
            confirm_window_frames: Self::default().min_hits,
            moving_coast_frames: 0,
            camera_update: false,
            held_scan_range: false,
            occlusion_hold_ms: 0,
            camera_hold_max_ms: 0,
            camera_hold_unlabelled: true,
            label_vote_decay: 1.0,
            gate_chi2: 0.0,
            reacquire_ms: 0,
            reacquire_coasting_frames: 0,
            confirmed_first: false,
            birth_clearance_m: 0.0,
            gate_m: 1.0,
            ..Self::default()
        }
    }
}

impl PipelineConfig {
    /// The paper's method as first built (`config/paper.toml`): the defaults with the
    /// paper's tracker and matching on azimuth alone, for comparison with what the
    /// defaults add.
    pub fn paper() -> Self {
        Self {
            tracker: TrackerConfig::paper(),
            fusion: CameraMatchConfig {
                range_gate: false,
                split_by_boxes: false,
                drop_above_horizon: false,
                ..CameraMatchConfig::default()
            },
            grid: GridConfig { arrival_gamma: 0.0, cells_x: 35, cells_y: 35, resolution_m: 0.3, ..GridConfig::default() },
            cluster: ClusterConfig {
                split_by_tracks: false,
                surface_offset_m: 0.0,
                births_clear_of_structure: false,
                ..ClusterConfig::default()
            },
            hold: HoldConfig { enabled: false, ..HoldConfig::default() },
            still: StillConfig { enabled: false, ..StillConfig::default() },
            ..Self::default()
        }
    }
}

/// A configuration value that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid configuration: {field} {reason}")]
pub struct ConfigError {
    /// The configuration key, e.g. `grid.gamma`.
    pub field: &'static str,
    /// Why its value cannot work.
    pub reason: String,
}

fn check(ok: bool, field: &'static str, reason: impl Into<String>) -> Result<(), ConfigError> {
    if ok { Ok(()) } else { Err(ConfigError { field, reason: reason.into() }) }
}

impl PipelineConfig {
    /// Rejects values the algorithms cannot run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let g = &self.grid;
        check(g.cells_x > 0 && g.cells_y > 0, "grid.cells_x/cells_y", "must be positive")?;
        check(u64::from(g.cells_x) * u64::from(g.cells_y) <= 64_000_000, "grid.cells_x*cells_y", "must be at most 64 million cells")?;
        check(g.resolution_m.is_finite() && g.resolution_m > 0.0, "grid.resolution_m", "must be > 0")?;
        check(g.origin_x_m.is_finite() && g.origin_y_m.is_finite(), "grid.origin", "must be finite")?;
        check(g.floor_z_m.is_finite(), "grid.floor_z_m", "must be finite")?;
        check(g.recenter_m.is_finite() && g.recenter_m >= 0.0, "grid.recenter_m", "must be >= 0")?;
        check(g.reset_on_jump_m.is_finite() && g.reset_on_jump_m >= 0.0, "grid.reset_on_jump_m", "must be >= 0 (0 = never)")?;
        check(g.max_robot_speed_mps.is_finite() && g.max_robot_speed_mps >= 0.0, "grid.max_robot_speed_mps", "must be >= 0")?;
        check(g.min_height_m < g.max_height_m, "grid.min_height_m", "must be below max_height_m")?;
        check((0.0..1.0).contains(&g.gamma), "grid.gamma", "must be in [0, 1)")?;
        let r = g.rewards;
        for (name, v) in [("free", r.free), ("occupied", r.occupied), ("unobserved", r.unobserved), ("neighbor", r.neighbor)] {
            check((-1.0..=1.0).contains(&v), "grid.rewards", format!("{name} must be in [-1, 1] (units of R)"))?;
        }
        check(g.tau_dynamic.is_finite(), "grid.tau_dynamic", "must be finite")?;
        check(g.arrival_value.is_finite() && g.arrival_value < 0.0, "grid.arrival_value", "must be < 0")?;
        check((0.0..1.0).contains(&g.arrival_gamma), "grid.arrival_gamma", "must be in [0, 1)")?;
        check(g.arrival_neighbor_reward.is_finite(), "grid.arrival_neighbor_reward", "must be finite")?;
        check(
            (-1.0..=1.0).contains(&g.arrival_seen_through_reward),
            "grid.arrival_seen_through_reward",
            "must be in [-1, 1] (units of R)",
        )?;
        check(
            g.arrival_seen_through_spacing.is_finite() && g.arrival_seen_through_spacing >= 0.0,
            "grid.arrival_seen_through_spacing",
            "must be >= 0",
        )?;
        check(self.cluster.max_extent_m > 0.0, "cluster.max_extent_m", "must be > 0")?;
        check(
            self.cluster.split_min_separation_m.is_finite() && self.cluster.split_min_separation_m >= 0.0,
            "cluster.split_min_separation_m",
            "must be >= 0",
        )?;
        check((0.0..=0.5).contains(&self.cluster.surface_offset_m), "cluster.surface_offset_m", "must be in [0, 0.5]")?;
        let st = &self.still;
        check(st.top_min_m.is_finite() && st.top_min_m < st.top_max_m, "still.top_min_m", "must be below still.top_max_m")?;
        check(st.max_extent_m > 0.0, "still.max_extent_m", "must be > 0")?;
        let h = &self.hold;
        check(h.gate_m.is_finite() && h.gate_m > 0.0, "hold.gate_m", "must be > 0")?;
        check(h.top_min_m.is_finite() && h.top_min_m < h.top_max_m, "hold.top_min_m", "must be below hold.top_max_m")?;
        check(h.velocity_fade_s.is_finite() && h.velocity_fade_s >= 0.0, "hold.velocity_fade_s", "must be >= 0 (0: off)")?;
        check(h.max_extent_m.is_finite() && h.max_extent_m > 0.0, "hold.max_extent_m", "must be > 0")?;
        check((0.0..45.0).contains(&st.top_clearance_deg), "still.top_clearance_deg", "must be in [0, 45)")?;
        check((0.0..=2.0).contains(&st.background_margin_m), "still.background_margin_m", "must be in [0, 2]")?;
        check(st.side_window_deg > 0.0 && st.side_window_deg <= 45.0, "still.side_window_deg", "must be in (0, 45]")?;
        check((0.0..=3.0).contains(&st.object_gate_m), "still.object_gate_m", "must be in [0, 3]")?;
        check(st.segment_depth_m > 0.0 && st.segment_depth_m <= 2.0, "still.segment_depth_m", "must be in (0, 2]")?;
        check(st.segment_gap_deg >= 0.5 && st.segment_gap_deg <= 45.0, "still.segment_gap_deg", "must be in [0.5, 45] (a bin is 0.5)")?;
        check((0.0..=2.0).contains(&st.line_margin_m), "still.line_margin_m", "must be in [0, 2]")?;
        if let Err((field, reason)) = self.safety.check() {
            return Err(ConfigError { field, reason });
        }
        let b = &self.own_body;
        check(
            [b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m, b.z_min_m, b.z_max_m].iter().all(|v| v.is_finite())
                && b.x_min_m <= b.x_max_m
                && b.y_min_m <= b.y_max_m
                && b.z_min_m <= b.z_max_m,
            "own_body",
            "must be finite with min <= max on each axis",
        )?;
        let c = &self.camera;
        check(c.panorama_width_px.is_finite() && c.panorama_width_px >= 1.0, "camera.panorama_width_px", "must be >= 1")?;
        check(c.theta0_rad.is_finite(), "camera.theta0_rad", "must be finite")?;
        check(c.panorama_height_px.is_finite() && c.panorama_height_px >= 2.0, "camera.panorama_height_px", "must be >= 2")?;
        check(
            c.elevation_min_rad.is_finite()
                && c.elevation_max_rad.is_finite()
                && c.elevation_min_rad < c.elevation_max_rad
                && c.elevation_min_rad > -std::f64::consts::FRAC_PI_2
                && c.elevation_max_rad < std::f64::consts::FRAC_PI_2,
            "camera.elevation_min_rad/elevation_max_rad",
            "must be ordered, within (-pi/2, pi/2)",
        )?;
        let e = c.lidar_from_camera;
        check(e.translation_m.iter().chain(e.rpy_rad.iter()).all(|v| v.is_finite()), "camera.lidar_from_camera", "must be finite")?;
        let f = &self.fusion;
        check(f.gate_margin_rad >= 0.0 && f.gate_margin_rad < std::f64::consts::PI, "fusion.gate_margin_rad", "must be in [0, pi)")?;
        check(f.max_range_m > 0.0, "fusion.max_range_m", "must be > 0")?;
        check(f.occlusion_margin_m >= 0.0, "fusion.occlusion_margin_m", "must be >= 0")?;
        check(f.person_height_m.is_finite() && f.person_height_m > 0.0, "fusion.person_height_m", "must be > 0")?;
        check(f.range_tolerance.is_finite() && f.range_tolerance >= 0.0, "fusion.range_tolerance", "must be >= 0")?;
        check(f.range_margin_m.is_finite() && f.range_margin_m >= 0.0, "fusion.range_margin_m", "must be >= 0")?;
        check((0.0..=1.0).contains(&f.full_height_fraction), "fusion.full_height_fraction", "must be in [0, 1]")?;
        check((0.0..=5.0).contains(&f.split_min_half_width_m), "fusion.split_min_half_width_m", "must be in [0, 5]")?;
        check(f.split_behind_margin_m <= 10.0, "fusion.split_behind_margin_m", "must be at most 10 (negative: off)")?;
        check((0.0..=0.5).contains(&f.horizon_margin_rad), "fusion.horizon_margin_rad", "must be in [0, 0.5]")?;
        let t = &self.tracker;
        check(t.gate_m > 0.0, "tracker.gate_m", "must be > 0")?;
        check(t.life_max > 0, "tracker.life_max", "must be > 0")?;
        check(t.min_hits > 0, "tracker.min_hits", "must be > 0")?;
        for (name, v) in [
            ("tracker.sigma_accel_mps2", t.sigma_accel_mps2),
            ("tracker.sigma_measurement_m", t.sigma_measurement_m),
            ("tracker.sigma_initial_velocity_mps", t.sigma_initial_velocity_mps),
            ("tracker.sigma_static_position_m", t.sigma_static_position_m),
            ("tracker.sigma_static_velocity_mps", t.sigma_static_velocity_mps),
        ] {
            check(v.is_finite() && v > 0.0, name, "must be > 0")?;
        }
        check((0.0..=1.0).contains(&t.half_width_alpha), "tracker.half_width_alpha", "must be in [0, 1]")?;
        check(t.gate_chi2.is_finite() && t.gate_chi2 >= 0.0, "tracker.gate_chi2", "must be >= 0 (0 = off)")?;
        check(t.confirm_window_frames >= t.min_hits, "tracker.confirm_window_frames", "must be >= min_hits")?;
        check(t.static_hold_max_speed_mps >= 0.0, "tracker.static_hold_max_speed_mps", "must be >= 0")?;
        check(
            t.camera_sigma_bearing_deg.is_finite() && t.camera_sigma_bearing_deg > 0.0,
            "tracker.camera_sigma_bearing_deg",
            "must be > 0",
        )?;
        check(t.occlusion_velocity_s.is_finite() && t.occlusion_velocity_s > 0.0, "tracker.occlusion_velocity_s", "must be > 0")?;
        check(
            t.occlusion_scan_velocity_s.is_finite() && t.occlusion_scan_velocity_s > 0.0,
            "tracker.occlusion_scan_velocity_s",
            "must be > 0",
        )?;
        check(t.occlusion_max_extent_m.is_finite() && t.occlusion_max_extent_m >= 0.0, "tracker.occlusion_max_extent_m", "must be >= 0")?;
        check(t.occlusion_half_width_m.is_finite() && t.occlusion_half_width_m >= 0.0, "tracker.occlusion_half_width_m", "must be >= 0")?;
        check(t.occlusion_gap_m.is_finite() && t.occlusion_gap_m >= 0.0, "tracker.occlusion_gap_m", "must be >= 0")?;
        check(t.label_vote_decay > 0.0 && t.label_vote_decay <= 1.0, "tracker.label_vote_decay", "must be in (0, 1]")?;
        check(t.birth_clearance_m.is_finite() && t.birth_clearance_m >= 0.0, "tracker.birth_clearance_m", "must be >= 0 (0 = off)")?;
        check(
            t.reacquire_mixed_penalty_m.is_finite() && t.reacquire_mixed_penalty_m >= 0.0,
            "tracker.reacquire_mixed_penalty_m",
            "must be >= 0 (0 = the nearest wins)",
        )?;
        Ok(())
    }
}
