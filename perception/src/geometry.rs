//! Small geometry shared by the perception, the simulator and the site server: rigid
//! transforms as configuration files write them, and angle wrapping.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry2, Isometry3, Translation3, UnitQuaternion, Vector2};
use serde::{Deserialize, Serialize};

/// A rigid transform in 3D given as translation and roll/pitch/yaw (radians, applied as
/// `R = Rz(yaw) * Ry(pitch) * Rx(roll)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Extrinsic {
    /// Translation, metres.
    pub translation_m: [f64; 3],
    /// Roll, pitch, yaw, radians.
    pub rpy_rad: [f64; 3],
}

impl Extrinsic {
    /// The transform as an isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation_m;
        let [roll, pitch, yaw] = self.rpy_rad;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw))
    }

    /// Every value is finite.
    pub fn is_finite(&self) -> bool {
        self.translation_m.iter().chain(&self.rpy_rad).all(|v| v.is_finite())
    }
}

/// A rigid transform in the plane: translation (m) and yaw (degrees, counter-clockwise).
/// The pose of a robot's map frame in the site frame, or of a map frame in a scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PlanarPose {
    /// Translation along x, metres.
    pub x_m: f64,
    /// Translation along y, metres.
    pub y_m: f64,
    /// Rotation about z, degrees, counter-clockwise.
    pub yaw_deg: f64,
}

impl PlanarPose {
    /// The transform in the plane.
    pub fn isometry2(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x_m, self.y_m), self.yaw_deg.to_radians())
    }

    /// The same transform in 3D (about the z axis).
    pub fn isometry3(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_deg.to_radians()),
        )
    }

    /// Every value is finite.
    pub fn is_finite(&self) -> bool {
        [self.x_m, self.y_m, self.yaw_deg].iter().all(|v| v.is_finite())
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// The half-angle a body of this half-width takes at this range, radians.
pub(crate) fn half_angle(half_width_m: f64, range_m: f64) -> f64 {
    (half_width_m.max(0.0) / range_m.max(1e-3)).min(1.0).asin()
}

/// Absolute angular distance, in [0, pi].
pub fn azimuth_distance(a: f64, b: f64) -> f64 {
    wrap_pi(a - b).abs()
}

/// A bearing's wedge widened by what a body's width subtends: whether a direction lies
/// within `half_rad + atan(width_m / range)` of `centre_rad`, asked with dot products and
/// one root per direction instead of an arctangent and a wrap (it runs for every cell).
#[derive(Debug, Clone, Copy)]
pub struct Wedge {
    cos: f64,
    sin: f64,
    /// cos and sin of `half_rad` (when below pi).
    cos_half: f64,
    sin_half: f64,
    /// The wedge holds every direction (`half_rad` >= pi), or every direction of a body
    /// whose `width_m / range` reaches `all_from_ratio`.
    all: bool,
    all_from_ratio: f64,
}

impl Wedge {
    pub fn new(centre_rad: f64, half_rad: f64) -> Self {
        let half = half_rad.max(0.0);
        // (`max` turns NaN into 0.)
        let all = half >= PI;
        // With half above pi/2, the widened wedge is the whole circle once
        // atan(width / range) >= pi - half.
        let all_from_ratio = if half > FRAC_PI_2 && !all { (PI - half).tan() } else { f64::INFINITY };
        Self { cos: centre_rad.cos(), sin: centre_rad.sin(), cos_half: half.cos(), sin_half: half.sin(), all, all_from_ratio }
    }

    /// Whether the direction `(x, y)` at horizontal `range` (its norm, > 0) lies within
    /// the wedge widened by `atan(width_m / range)`.
    pub fn admits(&self, x: f64, y: f64, range: f64, width_m: f64) -> bool {
        if self.all || width_m >= self.all_from_ratio * range {
            return true;
        }
        // angle <= half + b  <=>  cos(angle) >= cos(half + b), with
        // cos b = range / h and sin b = width / h, h = hypot(range, width).
        let h = (range * range + width_m * width_m).sqrt();
        (x * self.cos + y * self.sin) * h >= range * (self.cos_half * range - self.sin_half * width_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wedge_agrees_with_the_arctangent() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut disagree = 0;
        for _ in 0..200_000 {
            let (centre, half) = (next() * 4.0 * PI - 2.0 * PI, next() * 3.5);
            let (az, range, width) = (next() * 4.0 * PI - 2.0 * PI, 0.01 + next() * 30.0, next() * 2.0);
            let (x, y) = (range * az.cos(), range * az.sin());
            let want = azimuth_distance(centre, az) <= half + (width / range).atan();
            let got = Wedge::new(centre, half).admits(x, y, range, width);
            if want != got {
                // Only at the edge, where rounding decides.
                let edge = (azimuth_distance(centre, az) - half - (width / range).atan()).abs();
                assert!(edge < 1e-9, "centre {centre} half {half} az {az} range {range} width {width}: {want} vs {got}");
                disagree += 1;
            }
        }
        assert!(disagree < 5, "{disagree}");
        // The whole circle and nothing beside the centre.
        assert!(Wedge::new(0.0, 4.0).admits(-1.0, 0.0, 1.0, 0.0));
        assert!(!Wedge::new(0.0, 0.0).admits(0.0, 1.0, 1.0, 0.0));
        assert!(Wedge::new(0.0, 0.0).admits(1.0, 0.0, 1.0, 0.0));
    }

    #[test]
    fn planar_pose_is_the_same_in_2d_and_3d() {
        let p = PlanarPose { x_m: 2.0, y_m: -1.0, yaw_deg: 90.0 };
        let a = p.isometry2() * nalgebra::Point2::new(1.0, 0.0);
        let b = p.isometry3() * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12);
        assert!((a.x - 2.0).abs() < 1e-12 && a.y.abs() < 1e-12, "{a}");
    }
}
