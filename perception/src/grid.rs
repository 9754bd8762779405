//! Occupancy grid with normalised discounted returns (DESIGN.md §1.1, paper §III-B).
//!
//! Input per frame: points registered in the SLAM map frame (metres) and the LiDAR
//! origin in that frame. Output: the cells that are dynamic this frame, with the sum of
//! the points that fell in them (for sub-cell centroids), and counters of skipped points.
//!
//! Work per frame is proportional to the cells the frame observes (occupied, on a ray,
//! or next to an occupied cell), never to the whole grid: a cell's value is stored with
//! the frame it was last written in, and the frames in which it went unobserved are
//! applied in closed form when it is next read (`G_k = u + gamma^k (G_0 - u)` for the
//! constant unobserved reward `u`).

use nalgebra::{Isometry3, Matrix3, Vector3};

use crate::config::{GridConfig, OwnBodyConfig, RewardKeying};

/// The state a cell is given in one frame, decided in the paper's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CellState {
    /// No ray and no point reached the cell this frame.
    Unobserved = 0,
    /// The cell holds a point this frame.
    Occupied = 1,
    /// A ray passed through the cell to a farther point.
    Free = 2,
    /// The cell is one of the 8 around an occupied cell.
    Neighbor = 3,
}

impl CellState {
    fn from_u8(v: u8) -> Self {
        match v {
            1 => CellState::Occupied,
            2 => CellState::Free,
            3 => CellState::Neighbor,
            _ => CellState::Unobserved,
        }
    }
}

/// A dynamic cell of one frame and the points that fell in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicCell {
    pub ix: u32,
    pub iy: u32,
    /// Sum of the map-frame x and y of the cell's points, metres.
    pub sum_x: f64,
    pub sum_y: f64,
    pub points: u32,
    /// Map z of the cell's highest point, metres.
    pub z_max: f64,
}

/// Points skipped by one grid update, by the first reason that applies (non-finite,
/// out of the height band, on the robot's body, out of the grid); `used` the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PointCounts {
    pub used: u64,
    pub own_body: u64,
    pub non_finite: u64,
    pub out_of_band: u64,
    pub out_of_grid: u64,
}

/// The robot's own body in one frame: the configured box of the LiDAR frame placed at the
/// frame's pose.
#[derive(Debug, Clone, Copy)]
pub struct OwnBody {
    lidar: Vector3<f64>,
    lidar_from_map: Matrix3<f64>,
    min: [f64; 3],
    max: [f64; 3],
    /// Squared radius of a sphere about the LiDAR that holds the box (a cheap first test).
    reach2: f64,
}

impl OwnBody {
    /// The box of `config` at the LiDAR pose `map_from_lidar`.
    pub fn new(config: &OwnBodyConfig, map_from_lidar: &Isometry3<f64>) -> Self {
        let min = [config.x_min_m, config.y_min_m, config.z_min_m];
        let max = [config.x_max_m, config.y_max_m, config.z_max_m];
        let reach2 = (0..3).map(|k| min[k].abs().max(max[k].abs()).powi(2)).sum();
        Self {
            lidar: map_from_lidar.translation.vector,
            lidar_from_map: map_from_lidar.rotation.to_rotation_matrix().matrix().transpose(),
            min,
            max,
            reach2,
        }
    }

    /// Whether a map point lies inside the body.
    pub fn contains(&self, x: f64, y: f64, z: f64) -> bool {
        let d = Vector3::new(x, y, z) - self.lidar;
        if d.norm_squared() > self.reach2 {
            return false;
        }
        let q = self.lidar_from_map * d;
        (0..3).all(|k| q[k] >= self.min[k] && q[k] <= self.max[k])
    }
}

/// The scan's points in the grid's height band, finite and off the robot's body, in the
/// scan's order: found in one pass a frame and shared by the grid, the range profile and
/// the safety monitor, which all look only at these (most of a scan near a robot is
/// floor).
#[derive(Debug, Clone, Default)]
pub struct BandPoints {
    points: Vec<[f32; 3]>,
    /// Points of the scan it was filled from: a consumer that reads a dense scan in a
    /// stride takes its step from the scan, so it reads as many points as before the band.
    scan_len: usize,
    /// What the pass skipped (`used` and `out_of_grid` stay 0: the grid counts those).
    skipped: PointCounts,
}

impl BandPoints {
    /// Refills from `scan`: the points with map z within `band` (inclusive) and finite x
    /// and y, off `body`.
    pub fn fill(&mut self, scan: &[[f32; 3]], band: (f64, f64), body: Option<&OwnBody>) {
        self.points.clear();
        self.skipped = PointCounts::default();
        self.scan_len = scan.len();
        for p in scan {
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            // NaN fails the band: finiteness is asked only of a point it drops, and of x
            // and y.
            if !(z >= band.0 && z <= band.1) {
                if z.is_finite() && x.is_finite() && y.is_finite() {
                    self.skipped.out_of_band += 1;
                } else {
                    self.skipped.non_finite += 1;
                }
                continue;
            }
            if !(x.is_finite() && y.is_finite()) {
                self.skipped.non_finite += 1;
                continue;
            }
            if let Some(b) = body
                && b.contains(x, y, z)
            {
                self.skipped.own_body += 1;
                continue;
            }
            self.points.push(*p);
        }
    }

    /// The points kept, in the scan's order.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// Points of the scan the last fill read.
    pub fn scan_len(&self) -> usize {
        self.scan_len
    }

    /// Filled from `scan` with no body, as the pipeline hands the band over (tests).
    #[cfg(test)]
    pub(crate) fn of(scan: &[[f32; 3]], band: (f64, f64)) -> Self {
        let mut out = Self::default();
        out.fill(scan, band, None);
        out
    }
}

