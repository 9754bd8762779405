//! Constant-velocity Kalman filter of the paper's eqs. (2)–(5).
//!
//! State `x = [x, y, vx, vy]` (map frame, m and m/s), measurement `z = [x, y]`.
//! `F` has `dt` from the stamps; `Q` is the discrete white-noise acceleration model.
//! Covariance updates use the Joseph form and are re-symmetrised, so `P` stays
//! symmetric positive definite under any sequence of steps.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

/// The innovation covariance could not be inverted (a degenerate measurement noise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("innovation covariance is singular")]
pub struct SingularInnovation;

/// One constant-velocity filter.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstantVelocityKf {
    pub x: Vector4<f64>,
    pub p: Matrix4<f64>,
}

/// `F` of eq. (4).
pub fn transition(dt: f64) -> Matrix4<f64> {
    let mut f = Matrix4::identity();
    f[(0, 2)] = dt;
    f[(1, 3)] = dt;
    f
}

/// `H` of eq. (5).
pub fn observation() -> Matrix2x4<f64> {
    Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
}

/// Discrete white-noise acceleration `Q` for one step of `dt` seconds.
pub fn process_noise(dt: f64, sigma_accel: f64) -> Matrix4<f64> {
    let q = sigma_accel * sigma_accel;
    let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
    let mut m = Matrix4::zeros();
    for axis in 0..2 {
        let (p, v) = (axis, axis + 2);
        m[(p, p)] = q * dt4 / 4.0;
        m[(p, v)] = q * dt3 / 2.0;
        m[(v, p)] = q * dt3 / 2.0;
        m[(v, v)] = q * dt2;
    }
    m
}

impl ConstantVelocityKf {
    /// A filter at `position` with the given velocity and diagonal standard deviations.
    pub fn new(position: [f64; 2], velocity: [f64; 2], sigma_position: f64, sigma_velocity: f64) -> Self {
        let (sp, sv) = (sigma_position * sigma_position, sigma_velocity * sigma_velocity);
        Self {
            x: Vector4::new(position[0], position[1], velocity[0], velocity[1]),
            p: Matrix4::from_diagonal(&Vector4::new(sp, sp, sv, sv)),
        }
    }

    pub fn position(&self) -> [f64; 2] {
        [self.x[0], self.x[1]]
    }

    pub fn velocity(&self) -> [f64; 2] {
        [self.x[2], self.x[3]]
    }

    /// Where the filter would be after `dt` seconds, without changing it.
    pub fn predicted_position(&self, dt: f64) -> [f64; 2] {
        [self.x[0] + self.x[2] * dt, self.x[1] + self.x[3] * dt]
    }

    /// The 2x2 position block of `P`, row-major.
    pub fn position_covariance(&self) -> [f64; 4] {
        [self.p[(0, 0)], self.p[(0, 1)], self.p[(1, 0)], self.p[(1, 1)]]
    }

    /// Prediction step: `x = F x`, `P = F P F^T + Q`.
    pub fn predict(&mut self, dt: f64, sigma_accel: f64) {
        let f = transition(dt);
        self.x = f * self.x;
        self.p = symmetrise(f * self.p * f.transpose() + process_noise(dt, sigma_accel));
    }

    /// Squared Mahalanobis distance of a position measurement from the position
    /// predicted `dt` ahead (innovation covariance `H P' H^T + r`); `None` when singular.
    pub fn mahalanobis2(&self, dt: f64, sigma_accel: f64, z: [f64; 2], r: Matrix2<f64>) -> Option<f64> {
        let f = transition(dt);
        let p = f * self.p * f.transpose() + process_noise(dt, sigma_accel);
        let h = observation();
        let innovation = Vector2::new(z[0], z[1]) - h * (f * self.x);
        let s_inv = (h * p * h.transpose() + r).try_inverse()?;
        Some((innovation.transpose() * s_inv * innovation)[(0, 0)])
    }

    /// Observation update with a position measurement of covariance `r`.
    pub fn update_position(&mut self, z: [f64; 2], r: Matrix2<f64>) -> Result<(), SingularInnovation> {
        let h = observation();
        let innovation = Vector2::new(z[0], z[1]) - h * self.x;
        let s = h * self.p * h.transpose() + r;
        let s_inv = s.try_inverse().ok_or(SingularInnovation)?;
        let k = self.p * h.transpose() * s_inv;
        self.x += k * innovation;
        let i_kh = Matrix4::identity() - k * h;
        self.p = symmetrise(i_kh * self.p * i_kh.transpose() + k * r * k.transpose());
        Ok(())
    }

    /// The static update of the modified filter: no prediction, and an observation of the
    /// full state `[z, 0, 0]` (last known position, zero velocity), so that a stopped
    /// worker's velocity converges to zero while its position is held.
    pub fn update_static(&mut self, z: [f64; 2], sigma_position: f64, sigma_velocity: f64) -> Result<(), SingularInnovation> {
        let (sp, sv) = (sigma_position * sigma_position, sigma_velocity * sigma_velocity);
        let r = Matrix4::from_diagonal(&Vector4::new(sp, sp, sv, sv));
        let innovation = Vector4::new(z[0], z[1], 0.0, 0.0) - self.x;
        let s = self.p + r;
        let s_inv = s.try_inverse().ok_or(SingularInnovation)?;
        let k = self.p * s_inv;
        self.x += k * innovation;
        let i_k = Matrix4::identity() - k;
        self.p = symmetrise(i_k * self.p * i_k.transpose() + k * r * k.transpose());
        Ok(())
    }
}

