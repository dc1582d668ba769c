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
//!
//! left Jacobian of SE(3):  exp(ξ + δ) ≈ exp(𝒥(ξ)·δ)·exp(ξ),   log(exp(ε)·exp(ξ)) ≈ ξ + 𝒥(ξ)⁻¹·ε
//!   𝒥(ξ) = | J(φ)  Q(ρ, φ) |      𝒥(ξ)⁻¹ = | J⁻¹   −J⁻¹ Q J⁻¹ |
//!          | 0     J(φ)    |               | 0      J⁻¹        |
//!   Q = ½[ρ]× + a ([φ]×[ρ]× + [ρ]×[φ]× + [φ]×[ρ]×[φ]×)
//!            + b ([φ]×²[ρ]× + [ρ]×[φ]×² − 3[φ]×[ρ]×[φ]×)
//!            + c ([φ]×[ρ]×[φ]×² + [φ]×²[ρ]×[φ]×),
//!   a = (θ − sin θ)/θ³,  b = (θ² + 2 cos θ − 2)/(2θ⁴),  c = (2θ − 3 sin θ + θ cos θ)/(2θ⁵)
//!   (Barfoot 2017, *State estimation for robotics*, eqs. 7.83–7.86; Taylor series below θ = 1e-2)
//! ```

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Point3, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6,
};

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
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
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
        // cos(θ/2) and sin(θ/2) are the quaternion's own parts: J⁻¹ needs no trigonometry
        let q = pose.rotation.quaternion();
        let (half_cos, half_sin) = (q.w.abs(), q.imag().norm());
        let j_inv = so3_left_jacobian_inverse_from_half_angle(&phi, half_cos, half_sin);
        Self::new(j_inv * pose.translation.vector, phi)
    }

    /// The left Jacobian `𝒥(ξ)` of SE(3) at this twist taken as `ξ = [ρ; φ]` (see the module
    /// docs): `exp(ξ + δ) ≈ exp(𝒥(ξ)·δ)·exp(ξ)` to first order in `δ`.
    #[must_use]
    pub fn left_jacobian(&self) -> Matrix6<f64> {
        let (j, q) = left_jacobian_blocks(&self.linear, &self.angular);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&q);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
        out
    }

    /// `𝒥(ξ)⁻¹`, in closed form: `log(exp(ε)·exp(ξ)) ≈ ξ + 𝒥(ξ)⁻¹·ε` for a small `ε`. Valid for
    /// rotation angles below π (where `log` is defined).
    #[must_use]
    pub fn left_jacobian_inverse(&self) -> Matrix6<f64> {
        let (_, q) = left_jacobian_blocks(&self.linear, &self.angular);
        let j_inv = so3_left_jacobian_inverse(&self.angular);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&j_inv);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(j_inv * q * j_inv)));
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&j_inv);
        out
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
        let theta = phi.norm();
        if theta == 0.0 {
            return Isometry3::from_parts(Translation3::from(rho), UnitQuaternion::identity());
        }
        // one sin_cos of the half angle serves the quaternion (nalgebra's `from_scaled_axis`, to
        // rounding) and the Jacobian: sin θ = 2 s c, 1 − cos θ = 2 s²
        let (s, c) = (0.5 * theta).sin_cos();
        let rotation = UnitQuaternion::new_unchecked(Quaternion::from_parts(c, phi.unscale(theta) * s));
        let jacobian = so3_left_jacobian_from_half_angle(&phi, theta, s, c);
        Isometry3::from_parts(Translation3::from(jacobian * rho), rotation)
    }
}

/// SO(3)'s left Jacobian `J(φ) = I + (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²`.
fn so3_left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let (s, c) = (0.5 * theta).sin_cos();
    so3_left_jacobian_from_half_angle(phi, theta, s, c)
}