/// The grid and its per-cell memory.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    config: GridConfig,
    nx: usize,
    ny: usize,
    /// Value G at the end of frame `written[i]`.
    value: Vec<f32>,
    written: Vec<u32>,
    /// State this frame (valid when `state_frame[i] == frame`).
    state: Vec<u8>,
    state_frame: Vec<u32>,
    /// State in the frame before (`Unobserved` unless it was touched then).
    previous_state: Vec<u8>,
    /// Frames in a row the cell has been occupied, up to this one (saturating).
    occupied_run: Vec<u8>,
    /// Frame in which a free ray last passed through the cell (kept even where the
    /// neighbour state overrides free).
    through_frame: Vec<u32>,
    /// A second value, discounted by `arrival_gamma` (a longer memory), at the end of
    /// frame `written[i]`.
    slow_value: Vec<f32>,
    /// Index into `occupied` for occupied cells of this frame.
    slot: Vec<u32>,
    frame: u32,
    touched: Vec<u32>,
    occupied: Vec<u32>,
    sums: Vec<CellSum>,
    /// Map-frame lower-left corner of the grid now (moves when it follows the robot).
    origin: [f64; 2],
    /// A following window has been placed on the LiDAR.
    placed: bool,
    /// Times the window moved, and times its memory was cleared.
    moves: u64,
    resets: u64,
    /// Solid angle one point of the scan stands for, steradians (0 = not known).
    point_solid_angle_sr: f64,
}

/// What the points of one occupied cell add up to in a frame.
#[derive(Debug, Clone, Copy)]
struct CellSum {
    x: f64,
    y: f64,
    points: u32,
    /// Highest point of the cell, map z.
    z_max: f64,
}

impl CellSum {
    /// The cell at index `i` of a grid `nx` cells wide, with these points.
    fn cell(&self, i: usize, nx: usize) -> DynamicCell {
        DynamicCell { ix: (i % nx) as u32, iy: (i / nx) as u32, sum_x: self.x, sum_y: self.y, points: self.points, z_max: self.z_max }
    }
}

impl OccupancyGrid {
    /// A grid with every cell unobserved and value 0. The config must be validated.
    pub fn new(config: &GridConfig) -> Self {
        let nx = config.cells_x as usize;
        let ny = config.cells_y as usize;
        let n = nx * ny;
        Self {
            config: config.clone(),
            nx,
            ny,
            value: vec![0.0; n],
            written: vec![0; n],
            state: vec![0; n],
            state_frame: vec![0; n],
            previous_state: vec![0; n],
            occupied_run: vec![0; n],
            through_frame: vec![0; n],
            slow_value: vec![0.0; n],
            slot: vec![0; n],
            frame: 0,
            touched: Vec::new(),
            occupied: Vec::new(),
            sums: Vec::new(),
            origin: [config.origin_x_m, config.origin_y_m],
            placed: false,
            moves: 0,
            resets: 0,
            point_solid_angle_sr: 0.0,
        }
    }

    /// Map-frame lower-left corner of the grid now, metres.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// Times a following window moved, and times the memory was cleared.
    pub fn moves_and_resets(&self) -> (u64, u64) {
        (self.moves, self.resets)
    }

    /// Sets the solid angle one point of the scan stands for (steradians; 0 = not known),
    /// which tells how far apart the scan's points lie at a range
    /// (`arrival_seen_through_spacing`).
    pub fn set_point_solid_angle(&mut self, sr: f64) {
        self.point_solid_angle_sr = if sr.is_finite() && sr > 0.0 { sr } else { 0.0 };
    }

    /// Forgets every cell (all unobserved, value 0), keeping the window where it is.
    pub fn reset(&mut self) {
        self.clear();
        self.resets += 1;
    }

    fn clear(&mut self) {
        self.value.iter_mut().for_each(|v| *v = 0.0);
        self.written.iter_mut().for_each(|w| *w = self.frame);
        self.state_frame.iter_mut().for_each(|f| *f = 0);
        self.previous_state.iter_mut().for_each(|s| *s = 0);
        self.occupied_run.iter_mut().for_each(|s| *s = 0);
        self.through_frame.iter_mut().for_each(|f| *f = 0);
        self.slow_value.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Where a following window will be for a LiDAR at `lidar_in_map`: its origin, and
    /// the move in cells (`None` when it stays, or for a fixed grid).
    fn planned(&self, lidar_in_map: [f64; 3]) -> ([f64; 2], Option<(i64, i64)>) {
        if !(self.config.follow_robot && lidar_in_map[0].is_finite() && lidar_in_map[1].is_finite()) {
            return (self.origin, None);
        }
        let r = self.config.resolution_m;
        let half = [self.nx as f64 * r / 2.0, self.ny as f64 * r / 2.0];
        if !self.placed {
            // Snapped to the configured origin's lattice, so cells stay where they were.
            let snapped = |v: f64, h: f64, base: f64| base + ((v - h - base) / r).round() * r;
            let origin =
                [snapped(lidar_in_map[0], half[0], self.config.origin_x_m), snapped(lidar_in_map[1], half[1], self.config.origin_y_m)];
            return (origin, Some((0, 0)));
        }
        let limit = if self.config.recenter_m > 0.0 { self.config.recenter_m } else { 0.5 * half[0].min(half[1]) };
        let off = [lidar_in_map[0] - (self.origin[0] + half[0]), lidar_in_map[1] - (self.origin[1] + half[1])];
        if off[0].abs() <= limit && off[1].abs() <= limit {
            return (self.origin, None);
        }
        let (dx, dy) = ((off[0] / r).round() as i64, (off[1] / r).round() as i64);
        ([self.origin[0] + dx as f64 * r, self.origin[1] + dy as f64 * r], Some((dx, dy)))
    }

    /// The origin the grid will have once it has followed a LiDAR at `lidar_in_map` (the
    /// grid itself is not moved): ask [`OccupancyGrid::cell_in`] about a scan before
    /// [`OccupancyGrid::update`].
    pub fn origin_after_follow(&self, lidar_in_map: [f64; 3]) -> [f64; 2] {
        self.planned(lidar_in_map).0
    }

    /// The cell that would hold a map-frame point were the grid's origin `origin`.
    pub fn cell_in(&self, origin: [f64; 2], x: f64, y: f64) -> Option<(u32, u32)> {
        let r = self.config.resolution_m;
        let (gx, gy) = ((x - origin[0]) / r, (y - origin[1]) / r);
        if !(gx >= 0.0 && gy >= 0.0 && gx < self.nx as f64 && gy < self.ny as f64) {
            return None;
        }
        Some((gx as u32, gy as u32))
    }

    /// Places a following window on the LiDAR, or moves it by whole cells when the LiDAR
    /// has strayed more than `recenter_m` from its centre; cells that stay in the window
    /// keep their memory, cells that come in start unobserved. A fixed grid never moves.
    /// [`OccupancyGrid::update`] calls it.
    pub fn follow(&mut self, lidar_in_map: [f64; 3]) {
        let (origin, shift) = self.planned(lidar_in_map);
        let Some((dx, dy)) = shift else { return };
        if self.placed {
            self.shift(dx, dy);
            self.moves += 1;
        }
        self.origin = origin;
        self.placed = true;
    }

    /// Moves the window by `(dx, dy)` cells: the cell at local `(x, y)` becomes `(x - dx,
    /// y - dy)`.
    fn shift(&mut self, dx: i64, dy: i64) {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        if dx.abs() >= nx || dy.abs() >= ny {
            self.clear();
            return;
        }
        let frame = self.frame;
        let n = self.value.len();
        let mut value = vec![0.0f32; n];
        let mut written = vec![frame; n];
        let mut state = vec![0u8; n];
        let mut state_frame = vec![0u32; n];
        let mut previous_state = vec![0u8; n];
        let mut occupied_run = vec![0u8; n];
        let mut slow_value = vec![0.0f32; n];
        for y in 0..ny {
            let sy = y + dy;
            if sy < 0 || sy >= ny {
                continue;
            }
            for x in 0..nx {
                let sx = x + dx;
                if sx < 0 || sx >= nx {
                    continue;
                }
                let (to, from) = ((y * nx + x) as usize, (sy * nx + sx) as usize);
                value[to] = self.value[from];
                written[to] = self.written[from];
                state[to] = self.state[from];
                state_frame[to] = self.state_frame[from];
                previous_state[to] = self.previous_state[from];
                occupied_run[to] = self.occupied_run[from];
                slow_value[to] = self.slow_value[from];
            }
        }
        self.value = value;
        self.written = written;
        self.state = state;
        self.state_frame = state_frame;
        self.previous_state = previous_state;
        self.occupied_run = occupied_run;
        // `through_frame` is not moved: it only counts for the frame that sets it, and the
        // window moves before the frame's tracing, so every stamp in it is older by then.
        self.slow_value = slow_value;
    }

    /// The cell containing a map-frame point, if it is inside the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        self.cell_in(self.origin, x, y)
    }