impl ConstantVelocityKf {
    /// Scales the velocity by `k` in [0, 1] (and its covariance with it): a velocity that
    /// fades toward zero while nothing measures it.
    pub fn fade_velocity(&mut self, k: f64) {
        let k = k.clamp(0.0, 1.0);
        for v in 2..4 {
            self.x[v] *= k;
            for c in 0..4 {
                self.p[(v, c)] *= k;
                self.p[(c, v)] *= k;
            }
        }
        self.p = symmetrise(self.p);
    }
}

fn symmetrise(m: Matrix4<f64>) -> Matrix4<f64> {
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn one_step_matches_hand_computation() {
        // P0 = I, no process noise, R = I, dt = 1, x0 = [0, 0, 1, 0], z = [2, 0].
        let mut kf = ConstantVelocityKf { x: Vector4::new(0.0, 0.0, 1.0, 0.0), p: Matrix4::identity() };
        kf.predict(1.0, 0.0);
        // x = [1, 0, 1, 0]; P = F F^T: Pxx = 2, Pxv = 1, Pvv = 1.
        assert_eq!(kf.x, Vector4::new(1.0, 0.0, 1.0, 0.0));
        assert_eq!(kf.p[(0, 0)], 2.0);
        assert_eq!(kf.p[(0, 2)], 1.0);
        kf.update_position([2.0, 0.0], Matrix2::identity()).unwrap();
        // S = 3, Kx = 2/3, Kv = 1/3, innovation 1.
        let expected = Vector4::new(5.0 / 3.0, 0.0, 4.0 / 3.0, 0.0);
        assert!((kf.x - expected).norm() < 1e-12, "{}", kf.x);
        assert!((kf.p[(0, 0)] - 2.0 / 3.0).abs() < 1e-12);
        assert!((kf.p[(0, 2)] - 1.0 / 3.0).abs() < 1e-12);
        assert!((kf.p[(2, 2)] - 2.0 / 3.0).abs() < 1e-12);
        assert!((kf.p[(1, 1)] - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_faded_velocity_shrinks_with_its_covariance_and_leaves_the_position() {
        let mut kf = ConstantVelocityKf::new([1.0, 2.0], [0.8, -0.4], 0.1, 0.3);
        kf.predict(0.1, 1.0);
        let before = kf.clone();
        kf.fade_velocity(0.5);
        assert_eq!(kf.position(), before.position());
        assert!((kf.x[2] - 0.5 * before.x[2]).abs() < 1e-12 && (kf.x[3] - 0.5 * before.x[3]).abs() < 1e-12);
        assert!((kf.p[(2, 2)] - 0.25 * before.p[(2, 2)]).abs() < 1e-12);
        assert!((kf.p[(0, 2)] - 0.5 * before.p[(0, 2)]).abs() < 1e-12);
        assert_eq!(kf.p[(0, 0)], before.p[(0, 0)]);
        assert!(kf.p.cholesky().is_some(), "still positive definite");
    }

    #[test]
    fn process_noise_matches_white_acceleration() {
        let q = process_noise(0.1, 2.0);
        assert!((q[(0, 0)] - 4.0 * 1e-4 / 4.0).abs() < 1e-15);
        assert!((q[(0, 2)] - 4.0 * 1e-3 / 2.0).abs() < 1e-15);
        assert!((q[(3, 3)] - 4.0 * 1e-2).abs() < 1e-15);
        assert_eq!(q[(0, 1)], 0.0);
    }

    #[test]
    fn static_update_drives_velocity_to_zero_and_holds_position() {
        let mut kf = ConstantVelocityKf::new([3.0, 1.0], [0.8, -0.4], 0.1, 0.3);
        for _ in 0..30 {
            kf.update_static([3.0, 1.0], 0.15, 0.05).unwrap();
        }
        let [vx, vy] = kf.velocity();
        assert!(vx.hypot(vy) < 0.01, "velocity {vx} {vy}");
        let [x, y] = kf.position();
        assert!((x - 3.0).abs() < 0.05 && (y - 1.0).abs() < 0.05);
    }

    fn is_spd(p: &Matrix4<f64>) -> bool {
        (p - p.transpose()).abs().max() < 1e-9 && p.cholesky().is_some()
    }

    #[derive(Debug, Clone)]
    enum Step {
        Predict(f64),
        Update(f64, f64),
        Static(f64, f64),
    }

    fn step() -> impl Strategy<Value = Step> {
        prop_oneof![
            (0.0f64..2.0).prop_map(Step::Predict),
            (-50.0f64..50.0, -50.0f64..50.0).prop_map(|(x, y)| Step::Update(x, y)),
            (-50.0f64..50.0, -50.0f64..50.0).prop_map(|(x, y)| Step::Static(x, y)),
        ]
    }

    proptest! {
        #[test]
        fn covariance_stays_symmetric_positive_definite(steps in proptest::collection::vec(step(), 1..60)) {
            let mut kf = ConstantVelocityKf::new([0.0, 0.0], [0.0, 0.0], 0.5, 1.0);
            for s in steps {
                match s {
                    Step::Predict(dt) => kf.predict(dt, 1.5),
                    Step::Update(x, y) => kf.update_position([x, y], Matrix2::identity() * 0.0225).unwrap(),
                    Step::Static(x, y) => kf.update_static([x, y], 0.15, 0.05).unwrap(),
                }
                prop_assert!(is_spd(&kf.p), "P lost SPD: {}", kf.p);
            }
        }
    }
}
