//! Fisheye camera and cylindrical panorama (DESIGN.md §1.3, paper §III-A).
//!
//! A point in the map frame is moved into the camera frame with
//! `camera_from_map = (map_from_lidar * lidar_from_camera)^-1`. The camera looks up, so
//! its azimuth `theta = atan2(y_cam, x_cam)` is free of lens distortion and maps to a
//! panorama column `u`. A detector box `[u_min, u_max]` is an interval of azimuth; boxes
//! that cross the panorama's seam are given with `u_max > W` (or `u_min < 0`).
//! Matching of objects to boxes is an optimal assignment on azimuth distance, each pair
//! gated by the box's angular half-width plus a margin.

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use sitetrack_proto::Label;

use crate::assign::{self, CostMatrix};
use crate::config::{CameraConfig, PanoramaDirection};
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
}

/// The panorama's column <-> azimuth mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Panorama {
    /// Width of one full turn, pixels.
    pub width_px: f64,
    /// Camera-frame azimuth of column 0, radians.
    pub theta0_rad: f64,
    /// Whether columns grow clockwise or counter-clockwise.
    pub direction: PanoramaDirection,
}

impl Panorama {
    /// The mapping of `[pipeline.camera]`.
    pub fn from_config(c: &CameraConfig) -> Self {
        Self { width_px: c.panorama_width_px, theta0_rad: c.theta0_rad, direction: c.direction }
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
        Ok(AzimuthBox {
            center_rad: self.azimuth(0.5 * (b.u_min + b.u_max)),
            half_width_rad: 0.5 * width * TAU / self.width_px,
            label: b.label,
            score: b.score,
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
/// box's span more than `depth_margin_m` nearer to the camera. Returns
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
            .filter(|s| azimuth_distance(s.azimuth_rad, b.center_rad) <= gate)
            .map(|s| s.range_m)
            .fold(f64::INFINITY, f64::min);
        for (i, c) in candidates.iter().enumerate() {
            let d = azimuth_distance(c.azimuth_rad, b.center_rad);
            if d <= gate && c.range_m <= nearest + depth_margin_m {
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
        Panorama { width_px: 1920.0, theta0_rad: 0.3, direction }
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

    #[test]
    fn a_box_goes_to_the_front_most_body_along_it() {
        let b = AzimuthBox { center_rad: 1.0, half_width_rad: 0.05, label: Label::Person, score: 0.9 };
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
        let p = Panorama { width_px: 360.0, theta0_rad: 0.0, direction: PanoramaDirection::Clockwise };
        assert!((p.column((-10.0f64).to_radians()) - 10.0).abs() < 1e-9);
        assert!((p.column(PI / 2.0) - 270.0).abs() < 1e-9);
    }

    #[test]
    fn matching_works_across_the_panorama_seam() {
        let p = Panorama { width_px: 1920.0, theta0_rad: 0.0, direction: PanoramaDirection::Clockwise };
        // A box hanging over the right edge: columns 1900..1940 (i.e. 1900..1920 and 0..20).
        let seam_box = p.box_azimuth(&BoundingBox { u_min: 1900.0, u_max: 1940.0, label: Label::Person, score: 0.9 }).unwrap();
        // A box on the far side of the image.
        let far_box = p.box_azimuth(&BoundingBox { u_min: 940.0, u_max: 980.0, label: Label::Person, score: 0.9 }).unwrap();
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
        let b = |u_min, u_max| BoundingBox { u_min, u_max, label: Label::Person, score: 0.5 };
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
