//! Fisheye camera and cylindrical panorama (DESIGN.md §1.3, paper §III-A).
//!
//! A point in the map frame is moved into the camera frame with
//! `camera_from_map = (map_from_lidar * lidar_from_camera)^-1`. The camera looks up, so
//! its azimuth `theta = atan2(y_cam, x_cam)` is free of lens distortion and maps to a
//! panorama column `u`. A detector box `[u_min, u_max]` is an interval of azimuth; boxes
//! that cross the panorama's seam are given with `u_max > W` (or `u_min < 0`).
//! Matching of objects to boxes is an optimal assignment on azimuth distance, each pair
//! gated by the box's angular half-width plus a margin and, for boxes with rows, by the
//! range their bottom row gives (rows linear in elevation, DESIGN.md §4).

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use sitetrack_proto::Label;

use crate::assign::{self, CostMatrix};
use crate::config::{CameraConfig, CameraMatchConfig, PanoramaDirection};
use crate::geometry::{azimuth_distance, wrap_pi};

/// One detector box on the panorama, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox {
    /// Left edge, pixels (may be negative for a box over the seam).
    pub u_min: f64,
    /// Right edge, pixels (may exceed the panorama width for a box over the seam).
    pub u_max: f64,
    /// The detector's class.
    pub label: Label,
    /// The detector's score in [0, 1].
    pub score: f32,
    /// Top and bottom rows, pixels (row 0 at the top), when the detector gives them.
    #[serde(default)]
    pub rows: Option<[f64; 2]>,
}

/// Why a box was skipped.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BoxError {
    /// A column or the score is NaN or infinite.
    #[error("box has a non-finite column or score")]
    NonFinite,
    /// The left edge is right of the right edge.
    #[error("box has u_min {u_min} > u_max {u_max}")]
    Inverted {
        /// Left edge, pixels.
        u_min: f64,
        /// Right edge, pixels.
        u_max: f64,
    },
    /// The box spans a full turn or more.
    #[error("box is {width_px} px wide, wider than the panorama")]
    TooWide {
        /// Its width, pixels.
        width_px: f64,
    },
    /// Its rows are not finite or its top is below its bottom.
    #[error("box rows {top} .. {bottom} are not a finite, ordered interval")]
    Rows {
        /// Top row, pixels.
        top: f64,
        /// Bottom row, pixels.
        bottom: f64,
    },
}

/// A box as an interval of camera-frame azimuth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AzimuthBox {
    /// Azimuth of the box centre, radians in (-pi, pi].
    pub center_rad: f64,
    /// Angular half-width, radians.
    pub half_width_rad: f64,
    /// The detector's class.
    pub label: Label,
    /// The detector's score in [0, 1].
    pub score: f32,
    /// Elevations of the box's top and bottom, radians, when it has rows; whether its
    /// bottom is the panorama's last row (cut by the image's edge).
    pub elevations: Option<([f64; 2], bool)>,
    /// Horizontal range from the camera the box's body may be at, metres (the range gate).
    pub range: Option<RangeGate>,
}

/// Horizontal ranges from the camera a box's body may be at, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeGate {
    /// Nearest, metres.
    pub near_m: f64,
    /// Farthest, metres.
    pub far_m: f64,
}

impl RangeGate {
    /// Whether a body at this range fits.
    pub fn admits(&self, range_m: f64) -> bool {
        range_m >= self.near_m && range_m <= self.far_m
    }
}

impl AzimuthBox {
    /// A box on azimuth alone (no rows).
    pub fn new(center_rad: f64, half_width_rad: f64, label: Label, score: f32) -> Self {
        Self { center_rad, half_width_rad, label, score, elevations: None, range: None }
    }

