//! Small geometry shared by the perception, the simulator and the site server: rigid
//! transforms as configuration files write them, and angle wrapping.

use std::f64::consts::{PI, TAU};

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

/// Absolute angular distance, in [0, pi].
pub fn azimuth_distance(a: f64, b: f64) -> f64 {
    wrap_pi(a - b).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_pose_is_the_same_in_2d_and_3d() {
        let p = PlanarPose { x_m: 2.0, y_m: -1.0, yaw_deg: 90.0 };
        let a = p.isometry2() * nalgebra::Point2::new(1.0, 0.0);
        let b = p.isometry3() * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12);
        assert!((a.x - 2.0).abs() < 1e-12 && a.y.abs() < 1e-12, "{a}");
    }
}
