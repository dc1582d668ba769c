//! Rigid-body geometry: poses, twists and the SE(3) exponential.
//!
//! ```text
//! [a]×  = | 0   -a3  a2 |        vee([a]×) = a
//!         | a3   0  -a1 |
//!         | -a2  a1  0  |
//!
//! exp(ξ dt), ξ = (v, ω):  R = exp([ω dt]×)
//!                        t = J(ω dt) · v dt,
//!                        J(φ) = I + (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²,  θ = ‖φ‖
//! log(T) = (J(φ)⁻¹ t, φ),  φ = θu(R),
//!          J(φ)⁻¹ = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×²
//! Ad(T)  = | R  [t]×R |        exp(Ad(T)·ξ) = T·exp(ξ)·T⁻¹      (6-vectors ordered [ρ; φ])
//!          | 0    R   |
//! ```

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// A rigid transform, always bound to a name `a_from_b` (see the crate docs).
pub type Pose = Isometry3<f64>;

/// The skew-symmetric matrix `[a]×`, such that `[a]× b = a × b`.
#[must_use]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The vector of the skew-symmetric part of `m`: `vee(m) = (m32, m13, m21)`.
///
/// For a skew-symmetric matrix this inverts [`skew`]; no symmetry check is made.
#[must_use]
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

/// `θu` of a rotation (its logarithm), `θ ∈ [0, π]`, well defined up to and including half turns.
///
/// Computed from the unit quaternion, so it stays accurate near `θ = π`, where the matrix form
/// `vee(R − Rᵀ)/(2 sin θ)` loses all precision. At exactly `θ = π` the axis sign is arbitrary.
#[must_use]
pub fn theta_u(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    // Pick the quaternion with w ≥ 0 so the angle is in [0, π].
    let q = rotation.quaternion();
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let s = v.norm();
    if s < 1e-300 {
        return 2.0 * v; // first order: θu ≈ 2 v
    }
    let angle = 2.0 * s.atan2(w);
    v * (angle / s)
}

/// The adjoint of a pose, `Ad(T) = [[R, [t]×R], [0, R]]`, acting on `[ρ; φ]` twists:
/// `T · exp(ξ) = exp(Ad(T) ξ) · T`.
#[must_use]
pub fn adjoint(pose: &Pose) -> Matrix6<f64> {
    let r = *pose.rotation.to_rotation_matrix().matrix();
    let tr = skew(&pose.translation.vector) * r;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&tr);
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// A 6-vector `[ρ; φ]` as a twist (linear ρ, angular φ).
#[must_use]
pub fn twist_from_vector(xi: &Vector6<f64>) -> Twist {
    Twist::new(Vector3::new(xi[0], xi[1], xi[2]), Vector3::new(xi[3], xi[4], xi[5]))
}

/// Rotation from roll, pitch, yaw (radians): `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
///
/// This is the convention that reproduces the seed paper's table of initial states.
#[must_use]
pub fn rotation_from_rpy(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_rad);
    let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad);
    rz * ry * rx
}

/// A pose written the paper's way: position in metres and roll, pitch, yaw in degrees,
/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
///
/// The paper's "situations" are object poses in the camera frame (`c_from_o`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Situation {
    /// Translation x (m).
    pub x_m: f64,
    /// Translation y (m).
    pub y_m: f64,
    /// Translation z (m).
    pub z_m: f64,
    /// Roll, about x (degrees).
    pub roll_deg: f64,
    /// Pitch, about y (degrees).
    pub pitch_deg: f64,
    /// Yaw, about z (degrees).
    pub yaw_deg: f64,
}

impl Situation {
    /// A situation from `(x, y, z)` in metres and `(roll, pitch, yaw)` in degrees.
    #[must_use]
    pub const fn new(x_m: f64, y_m: f64, z_m: f64, roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> Self {
        Self { x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg }
    }

    /// The rigid transform this situation describes.
    #[must_use]
    pub fn to_pose(&self) -> Pose {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, self.z_m),
            rotation_from_rpy(
                self.roll_deg.to_radians(),
                self.pitch_deg.to_radians(),
                self.yaw_deg.to_radians(),
            ),
        )
    }

    /// The situation of a pose (inverse of [`Situation::to_pose`], pitch in [−90°, 90°]).
    #[must_use]
    pub fn from_pose(pose: &Pose) -> Self {
        let (roll, pitch, yaw) = pose.rotation.euler_angles();
        let t = pose.translation.vector;
        Self::new(t.x, t.y, t.z, roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees())
    }

    /// Whether all six numbers are finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        [self.x_m, self.y_m, self.z_m, self.roll_deg, self.pitch_deg, self.yaw_deg]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// A camera velocity screw (the paper's control vector `U = (V, Ω)`), both parts expressed in the
/// current camera frame. Where a 6-vector is unavoidable the order is `[v; ω]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity of the camera origin, camera frame (m/s).
    pub linear: Vector3<f64>,
    /// Angular velocity, camera frame (rad/s).
    pub angular: Vector3<f64>,
}

impl Twist {
    /// A twist from its linear (m/s) and angular (rad/s) parts.
    #[must_use]
    pub const fn new(linear: Vector3<f64>, angular: Vector3<f64>) -> Self {
        Self { linear, angular }
    }

    /// The zero twist (the robot holds still).
    #[must_use]
    pub fn zero() -> Self {
        Self::default()
    }

