//! The scan's nearest returns by bearing about the LiDAR: what a still worker stands in
//! front of, and the surfaces a still worker is found on where the grid's cells run into
//! his wall or his neighbour.
//!
//! [`RangeProfile`] keeps, per 0.5-degree bin of map-frame azimuth, the nearest return in
//! the grid's height band and the surface it belongs to (the bin's returns within
//! `still.segment_depth_m` behind it: their centroid, highest point and count). Adjacent
//! bins whose surfaces lie at about the same range are one segment; a segment narrow as a
//! person that stands off the line of the returns beside it is a body, wherever its cells
//! touch: a worker 3 cm off his wall, two workers side by side.

use std::f64::consts::TAU;

use crate::cluster::DynamicObject;
use crate::config::StillConfig;
use crate::grid::BandPoints;

/// Bearing bins of [`RangeProfile`] (0.5 degrees each).
pub(crate) const PROFILE_BINS: usize = 720;

/// The nearest surface of one bin.
#[derive(Debug, Clone, Copy, Default)]
struct Surface {
    /// Sums of the surface's points' x and y, metres.
    sum_x: f64,
    sum_y: f64,
    /// Its nearest range, metres.
    range: f64,
    /// Squared range a point must lie within to join it (`range` plus the depth), m^2.
    hi_sq: f64,
    /// Highest point, map z.
    top_z: f64,
    points: u32,
}

/// A return in the band, kept for the profile's second pass.
#[derive(Debug, Clone, Copy)]
struct Return {
    range_sq: f64,
    /// The point as the scan gave it (half the memory of f64).
    point: [f32; 3],
    bin: u16,
}

/// The scan's nearest horizontal range by bearing about the LiDAR (map-frame azimuth),
/// over the points in the grid's height band off the robot's body (a dense scan read in
/// a stride, [`stride`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct RangeProfile {
    /// Squared nearest range per bin, m^2 (infinite: no return).
    nearest_sq: Vec<f64>,
    /// The nearest surface per bin (`points == 0`: no return).
    surfaces: Vec<Surface>,
    /// This frame's returns in the band (reused).
    returns: Vec<Return>,
}

/// A segment of the profile: a candidate body and the returns beside it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Segment {
    /// The surface's points as one object: centroid, half its chord (at least half a
    /// cell), points, bins, highest point.
    pub object: DynamicObject,
    /// The three returns before it and the three after it in bearing, nearest first.
    before: [Beside; 3],
    after: [Beside; 3],
    /// Range of the segment's nearest surface, metres.
    range: f64,
}

#[derive(Debug, Clone, Copy)]
struct Beside {
    x: f64,
    y: f64,
    range: f64,
    /// Bearing from the segment's edge, degrees.
    off_deg: f64,
}

/// One bin with a return, in bearing order.
#[derive(Debug, Clone, Copy)]
struct Entry {
    bin: usize,
    x: f64,
    y: f64,
    range: f64,
    top_z: f64,
    points: u32,
}

impl RangeProfile {
    /// The bin of a direction: an arctangent within 0.004 rad (a bin is 0.0087), as the
    /// profile is made from every point of the scan.
    pub(crate) fn bin(dx: f64, dy: f64) -> usize {
        use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
        let (ax, ay) = (dx.abs(), dy.abs());
        let fast_atan = |t: f64| t * (FRAC_PI_4 + 0.273 * (1.0 - t));
        // Angle in [0, pi/2] from the x axis, then into its quadrant.
        let a = if ax >= ay { fast_atan(ay / ax.max(1e-12)) } else { FRAC_PI_2 - fast_atan(ax / ay) };
        let a = match (dx >= 0.0, dy >= 0.0) {
            (true, true) => a,
            (false, true) => PI - a,
            (false, false) => PI + a,
            (true, false) => TAU - a,
        };
        // A product, not a quotient: this runs for every point.
        ((a * (PROFILE_BINS as f64 / TAU)) as i64).clamp(0, PROFILE_BINS as i64 - 1) as usize
    }

    fn bin_of_angle(azimuth_rad: f64) -> usize {
        Self::bin(azimuth_rad.cos(), azimuth_rad.sin())
    }

    /// The bins a body of `half_width_m` spans in direction `(dx, dy)` at `range` from the
    /// sensor (the direction's bin and as many either side as its half-angle covers).
    fn spanned_bins(dx: f64, dy: f64, range: f64, half_width_m: f64) -> impl Iterator<Item = usize> {
        let half_rad = crate::geometry::half_angle(half_width_m, range);
        let side = (half_rad * PROFILE_BINS as f64 / TAU).ceil() as i64;
        let centre = Self::bin(dx, dy) as i64;
        (-side..=side).map(move |k| (centre + k).rem_euclid(PROFILE_BINS as i64) as usize)
    }