    /// The value G of a cell as of the last update (unobserved frames applied).
    pub fn value(&self, ix: u32, iy: u32) -> f32 {
        let i = iy as usize * self.nx + ix as usize;
        if i >= self.value.len() {
            return 0.0;
        }
        self.value_at(i, self.frame)
    }

    /// The state a cell got in the last update.
    pub fn state(&self, ix: u32, iy: u32) -> CellState {
        let i = iy as usize * self.nx + ix as usize;
        match self.state_frame.get(i) {
            Some(&f) if f == self.frame && self.frame > 0 => CellState::from_u8(self.state[i]),
            _ => CellState::Unobserved,
        }
    }

    /// Frames processed so far.
    pub fn frames(&self) -> u32 {
        self.frame
    }

    /// Value of cell `i` at the end of `frame`: the stored value with the frames it went
    /// unobserved since applied in closed form (none under previous-state keying).
    fn value_at(&self, i: usize, frame: u32) -> f32 {
        self.decayed(self.value[i], i, frame, self.config.gamma)
    }

    /// The slow value of cell `i` at the end of `frame`, as [`Self::value_at`] with
    /// discount `gamma`.
    fn slow_at(&self, i: usize, frame: u32, gamma: f32) -> f32 {
        self.decayed(self.slow_value[i], i, frame, gamma)
    }

    /// `g`, cell `i`'s value as last written, with the frames until `frame` it went
    /// unobserved applied at discount `gamma` (`G_k = u + gamma^k (G_0 - u)`).
    fn decayed(&self, g: f32, i: usize, frame: u32, gamma: f32) -> f32 {
        let missed = frame.saturating_sub(self.written[i]);
        if missed == 0 || self.config.keying == RewardKeying::Previous {
            return g;
        }
        let u = self.config.rewards.unobserved;
        u + gamma.powi(missed.min(i32::MAX as u32) as i32) * (g - u)
    }

    fn touch(&mut self, i: usize, state: CellState) {
        self.cells().touch(i, state);
    }