    /// The range gate of a box with rows, for a camera `camera_height_m` above the floor:
    /// the bottom row's elevation gives the feet's range; a box as tall as a standing
    /// person there (within `full_height_fraction` either way) is gated both ways; a
    /// shorter one (bent over) or a taller one (legs hidden, so the feet are nearer) or one
    /// cut by the image's edge only farther out. `None` without rows or when the bottom is
    /// not below the horizon.
    pub fn range_gate(&self, camera_height_m: f64, f: &CameraMatchConfig) -> Option<RangeGate> {
        let ([top, bottom], cut) = self.elevations?;
        if bottom >= -0.02 || camera_height_m.is_nan() || camera_height_m <= 0.0 {
            return None;
        }
        let feet_m = camera_height_m / (-bottom).tan();
        let standing = ((f.person_height_m - camera_height_m) / feet_m).atan() - bottom;
        // Taller than a standing person there: the feet are hidden lower down (nearer).
        let ratio = (top - bottom) / standing;
        let whole = !cut && ratio >= f.full_height_fraction && ratio * f.full_height_fraction <= 1.0;
        let far_m = feet_m * (1.0 + f.range_tolerance) + f.range_margin_m;
        let near_m = if whole { (feet_m * (1.0 - f.range_tolerance) - f.range_margin_m).max(0.0) } else { 0.0 };
        Some(RangeGate { near_m, far_m })
    }
}

/// The panorama's column <-> azimuth and row <-> elevation mappings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Panorama {
    /// Width of one full turn, pixels.
    pub width_px: f64,
    /// Camera-frame azimuth of column 0, radians.
    pub theta0_rad: f64,
    /// Whether columns grow clockwise or counter-clockwise.
    pub direction: PanoramaDirection,
    /// Height, pixels.
    pub height_px: f64,
    /// Elevation of the last row, radians.
    pub elevation_min_rad: f64,
    /// Elevation of row 0, radians.
    pub elevation_max_rad: f64,
}

impl Panorama {
    /// The mapping of `[pipeline.camera]`.
    pub fn from_config(c: &CameraConfig) -> Self {
        Self {
            width_px: c.panorama_width_px,
            theta0_rad: c.theta0_rad,
            direction: c.direction,
            height_px: c.panorama_height_px,
            elevation_min_rad: c.elevation_min_rad,
            elevation_max_rad: c.elevation_max_rad,
        }
    }

    /// Elevation of a row (row 0 at `elevation_max_rad`, the last at `elevation_min_rad`).
    pub fn elevation(&self, v: f64) -> f64 {
        self.elevation_max_rad - v * (self.elevation_max_rad - self.elevation_min_rad) / (self.height_px - 1.0).max(1.0)
    }

    /// Row of an elevation (not clamped to the image).
    pub fn row(&self, elevation_rad: f64) -> f64 {
        (self.elevation_max_rad - elevation_rad) * (self.height_px - 1.0).max(1.0) / (self.elevation_max_rad - self.elevation_min_rad)
    }

    /// Column in `[0, W)` of a camera-frame azimuth.
    pub fn column(&self, theta_rad: f64) -> f64 {
        let turn = match self.direction {
            PanoramaDirection::Clockwise => (self.theta0_rad - theta_rad).rem_euclid(TAU),
            PanoramaDirection::CounterClockwise => (theta_rad - self.theta0_rad).rem_euclid(TAU),
        };
        let u = self.width_px * turn / TAU;
        if u >= self.width_px { 0.0 } else { u }
    }

    /// Camera-frame azimuth (-pi, pi] of a column (any real column; wraps).
    pub fn azimuth(&self, u: f64) -> f64 {
        let turn = TAU * u / self.width_px;
        match self.direction {
            PanoramaDirection::Clockwise => wrap_pi(self.theta0_rad - turn),
            PanoramaDirection::CounterClockwise => wrap_pi(self.theta0_rad + turn),
        }
    }

    /// Validates a box and turns it into an azimuth interval.
    pub fn box_azimuth(&self, b: &BoundingBox) -> Result<AzimuthBox, BoxError> {
        if !(b.u_min.is_finite() && b.u_max.is_finite() && b.score.is_finite()) {
            return Err(BoxError::NonFinite);
        }
        if b.u_min > b.u_max {
            return Err(BoxError::Inverted { u_min: b.u_min, u_max: b.u_max });
        }
        let width = b.u_max - b.u_min;
        if width >= self.width_px {
            return Err(BoxError::TooWide { width_px: width });
        }
        let elevations = match b.rows {
            None => None,
            Some([top, bottom]) if top.is_finite() && bottom.is_finite() && top <= bottom => {
                Some(([self.elevation(top), self.elevation(bottom)], bottom >= self.height_px - 1.5))
            }
            Some([top, bottom]) => return Err(BoxError::Rows { top, bottom }),
        };
        Ok(AzimuthBox {
            center_rad: self.azimuth(0.5 * (b.u_min + b.u_max)),
            half_width_rad: 0.5 * width * TAU / self.width_px,
            label: b.label,
            score: b.score,
            elevations,
            range: None,
        })
    }
}