    /// Whether the scan hides a body of `half_width_m` at `at` from the LiDAR at `sensor`
    /// behind something short: of the bins it spans that hold a return, most hold one at
    /// least `gap_m` nearer than it (not one at its range: it is seen; nor beyond it: the
    /// scan sees through where it would be), and the nearest of those returns lies on a
    /// surface at most `max_extent_m` long (a machine, a stack, a column, a person; not a
    /// wall, behind which a worker has walked on into another room). No return on its
    /// bearings: not hidden.
    pub(crate) fn hides(&self, sensor: [f64; 2], at: [f64; 2], half_width_m: f64, gap_m: f64, max_extent_m: f64) -> bool {
        let (dx, dy) = (at[0] - sensor[0], at[1] - sensor[1]);
        let range = dx.hypot(dy);
        let near = range - gap_m;
        if self.nearest_sq.len() != PROFILE_BINS || near.is_nan() || near <= 0.0 {
            return false;
        }
        let (mut nearer, mut seen, mut front) = (0u32, 0u32, None::<usize>);
        for b in Self::spanned_bins(dx, dy, range, half_width_m) {
            let d = self.nearest_sq[b];
            if d.is_finite() {
                seen += 1;
                if d < near * near {
                    nearer += 1;
                    if front.is_none_or(|f| d < self.nearest_sq[f]) {
                        front = Some(b);
                    }
                }
            }
        }
        let Some(front) = front.filter(|_| 2 * nearer > seen) else { return false };
        let start = self.return_at(sensor, front);
        let end = |dir: i64| self.surface_end(sensor, front, dir, start, max_extent_m);
        match (end(-1), end(1)) {
            (Some(a), Some(b)) => (a[0] - b[0]).hypot(a[1] - b[1]) <= max_extent_m,
            _ => false,
        }
    }

    /// Whether the scan sees through where a body of `half_width_m` at `at` would stand:
    /// every bin it spans that holds a return holds it more than `gap_m` beyond it. Then
    /// the nearest of those returns' range from `sensor`, metres; `None` when something
    /// lies at or in front of it, or no bin it spans holds a return.
    pub(crate) fn seen_through(&self, sensor: [f64; 2], at: [f64; 2], half_width_m: f64, gap_m: f64) -> Option<f64> {
        let (dx, dy) = (at[0] - sensor[0], at[1] - sensor[1]);
        let range = dx.hypot(dy);
        if self.nearest_sq.len() != PROFILE_BINS || !range.is_finite() || range <= 1e-6 {
            return None;
        }
        let nearest_sq = Self::spanned_bins(dx, dy, range, half_width_m)
            .map(|b| self.nearest_sq[b])
            .filter(|d| d.is_finite())
            .fold(f64::INFINITY, f64::min);
        let nearest = nearest_sq.sqrt();
        (nearest.is_finite() && nearest > range + gap_m).then_some(nearest)
    }

    /// The nearest return of `bin` as a point (at the bin's centre bearing).
    fn return_at(&self, sensor: [f64; 2], bin: usize) -> [f64; 2] {
        let a = (bin as f64 + 0.5) * TAU / PROFILE_BINS as f64;
        let r = self.nearest_sq[bin].sqrt();
        [sensor[0] + r * a.cos(), sensor[1] + r * a.sin()]
    }

    /// The last return of the surface through `from`'s nearest return, walking the bins
    /// in `dir` (+1 or -1): the next bin with a return (across at most a few empty ones)
    /// joins it while its range steps by at most half a metre plus three times the arc
    /// between them (a surface turned up to about 70 degrees from the line of sight).
    /// `None` once it runs more than `max_m` from `start`: a long surface.
    fn surface_end(&self, sensor: [f64; 2], from: usize, dir: i64, start: [f64; 2], max_m: f64) -> Option<[f64; 2]> {
        const MAX_EMPTY: usize = 12;
        let bin_rad = TAU / PROFILE_BINS as f64;
        let (mut last, mut last_r, mut empty) = (from, self.nearest_sq[from].sqrt(), 0usize);
        let mut k = from as i64;
        for _ in 0..PROFILE_BINS / 2 {
            k = (k + dir).rem_euclid(PROFILE_BINS as i64);
            let d = self.nearest_sq[k as usize];
            if !d.is_finite() {
                empty += 1;
                if empty > MAX_EMPTY {
                    break;
                }
                continue;
            }
            let r = d.sqrt();
            if (r - last_r).abs() > 0.5 + 3.0 * last_r * bin_rad * (empty + 1) as f64 {
                break;
            }
            (last, last_r, empty) = (k as usize, r, 0);
            let p = self.return_at(sensor, last);
            if (p[0] - start[0]).hypot(p[1] - start[1]) > max_m {
                return None;
            }
        }
        Some(self.return_at(sensor, last))
    }

