//! Dynamic cells -> dynamic objects (DESIGN.md §1.2).
//!
//! 8-connected components of the frame's dynamic cells. An object's centroid is the mean
//! of its points (sub-cell accuracy), its half-width is half the larger extent of its
//! cells, and components larger than a person or with too few points are dropped.

use std::collections::HashMap;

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

/// Groups dynamic cells into objects; `resolution_m` is the grid's cell edge.
pub fn cluster(cells: &[DynamicCell], resolution_m: f64, config: &ClusterConfig, objects: &mut Vec<DynamicObject>) -> ClusterCounts {
    cluster_within(cells, resolution_m, config, 1, objects)
}

/// As [`cluster`], with cells up to `reach` cells apart (in x and in y) joined: reach 1
/// is 8-connectivity; reach 2 also bridges one-cell gaps (a wall a sparse LiDAR hits in
/// patches is one wall).
pub fn cluster_within(
    cells: &[DynamicCell],
    resolution_m: f64,
    config: &ClusterConfig,
    reach: u32,
    objects: &mut Vec<DynamicObject>,
) -> ClusterCounts {
    let reach = i64::from(reach.max(1));
    objects.clear();
    let mut counts = ClusterCounts::default();
    let index: HashMap<(u32, u32), usize> = cells.iter().enumerate().map(|(k, c)| ((c.ix, c.iy), k)).collect();
    let mut seen = vec![false; cells.len()];
    let mut stack = Vec::new();
    for start in 0..cells.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut sx, mut sy, mut n, mut ncells, mut top) = (0.0f64, 0.0f64, 0u32, 0u32, f64::NEG_INFINITY);
        let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (u32::MAX, 0u32, u32::MAX, 0u32);
        while let Some(k) = stack.pop() {
            let c = cells[k];
            sx += c.sum_x;
            sy += c.sum_y;
            n += c.points;
            ncells += 1;
            top = top.max(c.z_max);
            x_lo = x_lo.min(c.ix);
            x_hi = x_hi.max(c.ix);
            y_lo = y_lo.min(c.iy);
            y_hi = y_hi.max(c.iy);
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (qx, qy) = (i64::from(c.ix) + dx, i64::from(c.iy) + dy);
                    if qx < 0 || qy < 0 {
                        continue;
                    }
                    if let Some(&j) = index.get(&(qx as u32, qy as u32))
                        && !seen[j]
                    {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        let extent = f64::from((x_hi - x_lo + 1).max(y_hi - y_lo + 1)) * resolution_m;
        if extent > config.max_extent_m {
            counts.too_large += 1;
            continue;
        }
        if n < config.min_points.max(1) {
            counts.too_few_points += 1;
            continue;
        }
        objects.push(DynamicObject {
            x: sx / f64::from(n),
            y: sy / f64::from(n),
            half_width: extent / 2.0,
            points: n,
            cells: ncells,
            top_z: top,
        });
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(ix: u32, iy: u32, x: f64, y: f64, points: u32) -> DynamicCell {
        DynamicCell { ix, iy, sum_x: x * f64::from(points), sum_y: y * f64::from(points), points, z_max: 1.5 }
    }

    #[test]
    fn diagonal_cells_join_and_far_cells_split() {
        let cells = [cell(1, 1, 0.4, 0.4, 3), cell(2, 2, 0.7, 0.7, 1), cell(9, 9, 2.8, 2.8, 2)];
        let mut objects = Vec::new();
        let counts = cluster(&cells, 0.3, &ClusterConfig::default(), &mut objects);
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
        let counts = cluster(&cells, 0.3, &ClusterConfig::default(), &mut objects);
        assert!(objects.is_empty());
        assert_eq!(counts, ClusterCounts { too_large: 1, too_few_points: 1 });
    }
}