    /// The per-cell state of this frame, borrowed apart from the rest of the grid.
    fn cells(&mut self) -> FrameCells<'_> {
        FrameCells {
            frame: self.frame,
            state: &mut self.state,
            state_frame: &mut self.state_frame,
            previous_state: &mut self.previous_state,
            through_frame: &mut self.through_frame,
            touched: &mut self.touched,
        }
    }

    /// The grid's height band, map z (inclusive).
    pub fn band(&self) -> (f64, f64) {
        (self.config.floor_z_m + self.config.min_height_m, self.config.floor_z_m + self.config.max_height_m)
    }

    /// One frame: decides every observed cell's state, updates values, and returns the
    /// dynamic cells into `dynamic` (cleared first).
    pub fn update(
        &mut self,
        points_in_map: &[[f32; 3]],
        lidar_in_map: [f64; 3],
        body: Option<&OwnBody>,
        dynamic: &mut Vec<DynamicCell>,
    ) -> PointCounts {
        let mut band = BandPoints::default();
        band.fill(points_in_map, self.band(), body);
        self.update_band(&band, lidar_in_map, dynamic)
    }

    /// [`Self::update`] on a scan already passed through the grid's band
    /// ([`BandPoints::fill`] with [`Self::band`] and this frame's body).
    pub fn update_band(&mut self, band: &BandPoints, lidar_in_map: [f64; 3], dynamic: &mut Vec<DynamicCell>) -> PointCounts {
        dynamic.clear();
        self.follow(lidar_in_map);
        self.frame = self.frame.wrapping_add(1);
        if self.frame == 0 {
            // 2^32 frames (13 years at 10 Hz): restart the frame stamps.
            self.written.iter_mut().for_each(|w| *w = 0);
            self.state_frame.iter_mut().for_each(|w| *w = 0);
            self.through_frame.iter_mut().for_each(|w| *w = 0);
            self.frame = 1;
        }
        self.touched.clear();
        self.occupied.clear();
        self.sums.clear();
        let mut counts = band.skipped;
        let res = self.config.resolution_m;
        let (ox, oy) = (self.origin[0], self.origin[1]);
        let inv_res = 1.0 / res;
        let (nx, ny) = (self.nx as f64, self.ny as f64);

        // 2. Occupied: every cell holding at least one point.
        for p in &band.points {
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let gx = (x - ox) * inv_res;
            let gy = (y - oy) * inv_res;
            if !(gx >= 0.0 && gy >= 0.0 && gx < nx && gy < ny) {
                counts.out_of_grid += 1;
                continue;
            }
            counts.used += 1;
            // Both lie in [0, n): through i64, which is one instruction (usize is not).
            let i = gy as i64 as usize * self.nx + gx as i64 as usize;
            if self.state_frame[i] == self.frame {
                let s = self.slot[i] as usize;
                let e = &mut self.sums[s];
                e.x += x;
                e.y += y;
                e.points += 1;
                e.z_max = e.z_max.max(z);
            } else {
                self.touch(i, CellState::Occupied);
                self.slot[i] = self.occupied.len() as u32;
                self.occupied.push(i as u32);
                self.sums.push(CellSum { x, y, points: 1, z_max: z });
            }
        }

        // 3. Free: cells on the 2D ray from the LiDAR to each occupied cell's centre.
        let start = ((lidar_in_map[0] - ox) * inv_res, (lidar_in_map[1] - oy) * inv_res);
        // Seen through only where the scan resolves a cell: its points at most
        // `arrival_seen_through_spacing` cells apart (range in cells times the angular
        // size of a point, the square root of its solid angle).
        let through_r2 = if self.point_solid_angle_sr > 0.0 && self.config.arrival_seen_through_spacing > 0.0 {
            self.config.arrival_seen_through_spacing.powi(2) / self.point_solid_angle_sr
        } else {
            -1.0 // none
        };
        // The cells' arrays borrowed apart from the grid: the walks' stores then cannot
        // alias them, and the compiler keeps their bases in registers.
        let occupied = std::mem::take(&mut self.occupied);
        let (nxi, nyi) = (self.nx, self.ny);
        let mut cells = self.cells();
        if start.0.is_finite() && start.1.is_finite() {
            for &i in &occupied {
                let i = i as usize;
                let (tx, ty) = (i % nxi, i / nxi);
                let end = (tx as f64 + 0.5, ty as f64 + 0.5);
                let Some((s, e)) = clip_segment(start, end, nx, ny) else { continue };
                let (tx, ty) = (tx as i64, ty as i64);
                trace_cells(s, e, |cx, cy| {
                    if (cx == tx && cy == ty) || cx < 0 || cy < 0 || cx as usize >= nxi || cy as usize >= nyi {
                        return;
                    }
                    let j = cy as usize * nxi + cx as usize;
                    if !cells.occupied_now(j) {
                        cells.touch(j, CellState::Free);
                        cells.through_frame[j] = cells.frame;
                    }
                });
            }
        }

        // 4. Neighbor: the 8 cells around each occupied cell (overrides Free).
        for &i in &occupied {
            let i = i as usize;
            let (cx, cy) = ((i % nxi) as i64, (i / nxi) as i64);
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let (qx, qy) = (cx + dx, cy + dy);
                    if qx < 0 || qy < 0 || qx as usize >= nxi || qy as usize >= nyi {
                        continue;
                    }
                    let j = qy as usize * nxi + qx as usize;
                    if !cells.occupied_now(j) {
                        cells.touch(j, CellState::Neighbor);
                    }
                }
            }
        }
        self.occupied = occupied;

        // Values: G(t+1) = (1 - gamma) r/R + gamma G(t); dynamic cells use G(t).
        let gamma = self.config.gamma;
        let rewards = self.config.rewards;
        let tau = self.config.tau_dynamic;
        let (arrival_gamma, arrival_value) = (self.config.arrival_gamma, self.config.arrival_value);
        let arrival_neighbor = self.config.arrival_neighbor_reward;
        let arrival_through = self.config.arrival_seen_through_reward;
        // Whether the scan resolves cell `i` (asked once a cell, of the neighbours a ray
        // passed through, not at every step of every ray).
        let resolved = |i: usize| {
            let (ddx, ddy) = ((i % nxi) as f64 + 0.5 - start.0, (i / nxi) as f64 + 0.5 - start.1);
            ddx * ddx + ddy * ddy <= through_r2
        };
        let arrival_min_run = self.config.arrival_occupied_frames.max(1);
        let keying = self.config.keying;
        for k in 0..self.touched.len() {
            let i = self.touched[k] as usize;
            let state = CellState::from_u8(self.state[i]);
            let before = self.value_at(i, self.frame - 1);
            let keyed = match keying {
                RewardKeying::Current => Some(state),
                RewardKeying::Previous if state == CellState::Occupied => Some(CellState::from_u8(self.previous_state[i])),
                RewardKeying::Previous => None,
            };
            let Some(keyed) = keyed else { continue };
            let reward = match keyed {
                CellState::Free => rewards.free,
                CellState::Occupied => rewards.occupied,
                CellState::Unobserved => rewards.unobserved,
                CellState::Neighbor => rewards.neighbor,
            };
            // The table is in units of R, so the normalised reward r/R is the entry itself.
            let after = (1.0 - gamma) * reward + gamma * before;
            // Arrived: long seen free (the slow value), and occupied for some frames in a
            // row: a wall seen at a grazing angle is hit in scattered frames; a body stays.
            let slow_before = self.slow_at(i, self.frame - 1, arrival_gamma);
            let slow_reward = match keyed {
                CellState::Neighbor if self.through_frame[i] == self.frame && resolved(i) => arrival_through,
                CellState::Neighbor => arrival_neighbor,
                _ => reward,
            };
            self.slow_value[i] = (1.0 - arrival_gamma) * slow_reward + arrival_gamma * slow_before;
            self.value[i] = after;
            self.written[i] = self.frame;
            let run = if state != CellState::Occupied {
                0
            } else if self.previous_state[i] == CellState::Occupied as u8 {
                self.occupied_run[i].saturating_add(1)
            } else {
                1
            };
            self.occupied_run[i] = run;
            let arrived = arrival_gamma > 0.0 && slow_before < arrival_value && u32::from(run) >= arrival_min_run;
            if state == CellState::Occupied && (before < tau || arrived) {
                dynamic.push(self.sums[self.slot[i] as usize].cell(i, self.nx));
            }
        }
        counts
    }
}