    /// Whether all six components are finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.linear.iter().chain(self.angular.iter()).all(|v| v.is_finite())
    }

    /// The twist scaled by `s` (both parts, so the screw keeps its axis).
    #[must_use]
    pub fn scaled(&self, s: f64) -> Self {
        Self::new(self.linear * s, self.angular * s)
    }

    /// `[v; ω]` as a 6-vector.
    #[must_use]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        )
    }

    /// The SE(3) logarithm: the twist `ξ` with `ξ.exp(1.0) == pose` (rotation angle below π).
    #[must_use]
    pub fn log(pose: &Pose) -> Self {
        let phi = theta_u(&pose.rotation);
        let theta2 = phi.norm_squared();
        let theta = theta2.sqrt();
        let c = if theta < 1e-4 {
            1.0 / 12.0 + theta2 / 720.0
        } else {
            1.0 / theta2 - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
        };
        let k = skew(&phi);
        let v_inv = Matrix3::identity() - k * 0.5 + k * k * c;
        Self::new(v_inv * pose.translation.vector, phi)
    }

    /// The displacement `c_k_from_c_k+1` produced by holding this body twist for `dt_secs`:
    /// the SE(3) exponential `exp(ξ dt)` (exact, not a first-order step).
    ///
    /// ```
    /// use pbvs_core::{nalgebra::Vector3, Twist};
    /// let twist = Twist::new(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, 1.0));
    /// let step = twist.exp(std::f64::consts::PI); // half a turn about z while moving along x
    /// assert!((step.translation.vector - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-12);
    /// ```
    #[must_use]
    pub fn exp(&self, dt_secs: f64) -> Pose {
        let phi = self.angular * dt_secs;
        let rho = self.linear * dt_secs;
        let theta2 = phi.norm_squared();
        let theta = theta2.sqrt();
        let (a, b) = if theta < 1e-4 {
            // Taylor series; truncation error below 1e-20 at θ = 1e-4.
            (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
        } else {
            ((1.0 - theta.cos()) / theta2, (theta - theta.sin()) / (theta2 * theta))
        };
        let k = skew(&phi);
        let jacobian = Matrix3::identity() + k * a + k * k * b;
        Isometry3::from_parts(Translation3::from(jacobian * rho), UnitQuaternion::from_scaled_axis(phi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_matches_nalgebra_euler_convention() {
        let q = rotation_from_rpy(0.3, -0.2, 1.1);
        let n = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        assert!(q.angle_to(&n) < 1e-14);
        let s = Situation::new(0.1, -0.2, 0.9, 15.0, -15.0, -30.0);
        let back = Situation::from_pose(&s.to_pose());
        assert!((back.roll_deg - 15.0).abs() < 1e-12 && (back.yaw_deg + 30.0).abs() < 1e-12);
    }

    #[test]
    fn theta_u_round_trips_including_near_half_turn() {
        for angle in [0.0, 1e-9, 0.3, 2.0, std::f64::consts::PI - 1e-9] {
            let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
            let q = UnitQuaternion::from_scaled_axis(axis * angle);
            let tu = theta_u(&q);
            assert!((tu - axis * angle).norm() < 1e-12, "angle {angle}: {tu}");
        }
    }

    #[test]
    fn log_inverts_exp_and_adjoint_conjugates() {
        for (v, w) in [
            (Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.4, 0.9, -0.7)),
            (Vector3::new(1.0, 2.0, 3.0), Vector3::new(1e-7, 0.0, -2e-7)),
            (Vector3::new(0.0, 0.0, 0.5), Vector3::new(0.0, 2.9, 0.0)),
        ] {
            let xi = Twist::new(v, w);
            let back = Twist::log(&xi.exp(1.0));
            assert!((back.linear - v).norm() < 1e-10 && (back.angular - w).norm() < 1e-12, "{back:?}");
        }
        let t = Twist::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(0.5, -0.2, 0.1)).exp(1.0);
        let xi = Twist::new(Vector3::new(-0.2, 0.05, 0.1), Vector3::new(0.02, 0.3, -0.1));
        let lhs = t * xi.exp(1.0);
        let rhs = twist_from_vector(&(adjoint(&t) * xi.to_vector())).exp(1.0) * t;
        assert!((lhs.translation.vector - rhs.translation.vector).norm() < 1e-12);
        assert!(lhs.rotation.angle_to(&rhs.rotation) < 1e-12);
    }

    #[test]
    fn exp_matches_many_small_steps() {
        let twist = Twist::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.4, 0.9, -0.7));
        let exact = twist.exp(0.8);
        let n = 20_000;
        let mut pose = Pose::identity();
        for _ in 0..n {
            // first-order step; converges to the exponential as O(1/n)
            let h = 0.8 / f64::from(n);
            let small = Isometry3::from_parts(
                Translation3::from(twist.linear * h),
                UnitQuaternion::from_scaled_axis(twist.angular * h),
            );
            pose *= small;
        }
        assert!((pose.translation.vector - exact.translation.vector).norm() < 1e-4);
        assert!(pose.rotation.angle_to(&exact.rotation) < 1e-9);
        // Taylor branch and closed-form branch agree across the switch.
        let tiny = Twist::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 1.0));
        let below = tiny.exp(0.999_999e-4);
        let above = tiny.exp(1.000_001e-4);
        assert!((below.translation.vector - above.translation.vector).norm() < 1e-9);
    }
}