    /// Made from the scan's points in the grid's band (off the robot's body), about the
    /// LiDAR at `lidar`; a bin's returns up to `depth_m` behind its nearest are its
    /// surface. Two passes: the nearest range per bin, then the surfaces' sums (no branch
    /// on a surface seen so far, and independent of the points' order).
    pub(crate) fn update(&mut self, band: &BandPoints, lidar: [f64; 3], depth_m: f64) {
        self.nearest_sq.clear();
        self.nearest_sq.resize(PROFILE_BINS, f64::INFINITY);
        self.returns.clear();
        let points = band.points();
        for p in points.iter().step_by(stride(band.scan_len())) {
            let (dx, dy) = (f64::from(p[0]) - lidar[0], f64::from(p[1]) - lidar[1]);
            let range_sq = dx * dx + dy * dy;
            if range_sq < 0.0025 {
                continue;
            }
            let bin = Self::bin(dx, dy);
            self.nearest_sq[bin] = self.nearest_sq[bin].min(range_sq);
            self.returns.push(Return { range_sq, point: *p, bin: bin as u16 });
        }
        self.surfaces.clear();
        self.surfaces.extend(self.nearest_sq.iter().map(|&n| {
            // Most bins of a scan near structure are empty: no root for them.
            let (range, hi_sq) = if n.is_finite() {
                let range = n.sqrt();
                (range, (range + depth_m).powi(2))
            } else {
                (n, n)
            };
            Surface { range, hi_sq, top_z: f64::NEG_INFINITY, ..Surface::default() }
        }));
        for r in &self.returns {
            let s = &mut self.surfaces[usize::from(r.bin)];
            if r.range_sq <= s.hi_sq {
                s.sum_x += f64::from(r.point[0]);
                s.sum_y += f64::from(r.point[1]);
                s.top_z = s.top_z.max(f64::from(r.point[2]));
                s.points += 1;
            }
        }
    }

    /// Whether the cluster `o` stands in front of what lies beside it: every return
    /// within `side_window_deg` on either side of its bearings lies at least
    /// `background_margin_m` farther than the cluster (no return counts as clear). A
    /// worker off his wall passes; a wall's patch, a corner, or a body against another
    /// fails. Always true with the margin at 0 or before a scan.
    pub(crate) fn stands_out(&self, sensor: [f64; 2], o: &DynamicObject, resolution_m: f64, st: &StillConfig) -> bool {
        if st.background_margin_m <= 0.0 || self.nearest_sq.is_empty() {
            return true;
        }
        let (dx, dy) = (o.x - sensor[0], o.y - sensor[1]);
        let range = dx.hypot(dy);
        if !range.is_finite() || range < 1e-3 {
            return false;
        }
        let centre = dy.atan2(dx);
        let inner = ((o.half_width + 0.5 * resolution_m) / range).atan();
        let outer = inner + st.side_window_deg.to_radians();
        let step = TAU / PROFILE_BINS as f64;
        let behind = (range + st.background_margin_m).powi(2);
        let clear = |sign: f64| {
            let mut a = inner;
            while a <= outer {
                if self.nearest_sq[Self::bin_of_angle(centre + sign * a)] < behind {
                    return false;
                }
                a += step;
            }
            true
        };
        clear(1.0) && clear(-1.0)
    }