/// `J(φ)` from `θ = ‖φ‖` and `sin(θ/2)`, `cos(θ/2)`.
fn so3_left_jacobian_from_half_angle(
    phi: &Vector3<f64>,
    theta: f64,
    half_sin: f64,
    half_cos: f64,
) -> Matrix3<f64> {
    let theta2 = theta * theta;
    let (a, b) = if theta < 1e-4 {
        // Taylor series; truncation error below 1e-20 at θ = 1e-4.
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        let sin = 2.0 * half_sin * half_cos;
        (2.0 * half_sin * half_sin / theta2, (theta - sin) / (theta2 * theta))
    };
    let k = skew(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// `J(φ)⁻¹` from `cos(θ/2) ≥ 0` and `sin(θ/2)` (a unit quaternion's parts):
/// `(1 + cos θ)/(2θ sin θ) = cos(θ/2)/(2θ sin(θ/2))`.
fn so3_left_jacobian_inverse_from_half_angle(
    phi: &Vector3<f64>,
    half_cos: f64,
    half_sin: f64,
) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let theta = theta2.sqrt();
    let c = if theta < 1e-4 {
        1.0 / 12.0 + theta2 / 720.0
    } else {
        1.0 / theta2 - half_cos / (2.0 * theta * half_sin)
    };
    let k = skew(phi);
    Matrix3::identity() - k * 0.5 + k * k * c
}

/// The inverse of SO(3)'s left Jacobian, `J(φ)⁻¹ = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×²`:
/// `θu(exp(δ)·R) ≈ θu(R) + J(θu(R))⁻¹ δ` for a small left perturbation `δ` (θ below π).
#[must_use]
pub fn so3_left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let (half_sin, half_cos) = (0.5 * phi.norm()).sin_cos();
    so3_left_jacobian_inverse_from_half_angle(phi, half_cos, half_sin)
}

/// The rigid transform `T` that minimises `Σ‖T·fromᵢ − toᵢ‖²`: the centroids matched, the rotation
/// the unit quaternion of largest eigenvalue of Horn's symmetric 4 × 4 matrix of the
/// cross-covariance `S = Σ (aᵢ − ā)(bᵢ − b̄)ᵀ` (Horn 1987, *J. Opt. Soc. Am. A* 4(4), §4), a proper
/// rotation even for a mirror-image point set (the SVD route of Kabsch 1976 needs a sign
/// correction for that, and nalgebra's 3 × 3 SVD goes through `SᵀS`, squaring its condition).
///
/// At the minimum the residuals `δᵢ = T·fromᵢ − toᵢ` have no net translation (`Σ δᵢ = 0`) and no
/// net rotation about `to`'s centroid (`Σ (toᵢ − b̄) × δᵢ = 0`): `T·from` is `from` in the frame
/// that `to` defines, with only a change of shape left. `None` for fewer than three pairs,
/// unequal lengths, a non-finite coordinate, or (nearly) collinear points, where the rotation is
/// not unique (the two largest eigenvalues meet).
#[must_use]
pub fn rigid_fit(from: &[Point3<f64>], to: &[Point3<f64>]) -> Option<Pose> {
    let n = from.len();
    if n < 3 || to.len() != n {
        return None;
    }
    let mean = |p: &[Point3<f64>]| p.iter().map(|q| q.coords).sum::<Vector3<f64>>() / n as f64;
    let (a, b) = (mean(from), mean(to));
    let m: Matrix3<f64> = from.iter().zip(to).map(|(p, q)| (p.coords - a) * (q.coords - b).transpose()).sum();
    if !m.iter().chain(a.iter()).chain(b.iter()).all(|x| x.is_finite()) {
        return None;
    }
    let s = |i: usize, j: usize| m[(i, j)];
    #[rustfmt::skip]
    let horn = Matrix4::new(
        s(0, 0) + s(1, 1) + s(2, 2), s(1, 2) - s(2, 1),           s(2, 0) - s(0, 2),           s(0, 1) - s(1, 0),
        s(1, 2) - s(2, 1),           s(0, 0) - s(1, 1) - s(2, 2), s(0, 1) + s(1, 0),           s(2, 0) + s(0, 2),
        s(2, 0) - s(0, 2),           s(0, 1) + s(1, 0),          -s(0, 0) + s(1, 1) - s(2, 2), s(1, 2) + s(2, 1),
        s(0, 1) - s(1, 0),           s(2, 0) + s(0, 2),           s(1, 2) + s(2, 1),          -s(0, 0) - s(1, 1) + s(2, 2),
    );
    let eigen = horn.symmetric_eigen();
    let mut order = [0, 1, 2, 3];
    order.sort_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
    let (first, second) = (eigen.eigenvalues[order[0]], eigen.eigenvalues[order[1]]);
    let scale = eigen.eigenvalues.amax();
    if scale == 0.0 || first - second <= 1e-12 * scale {
        return None;
    }
    let q = eigen.eigenvectors.column(order[0]);
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    Some(Pose::from_parts(Translation3::from(b - rotation * a), rotation))
}