/// Camera-frame azimuth and horizontal range of a map-frame point.
pub fn camera_azimuth(camera_from_map: &Isometry3<f64>, x: f64, y: f64, z: f64) -> (f64, f64) {
    let p = camera_from_map * Point3::new(x, y, z);
    (p.y.atan2(p.x), p.x.hypot(p.y))
}

/// A body as the camera sees it: azimuth (rad) and horizontal range (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Camera-frame azimuth, radians.
    pub azimuth_rad: f64,
    /// Horizontal range from the camera, metres.
    pub range_m: f64,
}

/// [`match_azimuths`] with occlusion: a box shows the front-most body along it, so a
/// candidate may take a box only if no other candidate nor occluder lies within the
/// box's span more than `depth_margin_m` nearer to the camera. A box with a range gate
/// takes only bodies within it, and bodies outside it hide nothing. Returns
/// `(candidate index, box index)`.
pub fn match_front_most(
    candidates: &[Sighting],
    occluders: &[Sighting],
    boxes: &[AzimuthBox],
    margin_rad: f64,
    depth_margin_m: f64,
) -> Vec<(usize, usize)> {
    let mut m = CostMatrix::new(candidates.len(), boxes.len());
    for (j, b) in boxes.iter().enumerate() {
        let gate = b.half_width_rad + margin_rad;
        let nearest = candidates
            .iter()
            .chain(occluders)
            // A body the range gate rules out is not what the box shows.
            .filter(|s| azimuth_distance(s.azimuth_rad, b.center_rad) <= gate && b.range.is_none_or(|g| g.admits(s.range_m)))
            .map(|s| s.range_m)
            .fold(f64::INFINITY, f64::min);
        for (i, c) in candidates.iter().enumerate() {
            let d = azimuth_distance(c.azimuth_rad, b.center_rad);
            if d <= gate && c.range_m <= nearest + depth_margin_m && b.range.is_none_or(|g| g.admits(c.range_m)) {
                m.set(i, j, d);
            }
        }
    }
    assign::solve_assignment(&m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    use proptest::prelude::*;

    /// Optimal gated matching of azimuths to boxes; returns `(azimuth index, box index)`.
    fn match_azimuths(azimuths: &[f64], boxes: &[AzimuthBox], margin_rad: f64) -> Vec<(usize, usize)> {
        let mut m = CostMatrix::new(azimuths.len(), boxes.len());
        for (i, &a) in azimuths.iter().enumerate() {
            for (j, b) in boxes.iter().enumerate() {
                let d = azimuth_distance(a, b.center_rad);
                if d <= b.half_width_rad + margin_rad {
                    m.set(i, j, d);
                }
            }
        }
        assign::solve_assignment(&m)
    }

    fn pano(direction: PanoramaDirection) -> Panorama {
        Panorama { width_px: 1920.0, theta0_rad: 0.3, direction, height_px: 640.0, elevation_min_rad: -0.6, elevation_max_rad: 1.0 }
    }

    proptest! {
        #[test]
        fn column_and_azimuth_are_inverse(theta in -10.0f64..10.0, cw in any::<bool>()) {
            let p = pano(if cw { PanoramaDirection::Clockwise } else { PanoramaDirection::CounterClockwise });
            let u = p.column(theta);
            prop_assert!((0.0..1920.0).contains(&u));
            prop_assert!(azimuth_distance(p.azimuth(u), theta) < 1e-9);
        }

        #[test]
        fn azimuth_distance_is_wrapped(a in -20.0f64..20.0, b in -20.0f64..20.0) {
            let d = azimuth_distance(a, b);
            prop_assert!((0.0..=PI + 1e-12).contains(&d));
            prop_assert!((d - azimuth_distance(a + TAU, b)).abs() < 1e-9);
            prop_assert!((d - azimuth_distance(b, a)).abs() < 1e-9);
        }
    }

    /// A box of a body from `z0` to `z1` at horizontal range `r`, camera `h` above the floor.
    fn box_of_body(p: &Panorama, r: f64, h: f64, z0: f64, z1: f64) -> AzimuthBox {
        let rows = [p.row(((z1 - h) / r).atan()), p.row(((z0 - h) / r).atan())];
        p.box_azimuth(&BoundingBox { u_min: 100.0, u_max: 110.0, label: Label::Person, score: 0.9, rows: Some(rows) }).expect("valid")
    }

    #[test]
    fn rows_give_a_range_gate_two_sided_for_a_whole_person_one_sided_for_a_short_box() {
        let p = pano(PanoramaDirection::Clockwise);
        for v in [0.0, 100.0, 639.0] {
            assert!((p.row(p.elevation(v)) - v).abs() < 1e-9);
        }
        assert!((p.elevation(0.0) - 1.0).abs() < 1e-12 && (p.elevation(639.0) + 0.6).abs() < 1e-12);
        let f = CameraMatchConfig::default();
        let h = 0.57;
        let whole = box_of_body(&p, 4.0, h, 0.0, 1.75).range_gate(h, &f).expect("a gate");
        assert!(whole.admits(4.0) && !whole.admits(1.5) && !whole.admits(8.0), "{whole:?}");
        // Bent over (1.1 m): the feet still give the range; nearer is allowed, farther not.
        let bent = box_of_body(&p, 4.0, h, 0.0, 1.1).range_gate(h, &f).expect("a gate");
        assert!(bent.admits(4.0) && bent.admits(1.5) && !bent.admits(8.0), "{bent:?}");
        // Legs hidden: the bottom row is the top of what hides them, so the body is nearer.
        let hidden = box_of_body(&p, 4.0, h, 0.4, 1.75).range_gate(h, &f).expect("a gate");
        assert!(hidden.admits(4.0) && hidden.admits(1.0), "{hidden:?}");
        // Bottom above the horizon (a poster high on a wall, clutter): no range.
        assert!(box_of_body(&p, 4.0, h, 0.8, 1.75).range_gate(h, &f).is_none());
        // Cut by the image's edge: one-sided.
        let cut = box_of_body(&p, 0.6, h, 0.0, 1.75);
        assert!(cut.elevations.is_some_and(|(_, cut)| cut));
        // Bad rows are refused.
        let bad = BoundingBox { u_min: 1.0, u_max: 2.0, label: Label::Person, score: 0.5, rows: Some([300.0, 200.0]) };
        assert!(matches!(p.box_azimuth(&bad), Err(BoxError::Rows { .. })));
        let nan = BoundingBox { rows: Some([f64::NAN, 200.0]), ..bad };
        assert!(matches!(p.box_azimuth(&nan), Err(BoxError::Rows { .. })));
    }

    #[test]
    fn a_body_the_range_gate_rules_out_neither_takes_the_box_nor_hides_the_body_behind() {
        let mut b = AzimuthBox::new(1.0, 0.05, Label::Person, 0.9);
        b.range = Some(RangeGate { near_m: 4.5, far_m: 8.0 });
        let near = Sighting { azimuth_rad: 1.0, range_m: 2.0 };
        let far = Sighting { azimuth_rad: 1.01, range_m: 6.0 };
        assert_eq!(match_front_most(&[near, far], &[], &[b], 0.0, 0.5), vec![(1, 0)]);
        assert_eq!(match_front_most(&[far], &[near], &[b], 0.0, 0.5), vec![(0, 0)], "a held track in front hides nothing");
        assert!(match_front_most(&[near], &[], &[b], 0.0, 0.5).is_empty());
    }

    #[test]
    fn a_box_goes_to_the_front_most_body_along_it() {
        let b = AzimuthBox::new(1.0, 0.05, Label::Person, 0.9);
        let near = Sighting { azimuth_rad: 1.02, range_m: 3.0 };
        let far = Sighting { azimuth_rad: 1.0, range_m: 6.0 };
        // Both candidates: the near one wins although the far one is better centred.
        assert_eq!(match_front_most(&[far, near], &[], &[b], 0.0, 0.5), vec![(1, 0)]);
        // The near body is only an occluder (a held track): the far object gets nothing.
        assert!(match_front_most(&[far], &[near], &[b], 0.0, 0.5).is_empty());
        // Within the depth margin it is the same body.
        assert_eq!(match_front_most(&[far], &[Sighting { range_m: 5.7, ..near }], &[b], 0.0, 0.5), vec![(0, 0)]);
        // Bodies outside the box's span hide nothing.
        assert_eq!(match_front_most(&[far], &[Sighting { azimuth_rad: 2.0, ..near }], &[b], 0.0, 0.5), vec![(0, 0)]);
    }

    #[test]
    fn clockwise_columns_grow_as_azimuth_falls() {
        let p = Panorama {
            width_px: 360.0,
            theta0_rad: 0.0,
            direction: PanoramaDirection::Clockwise,
            height_px: 640.0,
            elevation_min_rad: -0.6,
            elevation_max_rad: 1.0,
        };
        assert!((p.column((-10.0f64).to_radians()) - 10.0).abs() < 1e-9);
        assert!((p.column(PI / 2.0) - 270.0).abs() < 1e-9);
    }

    #[test]
    fn matching_works_across_the_panorama_seam() {
        let p = Panorama {
            width_px: 1920.0,
            theta0_rad: 0.0,
            direction: PanoramaDirection::Clockwise,
            height_px: 640.0,
            elevation_min_rad: -0.6,
            elevation_max_rad: 1.0,
        };
        // A box hanging over the right edge: columns 1900..1940 (i.e. 1900..1920 and 0..20).
        let seam_box = p.box_azimuth(&BoundingBox { u_min: 1900.0, u_max: 1940.0, label: Label::Person, score: 0.9, rows: None }).unwrap();
        // A box on the far side of the image.
        let far_box = p.box_azimuth(&BoundingBox { u_min: 940.0, u_max: 980.0, label: Label::Person, score: 0.9, rows: None }).unwrap();
        // An object just left of the seam (column 5) and one just right of it (column 1915).
        let objects = [p.azimuth(5.0), p.azimuth(1915.0), p.azimuth(960.0)];
        let pairs = match_azimuths(&objects[..1], &[far_box, seam_box], 0.0);
        assert_eq!(pairs, vec![(0, 1)]);
        let pairs = match_azimuths(&objects, &[seam_box, far_box], 0.01);
        // Two objects compete for the seam box: the closer one (column 1915 is 5 px from its
        // centre at 1920, column 5 is 5 px too) — either is optimal, but only one gets it.
        assert_eq!(pairs.iter().filter(|&&(_, b)| b == 0).count(), 1);
        assert!(pairs.contains(&(2, 1)));
        // An object at column 100 is outside the seam box's gate.
        assert!(match_azimuths(&[p.azimuth(100.0)], &[seam_box], 0.01).is_empty());
    }

    #[test]
    fn bad_boxes_are_rejected() {
        let p = pano(PanoramaDirection::Clockwise);
        let b = |u_min, u_max| BoundingBox { u_min, u_max, label: Label::Person, score: 0.5, rows: None };
        assert!(matches!(p.box_azimuth(&b(50.0, 10.0)), Err(BoxError::Inverted { .. })));
        assert!(matches!(p.box_azimuth(&b(f64::NAN, 10.0)), Err(BoxError::NonFinite)));
        assert!(matches!(p.box_azimuth(&b(0.0, 5000.0)), Err(BoxError::TooWide { .. })));
    }

    #[test]
    fn camera_azimuth_uses_the_full_transform() {
        // Camera 1 m above a robot at (2, 0) facing +y (yaw 90°): a point at (2, 3) is
        // straight ahead of the robot, i.e. along the camera's +x axis.
        let map_from_camera = Isometry3::new(nalgebra::Vector3::new(2.0, 0.0, 1.0), nalgebra::Vector3::new(0.0, 0.0, PI / 2.0));
        let (theta, range) = camera_azimuth(&map_from_camera.inverse(), 2.0, 3.0, 0.0);
        assert!(theta.abs() < 1e-9);
        assert!((range - 3.0).abs() < 1e-9);
        let (theta, _) = camera_azimuth(&map_from_camera.inverse(), 0.0, 0.0, 0.0);
        assert!((theta - PI / 2.0).abs() < 1e-9, "{theta}");
    }
}
