//! Dynamic cells -> dynamic objects (DESIGN.md §1.2).
//!
//! 8-connected components of the frame's dynamic cells. An object's centroid is the mean
//! of its points (sub-cell accuracy), its half-width is half the larger extent of its
//! cells, and components larger than a person or with too few points are dropped. A
//! component that two tracks lie on is split between them (`split_by_tracks`).

use crate::config::ClusterConfig;
use crate::grid::DynamicCell;

/// One dynamic object in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicObject {
    /// Map-frame centroid of the object's points, metres.
    pub x: f64,
    /// Map-frame y of the centroid, metres.
    pub y: f64,
    /// Half the larger extent of the object's cells, metres.
    pub half_width: f64,
    /// Points in the object's cells.
    pub points: u32,
    /// Dynamic cells in the object.
    pub cells: u32,
    /// Map z of the object's highest point, metres.
    pub top_z: f64,
}

/// Objects rejected by the gates, for the frame's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClusterCounts {
    pub too_large: u32,
    pub too_few_points: u32,
}

/// Groups dynamic cells into objects; `resolution_m` is the grid's cell edge. Cells up
/// to `reach` cells apart (in x and in y) are joined: reach 1 is 8-connectivity; reach 2
/// also bridges one-cell gaps (a wall a sparse LiDAR hits in patches is one wall). A component on which two or more of `seeds` (the tracks'
/// predicted positions, map frame) lie is split between them, each cell going to the
/// nearest (`config.split_by_tracks`): two workers side by side are one component but
/// stay two objects; seeds closer than `split_min_separation_m` count as one.
pub fn cluster_within(
    cells: &[DynamicCell],
    resolution_m: f64,
    config: &ClusterConfig,
    reach: u32,
    seeds: &[[f64; 2]],
    objects: &mut Vec<DynamicObject>,
) -> ClusterCounts {
    let reach = i64::from(reach.max(1));
    objects.clear();
    let mut counts = ClusterCounts::default();
    let index = CellIndex::new(cells);
    let mut seen = vec![false; cells.len()];
    let mut stack = Vec::new();
    let mut members = Vec::new();
    let mut on = Vec::new();
    let mut part = Vec::new();
    for start in 0..cells.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        members.clear();
        while let Some(k) = stack.pop() {
            members.push(k);
            let c = cells[k];
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    if let Some(j) = index.find(i64::from(c.ix) + dx, i64::from(c.iy) + dy)
                        && !seen[j]
                    {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if config.split_by_tracks {
            seeds_on(cells, &members, resolution_m, config.split_min_separation_m, seeds, &mut on);
        } else {
            on.clear();
        }
        if on.len() < 2 {
            emit(cells, &members, resolution_m, config, &mut counts, objects);
            continue;
        }
        for s in 0..on.len() {
            part.clear();
            part.extend(members.iter().copied().filter(|&k| nearest_seed(cells[k], &on) == s));
            if !part.is_empty() {
                emit(cells, &part, resolution_m, config, &mut counts, objects);
            }
        }
    }
    counts
}

/// The cells by position: a table over their bounding box when it is small next to
/// their number (the usual case: cells near the robot), else sorted for a binary search.
enum CellIndex {
    /// `slots[(y - y0) * w + (x - x0)]` is the cell's index plus one (0: none).
    Table {
        x0: i64,
        y0: i64,
        w: i64,
        h: i64,
        slots: Vec<u32>,
    },
    Sorted(Vec<(u64, usize)>),
}

impl CellIndex {
    /// A table's area at most this many slots per cell, plus [`TABLE_SLACK`].
    const SLOTS_PER_CELL: i64 = 64;
    const TABLE_SLACK: i64 = 4096;

    fn new(cells: &[DynamicCell]) -> Self {
        if cells.is_empty() {
            return Self::Table { x0: 0, y0: 0, w: 0, h: 0, slots: Vec::new() };
        }
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for c in cells {
            let (x, y) = (i64::from(c.ix), i64::from(c.iy));
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
        let (w, h) = (hi[0] - lo[0] + 1, hi[1] - lo[1] + 1);
        if w.saturating_mul(h) <= Self::SLOTS_PER_CELL * cells.len() as i64 + Self::TABLE_SLACK {
            let mut slots = vec![0u32; (w * h) as usize];
            for (k, c) in cells.iter().enumerate() {
                slots[((i64::from(c.iy) - lo[1]) * w + i64::from(c.ix) - lo[0]) as usize] = k as u32 + 1;
            }
            return Self::Table { x0: lo[0], y0: lo[1], w, h, slots };
        }
        let mut sorted: Vec<(u64, usize)> = cells.iter().enumerate().map(|(k, c)| (Self::key(c.ix, c.iy), k)).collect();
        sorted.sort_unstable();
        Self::Sorted(sorted)
    }

    fn key(ix: u32, iy: u32) -> u64 {
        (u64::from(iy) << 32) | u64::from(ix)
    }

    /// The index of the cell at `(x, y)`, if there is one.
    fn find(&self, x: i64, y: i64) -> Option<usize> {
        match self {
            Self::Table { x0, y0, w, h, slots } => {
                let (dx, dy) = (x - x0, y - y0);
                if dx < 0 || dy < 0 || dx >= *w || dy >= *h {
                    return None;
                }
                slots[(dy * w + dx) as usize].checked_sub(1).map(|k| k as usize)
            }
            Self::Sorted(sorted) => {
                let (Ok(ix), Ok(iy)) = (u32::try_from(x), u32::try_from(y)) else { return None };
                sorted.binary_search_by_key(&Self::key(ix, iy), |e| e.0).ok().map(|at| sorted[at].1)
            }
        }
    }
}

/// The mean position of a cell's points.
fn centre(c: DynamicCell) -> [f64; 2] {
    let n = f64::from(c.points.max(1));
    [c.sum_x / n, c.sum_y / n]
}

fn nearest_seed(c: DynamicCell, seeds: &[[f64; 2]]) -> usize {
    let p = centre(c);
    let d2 = |s: &[f64; 2]| (s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2);
    (0..seeds.len()).min_by(|&a, &b| d2(&seeds[a]).total_cmp(&d2(&seeds[b]))).unwrap_or(0)
}

/// Into `on` (cleared first), the seeds that lie on the component `members`: within a
/// cell of one of its cells' points; of seeds closer together than `min_separation_m`,
/// the first only.
fn seeds_on(
    cells: &[DynamicCell],
    members: &[usize],
    resolution_m: f64,
    min_separation_m: f64,
    seeds: &[[f64; 2]],
    on: &mut Vec<[f64; 2]>,
) {
    on.clear();
    if members.len() < 2 {
        return;
    }
    let near = resolution_m * resolution_m;
    for s in seeds {
        let lies_on = members.iter().any(|&k| {
            let p = centre(cells[k]);
            (p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) <= near
        });
        let apart = on.iter().all(|o| (o[0] - s[0]).hypot(o[1] - s[1]) >= min_separation_m);
        if lies_on && apart {
            on.push(*s);
        }
    }
}

/// One object from the cells `members`, if it passes the size and point gates.
fn emit(
    cells: &[DynamicCell],
    members: &[usize],
    resolution_m: f64,
    config: &ClusterConfig,
    counts: &mut ClusterCounts,
    objects: &mut Vec<DynamicObject>,
) {
    let (mut sx, mut sy, mut n, mut top) = (0.0f64, 0.0f64, 0u32, f64::NEG_INFINITY);
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (u32::MAX, 0u32, u32::MAX, 0u32);
    for &k in members {
        let c = cells[k];
        sx += c.sum_x;
        sy += c.sum_y;
        n += c.points;
        top = top.max(c.z_max);
        x_lo = x_lo.min(c.ix);
        x_hi = x_hi.max(c.ix);
        y_lo = y_lo.min(c.iy);
        y_hi = y_hi.max(c.iy);
    }
    let extent = f64::from((x_hi - x_lo + 1).max(y_hi - y_lo + 1)) * resolution_m;
    if extent > config.max_extent_m {
        counts.too_large += 1;
        return;
    }
    if n < config.min_points.max(1) {
        counts.too_few_points += 1;
        return;
    }
    objects.push(DynamicObject {
        x: sx / f64::from(n),
        y: sy / f64::from(n),
        half_width: extent / 2.0,
        points: n,
        cells: members.len() as u32,
        top_z: top,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(ix: u32, iy: u32, x: f64, y: f64, points: u32) -> DynamicCell {
        DynamicCell { ix, iy, sum_x: x * f64::from(points), sum_y: y * f64::from(points), points, z_max: 1.5 }
    }

    #[test]
    fn cell_index_finds_every_cell_as_a_table_and_sorted() {
        // Near one another: a table; with one cell 10,000 cells away: sorted.
        let near: Vec<DynamicCell> = (0..40).map(|k| cell(100 + (k * 7) % 13, 50 + (k * 5) % 11, 0.0, 0.0, 1)).collect();
        let mut far = near.clone();
        far.push(cell(10_100, 10_050, 0.0, 0.0, 1));
        for (cells, table) in [(&near, true), (&far, false)] {
            let index = CellIndex::new(cells);
            assert_eq!(matches!(index, CellIndex::Table { .. }), table);
            for x in 95..120i64 {
                for y in 45..65i64 {
                    let want = cells.iter().position(|c| i64::from(c.ix) == x && i64::from(c.iy) == y);
                    let got = index.find(x, y);
                    // Duplicated positions are not made by the grid; any match is one of them.
                    assert_eq!(got.is_some(), want.is_some(), "({x}, {y})");
                    if let Some(k) = got {
                        assert_eq!((i64::from(cells[k].ix), i64::from(cells[k].iy)), (x, y));
                    }
                }
            }
            assert_eq!(index.find(-1, 50), None);
            assert_eq!(index.find(10_100, 10_050).is_some(), !table);
        }
        assert!(matches!(CellIndex::new(&[]), CellIndex::Table { .. }));
    }

    #[test]
    fn diagonal_cells_join_and_far_cells_split() {
        let cells = [cell(1, 1, 0.4, 0.4, 3), cell(2, 2, 0.7, 0.7, 1), cell(9, 9, 2.8, 2.8, 2)];
        let mut objects = Vec::new();
        let counts = cluster_within(&cells, 0.3, &ClusterConfig::default(), 1, &[], &mut objects);
        assert_eq!(counts, ClusterCounts::default());
        assert_eq!(objects.len(), 2);
        let a = objects.iter().find(|o| o.points == 4).expect("joined object");
        // Centroid from the points: (3*0.4 + 0.7)/4.
        assert!((a.x - 0.475).abs() < 1e-9);
        assert!((a.half_width - 0.3).abs() < 1e-9);
    }

    #[test]
    fn size_and_point_gates() {
        let wall: Vec<_> = (0..10).map(|i| cell(i, 0, f64::from(i) * 0.3, 0.1, 5)).collect();
        let mut cells = wall;
        cells.push(cell(20, 20, 6.0, 6.0, 1));
        let mut objects = Vec::new();
        let counts = cluster_within(&cells, 0.3, &ClusterConfig::default(), 1, &[], &mut objects);
        assert!(objects.is_empty());
        assert_eq!(counts, ClusterCounts { too_large: 1, too_few_points: 1 });
    }

    #[test]
    fn two_tracks_on_one_component_split_it_between_them() {
        // Two workers side by side, 0.6 m apart: their cells touch, one component.
        let cells = [cell(10, 10, 3.05, 3.05, 4), cell(11, 10, 3.3, 3.05, 2), cell(12, 10, 3.65, 3.05, 4)];
        let config = ClusterConfig::default();
        let mut objects = Vec::new();
        cluster_within(&cells, 0.3, &config, 1, &[], &mut objects);
        assert_eq!(objects.len(), 1, "no tracks: one object");
        cluster_within(&cells, 0.3, &config, 1, &[[3.0, 3.05], [3.7, 3.05]], &mut objects);
        assert_eq!(objects.len(), 2, "{objects:?}");
        let mut xs: Vec<f64> = objects.iter().map(|o| o.x).collect();
        xs.sort_by(f64::total_cmp);
        assert!(xs[0] < 3.2 && xs[1] > 3.5, "{xs:?}");
        // Two tracks of one worker (closer than split_min_separation_m) split nothing.
        cluster_within(&cells, 0.3, &config, 1, &[[3.3, 3.05], [3.45, 3.05]], &mut objects);
        assert_eq!(objects.len(), 1);
        // Off: one object whatever the tracks.
        let off = ClusterConfig { split_by_tracks: false, ..config };
        cluster_within(&cells, 0.3, &off, 1, &[[3.0, 3.05], [3.7, 3.05]], &mut objects);
        assert_eq!(objects.len(), 1);
    }

    #[test]
    fn a_track_off_the_component_does_not_split_it() {
        let cells = [cell(10, 10, 3.05, 3.05, 4), cell(11, 10, 3.3, 3.05, 2), cell(12, 10, 3.65, 3.05, 4)];
        let mut objects = Vec::new();
        cluster_within(&cells, 0.3, &ClusterConfig::default(), 1, &[[3.0, 3.05], [5.0, 5.0]], &mut objects);
        assert_eq!(objects.len(), 1);
    }
}