impl OccupancyGrid {
    /// Fills `out` (cleared first) with every occupied cell of the last frame, dynamic or
    /// not: structure (whose cells the ray tracing flickers between free and occupied, so
    /// some are dynamic) and people, standing or walking.
    pub fn occupied_cells(&self, out: &mut Vec<DynamicCell>) {
        out.clear();
        out.extend(self.occupied.iter().zip(&self.sums).map(|(&i, e)| e.cell(i as usize, self.nx)));
    }
}

/// The grid's per-cell state of this frame, borrowed apart from the rest of the grid.
struct FrameCells<'a> {
    frame: u32,
    state: &'a mut [u8],
    state_frame: &'a mut [u32],
    previous_state: &'a mut [u8],
    through_frame: &'a mut [u32],
    touched: &'a mut Vec<u32>,
}

impl FrameCells<'_> {
    /// Whether cell `i` holds a point this frame.
    fn occupied_now(&self, i: usize) -> bool {
        self.state_frame[i] == self.frame && self.state[i] == CellState::Occupied as u8
    }

    /// Gives cell `i` its state this frame; its first touch of the frame keeps the state
    /// it had in the frame before (`Unobserved` if it had none) and lists it.
    fn touch(&mut self, i: usize, state: CellState) {
        if self.state_frame[i] != self.frame {
            self.previous_state[i] = if self.state_frame[i] + 1 == self.frame { self.state[i] } else { 0 };
            self.state_frame[i] = self.frame;
            self.touched.push(i as u32);
        }
        self.state[i] = state as u8;
    }
}

/// Clips the segment `start -> end` (cell units) to the box `[0, nx] x [0, ny]`
/// (Liang–Barsky). `None` when it misses the box.
fn clip_segment(start: (f64, f64), end: (f64, f64), nx: f64, ny: f64) -> Option<((f64, f64), (f64, f64))> {
    // Keep the clipped start strictly inside so it lands in a boundary cell.
    let eps = 1e-9;
    let clamp = |v: f64, hi: f64| v.clamp(0.0, hi - eps);
    let (dx, dy) = (end.0 - start.0, end.1 - start.1);
    let at = |t: f64| (clamp(start.0 + t * dx, nx), clamp(start.1 + t * dy, ny));
    let inside = |p: (f64, f64)| p.0 >= 0.0 && p.0 <= nx - eps && p.1 >= 0.0 && p.1 <= ny - eps;
    if inside(start) && inside(end) {
        // The LiDAR in its grid and a cell's centre (every ray of a frame): the tests
        // below give 0 and 1, here without their four divisions.
        return Some((at(0.0), at(1.0)));
    }
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, start.0), (dx, nx - start.0), (-dy, start.1), (dy, ny - start.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    Some((at(t0), at(t1)))
}

/// `v.floor() as i64` without the library call `floor` is on a CPU without SSE 4.1 (the
/// x86-64 baseline the robot's build targets).
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v { t.saturating_sub(1) } else { t }
}