    /// The profile's segments narrow as a person (`still.max_extent_m`) with
    /// `still.min_points`, into `out` (cleared first): runs of bins with returns at most
    /// `segment_gap_deg` apart whose surfaces differ in range by at most
    /// `segment_depth_m`. Nothing before a scan, or when every bin joins the next.
    pub(crate) fn segments(&self, resolution_m: f64, st: &StillConfig, out: &mut Vec<Segment>) {
        out.clear();
        let entries: Vec<Entry> = self
            .surfaces
            .iter()
            .enumerate()
            .filter(|(_, s)| s.points > 0)
            .map(|(bin, s)| {
                let n = f64::from(s.points);
                Entry { bin, x: s.sum_x / n, y: s.sum_y / n, range: s.range, top_z: s.top_z, points: s.points }
            })
            .collect();
        let n = entries.len();
        if n < 2 {
            return;
        }
        let bin_deg = 360.0 / PROFILE_BINS as f64;
        let joins = |i: usize| {
            let (a, b) = (&entries[i], &entries[(i + 1) % n]);
            bins_apart(a.bin, b.bin) as f64 * bin_deg <= st.segment_gap_deg && (a.range - b.range).abs() <= st.segment_depth_m
        };
        let Some(first_break) = (0..n).find(|&i| !joins(i)) else {
            return;
        };
        // Segments start after a break: walk once round from the first one.
        let entry = |k: usize| &entries[k % n];
        let chord = |start: usize, len: usize| {
            let (first, last) = (entry(start), entry(start + len - 1));
            (last.x - first.x).hypot(last.y - first.y)
        };
        // Runs of joined returns, from the first break once round; a run wider than a
        // person is split where it bends most (a body at his wall joins the wall at his
        // edge), until its pieces are narrow or straight. Positions are `first_break + 1`
        // onward, taken modulo `n`.
        let mut pieces: Vec<(usize, usize)> = Vec::new();
        let mut stack: Vec<(usize, usize)> = Vec::new();
        let (mut run_start, mut walked) = (first_break + 1, 0);
        while walked < n {
            let mut run = 1;
            while run < n && joins((run_start + run - 1) % n) {
                run += 1;
            }
            // A run with too few returns beside it cannot tell what it stands in front of.
            if run + 6 <= n {
                stack.push((run_start, run));
            }
            while let Some((start, len)) = stack.pop() {
                if len < 3 || chord(start, len) <= st.max_extent_m {
                    pieces.push((start, len));
                    continue;
                }
                let (a, b) = (entry(start), entry(start + len - 1));
                let (k, bend) = (1..len - 1)
                    .map(|k| (k, line_distance([a.x, a.y], [b.x, b.y], [entry(start + k).x, entry(start + k).y])))
                    .fold((0, 0.0), |best, c| if c.1 > best.1 { c } else { best });
                if bend < st.line_margin_m {
                    continue;
                }
                // The bend belongs to both pieces; the one it does not continue sheds it.
                stack.push((start, k + 1));
                stack.push((start + k, len - k));
            }
            walked += run;
            run_start += run;
        }
        for (mut start, mut len) in pieces {
            // An end that continues the surface beside it (a wall sample the run took
            // in, at about the range of a body's edge) belongs to that surface.
            while len > 0 && continues(entry(start), entry(start + n - 1), entry(start + n - 2), st) {
                start += 1;
                len -= 1;
            }
            while len > 0 && continues(entry(start + len - 1), entry(start + len), entry(start + len + 1), st) {
                len -= 1;
            }
            if len == 0 {
                continue;
            }
            let at = |k: usize| entry(start + k);
            let (first, last) = (at(0), at(len - 1));
            let points: u32 = (0..len).map(|k| at(k).points).sum();
            let width = chord(start, len);
            if width <= st.max_extent_m && points >= st.min_points.max(1) {
                let (mut sx, mut sy, mut top, mut range) = (0.0, 0.0, f64::NEG_INFINITY, f64::INFINITY);
                for k in 0..len {
                    let e = at(k);
                    sx += e.x * f64::from(e.points);
                    sy += e.y * f64::from(e.points);
                    top = top.max(e.top_z);
                    range = range.min(e.range);
                }
                let total = f64::from(points);
                let beside = |e: &Entry, edge: &Entry| Beside {
                    x: e.x,
                    y: e.y,
                    range: e.range,
                    off_deg: bins_apart(e.bin, edge.bin) as f64 * bin_deg,
                };
                let before = [1, 2, 3].map(|k| beside(entry(start + n - k), first));
                let after = [0, 1, 2].map(|k| beside(at(len + k), last));
                out.push(Segment {
                    object: DynamicObject {
                        x: sx / total,
                        y: sy / total,
                        half_width: (0.5 * width).max(0.5 * resolution_m),
                        points,
                        cells: len as u32,
                        top_z: top,
                    },
                    before,
                    after,
                    range,
                });
            }
        }
    }
}

/// Whether `e` continues the surface of `p` and the `q` beyond it: its range goes on the
/// way theirs goes, within `side_window_deg` of both, on their line within
/// `line_margin_m`.
fn continues(e: &Entry, p: &Entry, q: &Entry, st: &StillConfig) -> bool {
    let bin_deg = 360.0 / PROFILE_BINS as f64;
    let near = bins_apart(e.bin, q.bin) as f64 * bin_deg <= st.side_window_deg;
    let same_way = (p.range >= q.range) == (e.range >= p.range);
    near && same_way && line_distance([p.x, p.y], [q.x, q.y], [e.x, e.y]) < st.line_margin_m
}