/// `(a, b, c)` of `Q` (module docs), by their Taylor series (for θ < 1e-2: truncation below
/// 1e-19, where the closed forms lose up to 6 digits to cancellation) or in closed form.
fn q_coefficients(theta: f64, series: bool) -> (f64, f64, f64) {
    let theta2 = theta * theta;
    if series {
        let t4 = theta2 * theta2;
        (
            1.0 / 6.0 - theta2 / 120.0 + t4 / 5040.0,
            1.0 / 24.0 - theta2 / 720.0 + t4 / 40320.0,
            1.0 / 120.0 - theta2 / 2520.0 + t4 / 120960.0,
        )
    } else {
        let (s, co) = theta.sin_cos();
        let t3 = theta2 * theta;
        (
            (theta - s) / t3,
            (theta2 + 2.0 * co - 2.0) / (2.0 * theta2 * theta2),
            (2.0 * theta - 3.0 * s + theta * co) / (2.0 * theta2 * t3),
        )
    }
}

/// `(J(φ), Q(ρ, φ))` of SE(3)'s left Jacobian (module docs).
fn left_jacobian_blocks(rho: &Vector3<f64>, phi: &Vector3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let theta = phi.norm();
    let (a, b, c) = q_coefficients(theta, theta < 1e-2);
    let (p, r) = (skew(phi), skew(rho));
    let (pr, rp, prp) = (p * r, r * p, p * r * p);
    let q = r * 0.5 + (pr + rp + prp) * a + (p * pr + rp * p - prp * 3.0) * b + (prp * p + p * prp) * c;
    (so3_left_jacobian(phi), q)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form of SO(3)'s `J` just above the series branch (θ = 1e-4) agrees with the
    /// series to its own truncation: `(1 − cos θ)/θ²` lost 1.3e-13 of `J`'s entries there to
    /// cancellation, `2 sin²(θ/2)/θ²` (the form used) loses none (checked against a 50-digit
    /// evaluation: 2e-21).
    #[test]
    fn so3_left_jacobian_is_continuous_across_its_series_branch() {
        for theta in [1.0001e-4, 3e-4, 1e-3] {
            let phi = Vector3::new(0.6, -0.48, 0.64) * theta; // a unit axis times θ
            let t2 = theta * theta;
            let (a, b) = (0.5 - t2 / 24.0 + t2 * t2 / 720.0, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0);
            let k = skew(&phi);
            let series = Matrix3::identity() + k * a + k * k * b;
            let gap = (so3_left_jacobian(&phi) - series).amax();
            assert!(gap < 1e-17, "θ = {theta}: {gap:e}");
        }
    }

    #[test]
    fn se3_left_jacobian_and_its_inverse_match_finite_differences() {
        // exp(ξ + δ)·exp(ξ)⁻¹ ≈ exp(𝒥δ), and log(exp(ε)·exp(ξ)) ≈ ξ + 𝒥⁻¹ε, at small and large
        // angles (both branches of the coefficients).
        for (rho, phi) in [
            (Vector3::new(0.02, -0.01, 0.03), Vector3::new(0.05, -0.04, 0.02)),
            (Vector3::new(0.3, 0.2, -0.5), Vector3::new(1e-3, 2e-3, -4e-3)),
            (Vector3::new(-0.4, 0.1, 0.9), Vector3::new(0.9, -1.3, 0.7)),
            (Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.0, 2.8, 0.3)),
        ] {
            let xi = Twist::new(rho, phi);
            let (jac, jac_inv) = (xi.left_jacobian(), xi.left_jacobian_inverse());
            assert!((jac * jac_inv - Matrix6::identity()).amax() < 1e-12, "𝒥·𝒥⁻¹ ≠ I at {xi:?}");
            let h = 1e-6;
            for axis in 0..6 {
                let mut d = Vector6::zeros();
                d[axis] = h;
                let v = xi.to_vector();
                let plus = Twist::log(&(twist_from_vector(&(v + d)).exp(1.0) * xi.exp(1.0).inverse()));
                let minus = Twist::log(&(twist_from_vector(&(v - d)).exp(1.0) * xi.exp(1.0).inverse()));
                let fd = (plus.to_vector() - minus.to_vector()) / (2.0 * h);
                assert!((fd - jac.column(axis)).norm() < 1e-7, "𝒥 axis {axis} at {xi:?}: {fd}");
                let plus = Twist::log(&(twist_from_vector(&d).exp(1.0) * xi.exp(1.0))).to_vector();
                let minus = Twist::log(&(twist_from_vector(&-d).exp(1.0) * xi.exp(1.0))).to_vector();
                let fd = (plus - minus) / (2.0 * h);
                assert!((fd - jac_inv.column(axis)).norm() < 1e-7, "𝒥⁻¹ axis {axis} at {xi:?}: {fd}");
            }
        }
        // The series and the closed forms agree where they meet, θ = 1e-2 (the closed forms lose
        // digits to cancellation there: b to ~2e-7, c to ~2e-6 relative; the series is exact to
        // 1e-18), and at 0.1, where the closed forms are accurate and the series' truncation is
        // ~2e-11.
        for (theta, tolerance) in [(1e-2, [1e-11, 1e-6, 1e-5]), (0.1, [1e-10, 1e-10, 1e-9])] {
            let (s, c) = (q_coefficients(theta, true), q_coefficients(theta, false));
            let rel = |x: f64, y: f64| ((x - y) / y).abs();
            assert!(
                rel(s.0, c.0) < tolerance[0] && rel(s.1, c.1) < tolerance[1] && rel(s.2, c.2) < tolerance[2]
            );
        }
    }

    #[test]
    fn rigid_fit_recovers_a_transform_and_leaves_shape_without_net_motion() {
        use rand_chacha::rand_core::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut u = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
        for trial in 0..200 {
            let n = 3 + trial % 6;
            let to: Vec<Point3<f64>> = (0..n).map(|_| Point3::new(u(), u(), u()) * 0.1).collect();
            // a large rotation (up to about π) and translation
            let axis = Vector3::new(u(), u(), u()) * 1.8;
            let t =
                Pose::from_parts(Translation3::new(u(), u(), u()), UnitQuaternion::from_scaled_axis(axis));
            let exact: Vec<Point3<f64>> = to.iter().map(|p| t.inverse() * p).collect();
            let fit = rigid_fit(&exact, &to).unwrap();
            let gap = (fit.to_homogeneous() - t.to_homogeneous()).amax();
            assert!(gap < 1e-12, "trial {trial}: {gap}");
            // with a change of shape: the residuals have no net translation or rotation
            let bent: Vec<Point3<f64>> =
                exact.iter().map(|p| p + Vector3::new(u(), u(), u()) * 3e-3).collect();
            let fit = rigid_fit(&bent, &to).unwrap();
            let c = to.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64;
            let (mut net, mut moment) = (Vector3::zeros(), Vector3::zeros());
            for (p, q) in bent.iter().zip(&to) {
                let d = fit * p - q;
                net += d;
                moment += (q.coords - c).cross(&d);
            }
            assert!(net.norm() < 1e-14 && moment.norm() < 1e-15, "trial {trial}: {net} {moment}");
            // and no other rigid motion fits better
            let cost =
                |pose: &Pose| bent.iter().zip(&to).map(|(p, q)| (pose * p - q).norm_squared()).sum::<f64>();
            let nudge = Pose::from_parts(
                Translation3::new(1e-4 * u(), 1e-4 * u(), 1e-4 * u()),
                UnitQuaternion::from_scaled_axis(Vector3::new(u(), u(), u()) * 1e-3),
            );
            assert!(cost(&fit) < cost(&(nudge * fit)), "trial {trial}");
        }
        // refused: too few pairs, unequal lengths, collinear points, NaN
        let line: Vec<Point3<f64>> = (0..4).map(|i| Point3::new(f64::from(i), 0.0, 0.0)).collect();
        let tri = [Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)];
        assert!(rigid_fit(&tri[..2], &tri[..2]).is_none());
        assert!(rigid_fit(&tri, &tri[..2]).is_none());
        assert!(rigid_fit(&line, &line).is_none());
        assert!(rigid_fit(&[tri[0], tri[1], Point3::new(f64::NAN, 0.0, 0.0)], &tri).is_none());
        // three points are enough, and a mirror image is fitted by a rotation, never a reflection
        let fit = rigid_fit(&tri, &tri).unwrap();
        assert!((fit.to_homogeneous() - Matrix4::identity()).amax() < 1e-15);
        let mirrored: Vec<Point3<f64>> = [tri[0], tri[1], tri[2], Point3::new(0.0, 0.0, 1.0)]
            .iter()
            .map(|p| Point3::new(p.x, p.y, -p.z))
            .collect();
        let tetra = [tri[0], tri[1], tri[2], Point3::new(0.0, 0.0, 1.0)];
        assert!(
            rigid_fit(&mirrored, &tetra).unwrap().rotation.to_rotation_matrix().matrix().determinant() > 0.0
        );
    }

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