/// Visits, in order, every cell that the segment `start -> end` passes through
/// (Amanatides–Woo), both end cells included. Coordinates are in cell units: cell
/// `(i, j)` covers `[i, i+1) x [j, j+1)`. Each step moves to a 4-neighbour, and the walk
/// takes exactly `|di| + |dj|` steps, so it always ends in the end cell.
pub fn trace_cells(start: (f64, f64), end: (f64, f64), mut visit: impl FnMut(i64, i64)) {
    let (x0, y0) = start;
    let (x1, y1) = end;
    if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
        return;
    }
    let mut ix = floor_i64(x0);
    let mut iy = floor_i64(y0);
    let ex = floor_i64(x1);
    let ey = floor_i64(y1);
    let (dx, dy) = (x1 - x0, y1 - y0);
    let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
    let delta_x = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
    let delta_y = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
    let mut t_max_x = if dx > 0.0 {
        (ix as f64 + 1.0 - x0) * delta_x
    } else if dx < 0.0 {
        (x0 - ix as f64) * delta_x
    } else {
        f64::INFINITY
    };
    let mut t_max_y = if dy > 0.0 {
        (iy as f64 + 1.0 - y0) * delta_y
    } else if dy < 0.0 {
        (y0 - iy as f64) * delta_y
    } else {
        f64::INFINITY
    };
    visit(ix, iy);
    let steps = (ex - ix).abs() + (ey - iy).abs();
    for _ in 0..steps {
        let step_in_x = if ix == ex {
            false
        } else if iy == ey {
            true
        } else {
            t_max_x < t_max_y
        };
        if step_in_x {
            ix += step_x;
            t_max_x += delta_x;
        } else {
            iy += step_y;
            t_max_y += delta_y;
        }
        visit(ix, iy);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Does the segment meet the square `[i-m, i+1+m] x [j-m, j+1+m]` (slab test)?
    fn segment_meets_cell(a: (f64, f64), b: (f64, f64), i: i64, j: i64, margin: f64) -> bool {
        let lo = (i as f64 - margin, j as f64 - margin);
        let hi = (i as f64 + 1.0 + margin, j as f64 + 1.0 + margin);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for axis in 0..2 {
            let (p, d, l, h) = if axis == 0 { (a.0, b.0 - a.0, lo.0, hi.0) } else { (a.1, b.1 - a.1, lo.1, hi.1) };
            if d.abs() < 1e-15 {
                if p < l || p > h {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((l - p) / d, (h - p) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
            }
        }
        t0 <= t1
    }

    #[test]
    fn floor_without_the_library_is_floor_at_the_edges() {
        for v in [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1e-300, -1e-300, 34.999_999_999, -7.000_000_1, 9.3e18, -9.3e18, f64::MAX, f64::MIN] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    proptest! {
        #[test]
        fn floor_without_the_library_is_floor(v in -1e15f64..1e15) {
            prop_assert_eq!(floor_i64(v), v.floor() as i64);
        }

        #[test]
        fn ray_tracing_visits_exactly_the_cells_between_two_points(
            x0 in 0.0f64..30.0, y0 in 0.0f64..30.0, x1 in 0.0f64..30.0, y1 in 0.0f64..30.0,
        ) {
            let mut visited = Vec::new();
            trace_cells((x0, y0), (x1, y1), |i, j| visited.push((i, j)));
            prop_assert_eq!(visited.first().copied(), Some((x0.floor() as i64, y0.floor() as i64)));
            prop_assert_eq!(visited.last().copied(), Some((x1.floor() as i64, y1.floor() as i64)));
            for w in visited.windows(2) {
                let d = (w[0].0 - w[1].0).abs() + (w[0].1 - w[1].1).abs();
                prop_assert_eq!(d, 1, "not a 4-neighbour step: {:?}", w);
            }
            let set: std::collections::HashSet<_> = visited.iter().copied().collect();
            prop_assert_eq!(set.len(), visited.len(), "a cell was visited twice");
            // Every visited cell touches the segment (up to float slack)...
            for &(i, j) in &visited {
                prop_assert!(segment_meets_cell((x0, y0), (x1, y1), i, j, 1e-6), "visited {:?} off the segment", (i, j));
            }
            // ...and every cell the segment crosses through its interior is visited.
            let (ilo, ihi) = (x0.min(x1).floor() as i64, x0.max(x1).floor() as i64);
            let (jlo, jhi) = (y0.min(y1).floor() as i64, y0.max(y1).floor() as i64);
            for i in ilo..=ihi {
                for j in jlo..=jhi {
                    if segment_meets_cell((x0, y0), (x1, y1), i, j, -1e-6) {
                        prop_assert!(set.contains(&(i, j)), "cell {:?} crossed but not visited", (i, j));
                    }
                }
            }
        }
    }

    #[test]
    fn trace_axis_aligned_and_single_cell() {
        let mut v = Vec::new();
        trace_cells((0.5, 0.5), (3.5, 0.5), |i, j| v.push((i, j)));
        assert_eq!(v, vec![(0, 0), (1, 0), (2, 0), (3, 0)]);
        v.clear();
        trace_cells((2.2, 2.7), (2.9, 2.1), |i, j| v.push((i, j)));
        assert_eq!(v, vec![(2, 2)]);
        v.clear();
        trace_cells((3.5, 3.5), (3.5, 0.5), |i, j| v.push((i, j)));
        assert_eq!(v, vec![(3, 3), (3, 2), (3, 1), (3, 0)]);
    }

    fn grid(cells: u32) -> OccupancyGrid {
        OccupancyGrid::new(&GridConfig { cells_x: cells, cells_y: cells, resolution_m: 1.0, ..GridConfig::default() })
    }

    #[test]
    fn states_follow_the_papers_order() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        // LiDAR at (0.5, 0.5), one point in cell (5, 0).
        g.update(&[[5.5, 0.5, 1.0]], [0.5, 0.5, 0.5], None, &mut dynamic);
        assert_eq!(g.state(5, 0), CellState::Occupied);
        assert_eq!(g.state(2, 0), CellState::Free);
        assert_eq!(g.state(0, 0), CellState::Free);
        // Neighbours override free: (4, 0) is on the ray and next to the occupied cell.
        assert_eq!(g.state(4, 0), CellState::Neighbor);
        assert_eq!(g.state(6, 1), CellState::Neighbor);
        assert_eq!(g.state(5, 5), CellState::Unobserved);
        assert!((g.value(5, 0) - 0.1).abs() < 1e-6);
        assert!((g.value(2, 0) + 0.1).abs() < 1e-6);
        assert!(dynamic.is_empty(), "a first sight has value 0, not below tau 0");
    }

    #[test]
    fn something_standing_where_space_was_free_is_dynamic_then_becomes_static() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        // Wall at x = 8 seen through free space at x = 4 for a while.
        let wall = [8.5f32, 0.5, 1.0];
        for _ in 0..20 {
            g.update(&[wall], [0.5, 0.5, 0.5], None, &mut dynamic);
            assert!(dynamic.is_empty());
        }
        assert!(g.value(4, 0) < -0.8);
        // A worker steps into cell 4 and stays.
        let mut dynamic_frames = 0;
        for frame in 0..30 {
            g.update(&[wall, [4.4, 0.6, 1.0], [4.6, 0.4, 1.2]], [0.5, 0.5, 0.5], None, &mut dynamic);
            if frame == 0 {
                assert_eq!(dynamic.len(), 1);
                let d = dynamic[0];
                assert_eq!((d.ix, d.iy, d.points), (4, 0, 2));
                assert!((d.sum_x / 2.0 - 4.5).abs() < 1e-6);
            }
            dynamic_frames += usize::from(!dynamic.is_empty());
        }
        // ln(1.8)/ln(1/0.9) ≈ 5.6 frames to climb from -0.8 to 0, so ~6 dynamic frames.
        assert!((5..=8).contains(&dynamic_frames), "{dynamic_frames}");
    }

    /// Frames in which a body walking slowly along y = 0.5 (cells of 1 m, wall at x = 19
    /// seen through the floor it walks on) is flagged dynamic, with `arrival_gamma` on or
    /// off.
    fn slow_walker_dynamic_frames(arrival_gamma: f32, speed_cells_per_frame: f64) -> (usize, usize) {
        let config = GridConfig { cells_x: 20, cells_y: 2, resolution_m: 1.0, arrival_gamma, ..GridConfig::default() };
        let mut g = OccupancyGrid::new(&config);
        let mut dynamic = Vec::new();
        let wall = [19.5f32, 0.5, 1.0];
        // The floor is seen free for a long while first.
        for _ in 0..300 {
            g.update(&[wall], [0.5, 0.5, 0.5], None, &mut dynamic);
        }
        let (mut frames, mut flagged) = (0, 0);
        let mut x = 4.2;
        while x < 14.0 {
            g.update(&[wall, [x as f32, 0.5, 1.0]], [0.5, 0.5, 0.5], None, &mut dynamic);
            frames += 1;
            flagged += usize::from(!dynamic.is_empty());
            x += speed_cells_per_frame;
        }
        (frames, flagged)
    }

    #[test]
    fn a_slow_walker_is_flagged_only_with_the_arrival_rule() {
        // 0.1 cells a frame (0.3 m/s on 0.3 m cells at 10 Hz, the slow scene): the
        // neighbour reward lifts each cell before the walker enters it.
        let (frames, paper) = slow_walker_dynamic_frames(0.0, 0.1);
        assert!(paper * 10 < frames, "the paper's rule flags a slow walker rarely: {paper} of {frames}");
        let (frames, arrival) = slow_walker_dynamic_frames(0.995, 0.1);
        assert!(arrival * 2 > frames, "arrival flags him most of the time: {arrival} of {frames}");
    }

    #[test]
    fn a_wall_hit_in_scattered_frames_is_not_an_arrival() {
        // A wall cell a sparse LiDAR sees at a grazing angle: long seen free (rays to
        // farther wall points pass through it), then its neighbour is hit for a while
        // (which lifts its value above tau), then it is hit once, and again free. The
        // arrival rule must flag it no more often than the paper's rule does.
        let run = |arrival_gamma: f32| {
            let config = GridConfig { cells_x: 20, cells_y: 2, resolution_m: 1.0, arrival_gamma, ..GridConfig::default() };
            let mut g = OccupancyGrid::new(&config);
            let mut dynamic = Vec::new();
            let far = [19.5f32, 0.5, 1.0];
            let mut flagged = 0;
            for frame in 0..2000 {
                let points: &[[f32; 3]] = match frame % 100 {
                    90..=98 => &[far, [9.5, 0.5, 1.0]],
                    99 => &[far, [8.5, 0.5, 1.0]],
                    _ => &[far],
                };
                g.update(points, [0.5, 0.5, 0.5], None, &mut dynamic);
                flagged += dynamic.iter().filter(|d| d.ix == 8).count();
            }
            flagged
        };
        assert_eq!(run(0.995), run(0.0));
    }

    #[test]
    fn a_worker_stepping_up_to_a_wall_arrives_only_if_neighbour_cells_count_as_empty() {
        // A wall along y = 1 (row 1), seen every frame; a worker steps into row 0 beside it
        // and stays: his cell has been the wall's neighbour (+1) all along.
        let run = |arrival_neighbor_reward: f32| {
            let config = GridConfig { cells_x: 20, cells_y: 3, resolution_m: 1.0, arrival_neighbor_reward, ..GridConfig::default() };
            let mut g = OccupancyGrid::new(&config);
            let mut dynamic = Vec::new();
            let wall: Vec<[f32; 3]> = (2..18).map(|x| [x as f32 + 0.5, 1.5, 1.0]).collect();
            for _ in 0..300 {
                g.update(&wall, [0.5, 0.5, 0.5], None, &mut dynamic);
            }
            let mut with_worker = wall.clone();
            with_worker.push([9.5, 0.5, 1.0]);
            let mut flagged = 0;
            for _ in 0..10 {
                g.update(&with_worker, [0.5, 0.5, 0.5], None, &mut dynamic);
                flagged += dynamic.iter().filter(|d| (d.ix, d.iy) == (9, 0)).count();
            }
            flagged
        };
        assert_eq!(run(1.0), 0, "the paper's neighbour reward hides him");
        assert!(run(-1.0) >= 8, "counted as empty, his cell arrives: {}", run(-1.0));
    }

    #[test]
    fn a_worker_walking_along_a_wall_closer_than_a_cell_arrives_where_the_lidar_sees_through_his_cell() {
        // A wall along row 2 (its face at y = 2.05), the LiDAR in row 0: the rays to the
        // wall pass through row 1, which the wall's neighbour reward lifts in every frame.
        // A worker steps into row 1 under the LiDAR's eyes and stays.
        let run = |arrival_seen_through_reward: f32, point_solid_angle_sr: f64| {
            let config = GridConfig { cells_x: 20, cells_y: 3, resolution_m: 1.0, arrival_seen_through_reward, ..GridConfig::default() };
            let mut g = OccupancyGrid::new(&config);
            g.set_point_solid_angle(point_solid_angle_sr);
            let mut dynamic = Vec::new();
            let wall: Vec<[f32; 3]> = (2..18).map(|x| [x as f32 + 0.5, 2.05, 1.0]).collect();
            let lidar = [10.5, 0.5, 0.5];
            for _ in 0..300 {
                g.update(&wall, lidar, None, &mut dynamic);
            }
            let mut with_worker = wall.clone();
            with_worker.push([9.5, 1.6, 1.0]);
            let mut flagged = 0;
            for _ in 0..10 {
                g.update(&with_worker, lidar, None, &mut dynamic);
                flagged += dynamic.iter().filter(|d| (d.ix, d.iy) == (9, 1)).count();
            }
            flagged
        };
        // A dense scan (points 0.01 cells apart at 10 cells): his cell is seen through.
        let dense = 1e-6;
        assert_eq!(run(1.0, dense), 0, "as any neighbour cell, the wall's reward hides him");
        assert!(run(-1.0, dense) >= 8, "seen through, his cell was long empty: {}", run(-1.0, dense));
        // A scan too sparse to resolve a cell one cell away (points 2 cells apart at 1 m),
        // or one whose density is not known yet: no cell counts as seen through.
        assert_eq!(run(-1.0, 4.0), 0);
        assert_eq!(run(-1.0, 0.0), 0);
    }

    /// A scan of a square room of walls 6 m from the LiDAR (points every 0.25 m).
    fn room(cx: f64, cy: f64) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for k in -24..=24 {
            let t = f64::from(k) * 0.25;
            for (x, y) in [(cx + t, cy - 6.0), (cx + t, cy + 6.0), (cx - 6.0, cy + t), (cx + 6.0, cy + t)] {
                pts.push([x as f32, y as f32, 1.0]);
            }
        }
        pts
    }

    #[test]
    fn a_following_window_moves_with_the_lidar_and_keeps_what_it_saw() {
        // 20 x 20 cells of 1 m: a fixed grid at the origin would lose the robot at x = 20.
        let config = GridConfig { cells_x: 20, cells_y: 20, resolution_m: 1.0, follow_robot: true, ..GridConfig::default() };
        let mut g = OccupancyGrid::new(&config);
        let mut dynamic = Vec::new();
        // The robot walks 30 m along x in a long corridor (walls at y = +-3, seen 4.5 m
        // ahead and behind), 0.1 m a frame.
        let corridor = |x0: f64| -> Vec<[f32; 3]> {
            (0..36)
                .flat_map(|k| {
                    let x = x0 - 4.5 + 0.25 * f64::from(k);
                    [[x as f32, 3.0, 1.0], [x as f32, -3.0, 1.0]]
                })
                .collect()
        };
        let mut ghost_frames = 0;
        for k in 0..300 {
            let x = 0.1 * f64::from(k);
            let counts = g.update(&corridor(x), [x, 0.0, 0.5], None, &mut dynamic);
            assert_eq!(counts.out_of_grid, 0, "the corridor stays inside the window");
            // The walls were seen before they came close: after the first frames, cells
            // coming into the window at its far edge are new (value 0, not dynamic).
            if k > 20 && !dynamic.is_empty() {
                ghost_frames += 1;
            }
            let centre = [g.origin()[0] + 10.0, g.origin()[1] + 10.0];
            assert!((centre[0] - x).abs() <= 5.0 + 1e-9 && centre[1].abs() <= 5.0 + 1e-9, "frame {k}: {centre:?}");
        }
        assert_eq!(ghost_frames, 0, "static walls never turn dynamic when the window moves");
        let (moves, resets) = g.moves_and_resets();
        assert!(moves >= 4 && resets == 0, "{moves} moves");
        // A cell that stayed in the window kept its memory: the wall beside the robot.
        let (ix, iy) = g.cell_of(29.9, 3.0).expect("inside");
        assert!(g.value(ix, iy) > 0.5, "{}", g.value(ix, iy));
        // Something standing in the free corridor ahead is dynamic, as in a fixed grid.
        g.update(&[corridor(30.0), vec![[32.3, 1.5, 1.0]]].concat(), [30.0, 0.0, 0.5], None, &mut dynamic);
        assert_eq!(dynamic.len(), 1, "{dynamic:?}");
    }

    #[test]
    fn a_fixed_grid_never_moves() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        let counts = g.update(&room(20.0, 20.0), [20.0, 20.0, 0.5], None, &mut dynamic);
        assert_eq!(g.origin(), [0.0, 0.0]);
        assert_eq!(counts.used, 0);
    }

    #[test]
    fn unobserved_cells_decay_lazily_to_zero() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        g.update(&[[5.5, 5.5, 1.0]], [0.5, 5.5, 0.5], None, &mut dynamic);
        let v1 = g.value(5, 5);
        // Ten frames observing only another corner.
        for _ in 0..10 {
            g.update(&[[0.5, 0.5, 1.0]], [0.5, 1.5, 0.5], None, &mut dynamic);
        }
        let expected = v1 * 0.9f32.powi(10);
        assert!((g.value(5, 5) - expected).abs() < 1e-6);
    }

    #[test]
    fn bad_points_are_counted_and_skipped() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        let pts = [
            [f32::NAN, 1.0, 1.0],
            [1.0, f32::INFINITY, 1.0],
            [1.0, 1.0, 0.01],
            [1.0, 1.0, 5.0],
            [-3.0, 1.0, 1.0],
            [100.0, 1.0, 1.0],
            [1.5, 1.5, 1.0],
        ];
        let c = g.update(&pts, [0.5, 0.5, 0.5], None, &mut dynamic);
        assert_eq!(c, PointCounts { used: 1, non_finite: 2, out_of_band: 2, out_of_grid: 2, own_body: 0 });
    }

    #[test]
    fn lidar_outside_the_grid_still_traces_the_inside_part() {
        let mut g = grid(10);
        let mut dynamic = Vec::new();
        g.update(&[[5.5, 0.5, 1.0]], [-20.5, 0.5, 0.5], None, &mut dynamic);
        assert_eq!(g.state(0, 0), CellState::Free);
        assert_eq!(g.state(3, 0), CellState::Free);
        g.update(&[[5.5, 0.5, 1.0]], [f64::NAN, 0.5, 0.5], None, &mut dynamic);
        assert_eq!(g.state(5, 0), CellState::Occupied);
    }

    #[test]
    fn literal_previous_state_keying_flags_a_walker_less() {
        use crate::config::RewardKeying;
        let run = |keying| {
            let mut g = OccupancyGrid::new(&GridConfig { cells_x: 20, cells_y: 3, resolution_m: 1.0, keying, ..GridConfig::default() });
            let mut dynamic = Vec::new();
            let mut flagged = 0;
            for t in 0..60 {
                let mut pts = vec![[19.5f32, 1.5, 1.0]];
                if t >= 20 {
                    // A walker moving one cell every two frames across seen-free space.
                    pts.push([2.5 + (t - 20) as f32 * 0.4, 1.5, 1.0]);
                }
                g.update(&pts, [0.5, 1.5, 0.5], None, &mut dynamic);
                flagged += usize::from(!dynamic.is_empty());
            }
            flagged
        };
        let current = run(RewardKeying::Current);
        let previous = run(RewardKeying::Previous);
        assert!(current >= 30, "current keying flags the walker in most frames: {current}");
        assert!(previous < current / 2, "previous {previous} vs current {current}");
    }
}