impl Segment {
    /// Whether the segment stands off what lies beside it (`still.line_margin_m`), toward
    /// the sensor at `sensor`. On each side: the nearest return beside it, and the line
    /// of the surface it is on when the next two returns go the same way (all farther,
    /// or all nearer: one surface going away or coming toward the sensor) and the three
    /// lie on one line. Returns more than `side_window_deg` from its edge are not beside
    /// it (the third may lie one `segment_gap_deg` step beyond). The segment must stand
    /// at least the margin in front of every such line and, with returns farther than it
    /// on both sides, of the line through those two. A wall's patch lies on its wall's
    /// line at any angle, a corner on both its walls' lines; a worker at his wall stands
    /// in front of it by his body's depth. A return nearer by more than
    /// `segment_depth_m` with no line is an occluder that may hide the rest of a wall:
    /// not clear. Nothing beside it is clear; with no line to test it needs open space
    /// on one side and the other side's return the margin farther.
    pub(crate) fn stands_clear(&self, sensor: [f64; 2], st: &StillConfig) -> bool {
        let window = st.side_window_deg;
        let c = [self.object.x, self.object.y];
        let side = |n: &[Beside; 3]| {
            let [p, q, r] = *n;
            if p.off_deg > window {
                return None;
            }
            let away = p.range >= self.range;
            let same_way = |a: &Beside, b: &Beside| (b.range >= a.range) == away;
            let line = q.off_deg <= window
                && r.off_deg <= window + st.segment_gap_deg
                && same_way(&p, &q)
                && same_way(&q, &r)
                && evenly_spaced(&p, &q, &r)
                && line_distance([p.x, p.y], [r.x, r.y], [q.x, q.y]) < st.line_margin_m;
            Some((p, line.then_some(r)))
        };
        let in_front_of = |p: &Beside, q: &Beside| in_front(sensor, [p.x, p.y], [q.x, q.y], c, self.range) >= st.line_margin_m;
        let sides = [side(&self.before), side(&self.after)];
        if sides.iter().all(Option::is_none) {
            return true;
        }
        let mut lines = 0;
        for (p, r) in sides.iter().flatten() {
            match r {
                Some(r) if !in_front_of(p, r) => return false,
                Some(_) => lines += 1,
                None if p.range < self.range - st.segment_depth_m => return false,
                None => {}
            }
        }
        match sides {
            [Some((p, _)), Some((q, _))] if p.range >= self.range && q.range >= self.range => in_front_of(&p, &q),
            _ if lines > 0 => true,
            [Some((p, None)), None] | [None, Some((p, None))] => p.range - self.range >= st.line_margin_m,
            _ => false,
        }
    }
}

/// Points a bin should see at least, on average, before the profile reads a subsample.
const POINTS_PER_BIN: usize = 24;

/// The step through a scan's points: every point of a sparse scan (the paper's 16 x 100
/// reads all 1,600), a prime stride through a dense one so that a bin still sees about
/// [`POINTS_PER_BIN`] of them (a prime walks every beam whether the scan is stored beam
/// by beam or column by column; 128 x 1024: every 7th).
fn stride(points: usize) -> usize {
    let wanted = points / (PROFILE_BINS * POINTS_PER_BIN);
    [13, 11, 7, 5, 3, 2].into_iter().find(|&p| p <= wanted).unwrap_or(1)
}

/// Bins between two bins, either way round.
fn bins_apart(a: usize, b: usize) -> usize {
    let d = (b + PROFILE_BINS - a) % PROFILE_BINS;
    d.min(PROFILE_BINS - d)
}

/// Whether three returns in bearing order are spaced as one surface samples them: the
/// second gap within a factor of three of the first (on a wall seen at an angle the gaps
/// grow steadily; a far return then two on a body near the sensor are not one surface).
fn evenly_spaced(p: &Beside, q: &Beside, r: &Beside) -> bool {
    let first = (q.x - p.x).hypot(q.y - p.y);
    let second = (r.x - q.x).hypot(r.y - q.y);
    second <= 3.0 * first && first <= 3.0 * second
}

/// Distance from `e` to the line through `p` and `q` (to `p` when they coincide), m.
fn line_distance(p: [f64; 2], q: [f64; 2], e: [f64; 2]) -> f64 {
    let d = [q[0] - p[0], q[1] - p[1]];
    let len = d[0].hypot(d[1]);
    if len < 1e-3 {
        return (e[0] - p[0]).hypot(e[1] - p[1]);
    }
    ((e[0] - p[0]) * d[1] - (e[1] - p[1]) * d[0]).abs() / len
}

/// How far `c` lies in front of the line through `p` and `q`, toward `sensor` (negative
/// behind it), metres. Two points too close to make a line compare ranges instead.
fn in_front(sensor: [f64; 2], p: [f64; 2], q: [f64; 2], c: [f64; 2], c_range: f64) -> f64 {
    let d = [q[0] - p[0], q[1] - p[1]];
    let len = d[0].hypot(d[1]);
    if len < 1e-3 {
        return (p[0] - sensor[0]).hypot(p[1] - sensor[1]) - c_range;
    }
    let normal = [-d[1] / len, d[0] / len];
    let along = |v: [f64; 2]| normal[0] * (v[0] - p[0]) + normal[1] * (v[1] - p[1]);
    let towards = along(sensor);
    if towards.abs() < 1e-9 {
        // The sensor on the line itself: nothing lies in front of it.
        return 0.0;
    }
    along(c) * towards.signum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A LiDAR at the origin 0.5 m up, 100 azimuth steps a turn (the paper's 3.6
    /// degrees), sampled at heights 0.3-1.5 m: the nearest hit of each ray among `walls`
    /// (segments) and `people` (circles of 0.22 m).
    fn scan(walls: &[([f64; 2], [f64; 2])], people: &[[f64; 2]]) -> Vec<[f32; 3]> {
        let mut points = Vec::new();
        for k in 0..100 {
            let a = f64::from(k) * TAU / 100.0 + 0.013;
            let d = [a.cos(), a.sin()];
            let mut best = f64::INFINITY;
            for (p, q) in walls {
                let e = [q[0] - p[0], q[1] - p[1]];
                let den = d[0] * e[1] - d[1] * e[0];
                if den.abs() < 1e-12 {
                    continue;
                }
                let t = (p[0] * e[1] - p[1] * e[0]) / den;
                let u = (p[0] * d[1] - p[1] * d[0]) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            for c in people {
                let b = d[0] * c[0] + d[1] * c[1];
                let disc = b * b - (c[0] * c[0] + c[1] * c[1] - 0.22 * 0.22);
                if disc >= 0.0 && b - disc.sqrt() > 0.0 {
                    best = best.min(b - disc.sqrt());
                }
            }
            if best.is_finite() {
                for z in [0.3, 0.6, 0.9, 1.2, 1.5] {
                    points.push([(best * d[0]) as f32, (best * d[1]) as f32, z as f32]);
                }
            }
        }
        points
    }

    /// The points of `scan` in the tests' height band.
    fn band_of(scan: &[[f32; 3]]) -> BandPoints {
        BandPoints::of(scan, (0.15, 2.2))
    }

    fn segments_of(points: &[[f32; 3]]) -> Vec<Segment> {
        let mut profile = RangeProfile::default();
        profile.update(&band_of(points), [0.0, 0.0, 0.5], StillConfig::default().segment_depth_m);
        let mut out = Vec::new();
        profile.segments(0.25, &StillConfig::default(), &mut out);
        out
    }

    /// The segments within `r` of `at`, and whether each stands clear.
    fn near(segments: &[Segment], at: [f64; 2], r: f64) -> Vec<bool> {
        let st = StillConfig::default();
        segments.iter().filter(|s| (s.object.x - at[0]).hypot(s.object.y - at[1]) <= r).map(|s| s.stands_clear([0.0, 0.0], &st)).collect()
    }

    /// Every segment whose centroid lies on the line `y = wall_y` (within 0.1 m).
    fn on_wall_y(segments: &[Segment], wall_y: f64) -> Vec<bool> {
        let st = StillConfig::default();
        segments.iter().filter(|s| (s.object.y - wall_y).abs() < 0.1).map(|s| s.stands_clear([0.0, 0.0], &st)).collect()
    }

    const NORTH: ([f64; 2], [f64; 2]) = ([-12.0, 1.45], [12.0, 1.45]);

    #[test]
    fn a_worker_three_cm_off_his_wall_stands_clear_of_it_seen_head_on_or_at_a_grazing_angle() {
        for worker in [[0.1, 1.2], [-1.5, 1.2], [-4.0, 1.2], [3.5, 1.2]] {
            let segments = segments_of(&scan(&[NORTH], &[worker]));
            let found = near(&segments, worker, 0.3);
            assert!(found.contains(&true), "worker at {worker:?}: {found:?}");
            // The wall's own samples (one a segment when seen at a grazing angle) never.
            assert!(!on_wall_y(&segments, 1.45).contains(&true), "worker at {worker:?}");
        }
        // The wall alone: nothing on it stands clear, at any angle.
        assert!(!on_wall_y(&segments_of(&scan(&[NORTH], &[])), 1.45).contains(&true));
    }

    #[test]
    fn two_workers_side_by_side_at_their_wall_both_stand_clear() {
        // One 3 cm off the wall, the other 0.65 m from him (the crossing scene), seen from
        // along the corridor on either side. Nearer, no return falls between them and
        // the one behind is hidden on that side: not told from a wall piece.
        for dx in [-1.4, -1.8, -2.2, -2.6, -3.0, -3.5, -4.0, -5.0, 1.0, 1.8, 2.6, 3.5] {
            let (a, b) = ([dx, 1.2], [dx, 0.55]);
            let segments = segments_of(&scan(&[NORTH], &[a, b]));
            assert!(near(&segments, a, 0.3).contains(&true), "{dx}");
            assert!(near(&segments, b, 0.3).contains(&true), "{dx}");
            assert!(!on_wall_y(&segments, 1.45).contains(&true), "{dx}");
        }
    }

    #[test]
    fn a_corner_and_a_wall_piece_beside_a_nearer_body_do_not_stand_clear() {
        let st = StillConfig::default();
        // An inside corner at (3, 3), and the outside corner of a building pointing at the
        // LiDAR (a free-standing pillar does stand clear: the height test is its guard).
        let corner = segments_of(&scan(&[([3.0, -4.0], [3.0, 3.0]), ([3.0, 3.0], [-4.0, 3.0])], &[]));
        assert!(!corner.iter().any(|s| s.stands_clear([0.0, 0.0], &st)));
        let outside = segments_of(&scan(&[([-2.0, -2.0], [-2.0, -9.0]), ([-2.0, -2.0], [-9.0, -2.0]), NORTH], &[]));
        assert!(!outside.iter().any(|s| (s.object.x + 2.0).hypot(s.object.y + 2.0) < 0.6 && s.stands_clear([0.0, 0.0], &st)));
        // The end of a corridor seen down its length, a worker before it: the pieces of
        // the end wall beside him are not people.
        let end = [([-5.0, -0.55], [-5.0, 1.45]), ([-5.0, 1.45], [5.0, 1.45]), ([-5.0, -0.55], [5.0, -0.55])];
        let segments = segments_of(&scan(&end, &[[-3.6, 0.9]]));
        assert!(near(&segments, [-3.6, 0.9], 0.3).contains(&true));
        assert!(!segments.iter().any(|s| (s.object.x + 5.0).abs() < 0.1 && s.stands_clear([0.0, 0.0], &st)));
    }

    #[test]
    fn a_body_behind_something_short_is_hidden_one_behind_a_wall_or_in_the_open_is_not() {
        let profile_of = |walls: &[([f64; 2], [f64; 2])], people: &[[f64; 2]]| {
            let mut profile = RangeProfile::default();
            profile.update(&band_of(&scan(walls, people)), [0.0, 0.0, 0.5], StillConfig::default().segment_depth_m);
            profile
        };
        let hides = |p: &RangeProfile, at: [f64; 2]| p.hides([0.0, 0.0], at, 0.25, 0.6, 3.0);
        // A machine 2 m long across the line of sight at 3 m, a wall 8 m out behind all.
        let back = ([-12.0, 8.0], [12.0, 8.0]);
        let machine = ([-1.0, 3.0], [1.0, 3.0]);
        let p = profile_of(&[machine, back], &[]);
        assert!(hides(&p, [0.0, 5.0]), "behind the machine");
        assert!(!hides(&p, [0.0, 3.0]), "at the machine's range: seen, not hidden");
        assert!(!hides(&p, [-4.0, 5.0]), "beside it the scan sees through to the wall");
        // A wall 12 m long in front: he walked on behind it, not hidden by something short.
        let long = ([-6.0, 3.0], [6.0, 3.0]);
        assert!(!hides(&profile_of(&[long, back], &[]), [0.0, 5.0]));
        // A worker in front hides the one behind him; nothing at all: not hidden.
        assert!(hides(&profile_of(&[back], &[[0.0, 2.0]]), [0.0, 5.0]));
        assert!(!hides(&profile_of(&[], &[]), [0.0, 5.0]));
        // Before any scan: never.
        assert!(!RangeProfile::default().hides([0.0, 0.0], [0.0, 5.0], 0.25, 0.6, 3.0));
    }

    #[test]
    fn a_dense_scan_is_read_in_a_prime_stride_and_a_sparse_one_whole() {
        assert_eq!(stride(1_600), 1);
        assert_eq!(stride(16 * 1024), 1);
        assert_eq!(stride(128 * 1024), 7);
        assert_eq!(stride(10_000_000), 13);
        // Every point of a 128 x 1024 scan stored beam by beam or column by column: each
        // beam and each column is read.
        let step = stride(128 * 1024);
        let read: Vec<usize> = (0..128 * 1024).step_by(step).collect();
        assert!((0..128).all(|b| read.iter().any(|k| k / 1024 == b) && read.iter().any(|k| k % 128 == b)));
    }

    #[test]
    fn segments_are_narrow_and_made_only_from_a_scan() {
        let mut profile = RangeProfile::default();
        let mut out = Vec::new();
        profile.segments(0.25, &StillConfig::default(), &mut out);
        assert!(out.is_empty(), "nothing before a scan");
        // A wall all round at 4 m: one ring, no segment.
        profile.update(&band_of(&scan(&[], &[])), [0.0, 0.0, 0.5], 0.25);
        profile.segments(0.25, &StillConfig::default(), &mut out);
        assert!(out.is_empty());
        let ring: Vec<[f32; 3]> = (0..100)
            .map(|k| {
                let a = f64::from(k) * TAU / 100.0;
                [(4.0 * a.cos()) as f32, (4.0 * a.sin()) as f32, 1.0]
            })
            .collect();
        profile.update(&band_of(&ring), [0.0, 0.0, 0.5], 0.25);
        profile.segments(0.25, &StillConfig::default(), &mut out);
        assert!(out.is_empty(), "a ring has no break");
        // NaN points are skipped; a wall seen head-on is one segment too wide to be a body.
        let mut wall = scan(&[([2.0, -3.0], [2.0, 3.0])], &[]);
        wall.push([f32::NAN, 1.0, 1.0]);
        profile.update(&band_of(&wall), [0.0, 0.0, 0.5], 0.25);
        profile.segments(0.25, &StillConfig::default(), &mut out);
        assert!(out.iter().all(|s| s.object.half_width <= 0.45 && s.object.top_z <= 1.5), "{out:?}");
        assert!(!out.iter().any(|s| s.object.x.abs() > 1.9 && s.object.y.abs() < 0.5));
    }

    #[test]
    fn the_profiles_bins_follow_the_exact_bearing_within_one_bin() {
        for k in 0..3600 {
            let a = f64::from(k) * std::f64::consts::TAU / 3600.0 + 1e-4;
            let exact = (a.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * PROFILE_BINS as f64) as i64;
            let got = RangeProfile::bin(2.5 * a.cos(), 2.5 * a.sin()) as i64;
            let off = (got - exact).rem_euclid(PROFILE_BINS as i64);
            assert!(off <= 1 || off == PROFILE_BINS as i64 - 1, "angle {a}: bin {got}, exact {exact}");
        }
    }

    #[test]
    fn a_cluster_stands_out_only_with_what_is_beside_it_farther_behind() {
        let st = StillConfig::default();
        let mut profile = RangeProfile::default();
        // A person at 3 m on bearing 0 with the wall 1 m behind him on either side.
        let mut points: Vec<[f32; 3]> = (-20..=20).map(|k| [4.0, 0.1 * k as f32, 1.0]).collect();
        points.extend((-2..=2).map(|k| [3.0, 0.05 * k as f32, 1.0]));
        profile.update(&band_of(&points), [0.0, 0.0, 0.5], 0.25);
        let person = DynamicObject { x: 3.0, y: 0.0, half_width: 0.15, points: 5, cells: 1, top_z: 1.0 };
        assert!(profile.stands_out([0.0, 0.0], &person, 0.3, &st));
        // A patch of the wall itself: its sides are the wall at its own range.
        let patch = DynamicObject { x: 4.0, ..person };
        assert!(!profile.stands_out([0.0, 0.0], &patch, 0.3, &st));
        // Something at his side as near as he is (another body, a corner): not clear.
        points.extend((0..3).map(|k| [3.0, 0.45 + 0.05 * k as f32, 1.0]));
        profile.update(&band_of(&points), [0.0, 0.0, 0.5], 0.25);
        assert!(!profile.stands_out([0.0, 0.0], &person, 0.3, &st));
        // Off, it always passes; NaN points are skipped.
        assert!(profile.stands_out([0.0, 0.0], &patch, 0.3, &StillConfig { background_margin_m: 0.0, ..st.clone() }));
        profile.update(&band_of(&[[f32::NAN, 0.0, 1.0], [3.0, 0.0, f32::NAN]]), [0.0, 0.0, 0.5], 0.25);
        assert!(profile.stands_out([0.0, 0.0], &patch, 0.3, &st));
    }
}
