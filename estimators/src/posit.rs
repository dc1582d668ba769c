//! POSIT — DeMenthon & Davis, *Model-based object pose in 25 lines of code*, IJCV 15, 1995 —
//! for `n ≥ 4` non-coplanar points, iterated until the perspective corrections stop changing.
//!
//! Normalised image coordinates `(xᵢ, yᵢ)` (on the z = 1 plane), model points `Mᵢ`, reference
//! point `M₀` (the first point of the observation), `aᵢ = Mᵢ − M₀`:
//!
//! ```text
//! εᵢ⁽⁰⁾ = 0                                        (the first pass is POS, scaled orthography)
//! repeat:
//!   I = (AᵀA)⁻¹ Σ aᵢ (xᵢ(1 + εᵢ) − x₀)              A = [a₁ᵀ; …; aₙ₋₁ᵀ], rank 3 required
//!   J = (AᵀA)⁻¹ Σ aᵢ (yᵢ(1 + εᵢ) − y₀)
//!   s = √(‖I‖‖J‖),  Z₀ = 1/s
//!   (i, j) = the orthonormal pair closest to (I/‖I‖, J/‖J‖), symmetric in both;  k = i × j
//!   εᵢ = s · (aᵢ · k)
//! until max |Δεᵢ| < tolerance
//! R(c_from_o) = [iᵀ; jᵀ; kᵀ],   t(c_from_o) = (x₀, y₀, 1)/s − R M₀
//! ```
//!
//! Unlike ViSP's `vpPoseDementhon`, which stops once the mean image residual is below 1e-4
//! normalised units, this runs to the fixed point (default tolerance 1e-12 on ε), so noise-free
//! pixels give the exact pose. Per frame it allocates nothing once its buffers have grown to the
//! number of points; `(AᵀA)⁻¹` is cached for the last sequence of LED ids.

use pbvs_core::nalgebra::{Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use pbvs_core::{
    Correspondence, EstimateError, LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimate,
    PoseEstimator, collect_correspondences,
};

/// One pass's result: the rotation rows `i, j, k` of `c_from_o` and the scale `s = 1/Z₀`.
#[derive(Clone, Copy)]
struct Pass {
    i: Vector3<f64>,
    j: Vector3<f64>,
    k: Vector3<f64>,
    s: f64,
}

/// The orthonormal pair closest to the unit vectors `(i, j)`, symmetric in both: with
/// `e = (i + j)/‖i + j‖` and `f = (i − j)/‖i − j‖` (orthogonal when `‖i‖ = ‖j‖`), the pair is
/// `((e + f)/√2, (e − f)/√2)`. `None` when `i` and `j` are (anti)parallel.
pub(crate) fn orthonormal_pair(i: &Vector3<f64>, j: &Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let e = (i + j).try_normalize(1e-12)?;
    let f = (i - j).try_normalize(1e-12)?;
    Some(((e + f) * std::f64::consts::FRAC_1_SQRT_2, (e - f) * std::f64::consts::FRAC_1_SQRT_2))
}

/// Per-point constants of the iteration (`i ≥ 1`) and the current `εᵢ`.
#[derive(Clone, Copy, Debug)]
struct PointTerms {
    a: Vector3<f64>,
    bx: Vector3<f64>,
    by: Vector3<f64>,
    epsilon: f64,
}

/// DeMenthon & Davis' POSIT for non-coplanar LED targets.
#[derive(Clone, Debug)]
pub struct Posit {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    max_iterations: u32,
    tolerance: f64,
    max_condition: f64,
    correspondences: Vec<Correspondence>,
    terms: Vec<PointTerms>,
    base: (Vector3<f64>, Vector3<f64>, Point2<f64>),
    cache_ids: Vec<u32>,
    cache_inv_ata: Matrix3<f64>,
    cache_condition: f64,
}

impl Posit {
    /// POSIT for a camera and an LED target.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            intrinsics,
            target,
            max_iterations: 100,
            tolerance: 1e-12,
            max_condition: 100.0,
            correspondences: Vec::new(),
            terms: Vec::new(),
            base: (Vector3::zeros(), Vector3::zeros(), Point2::origin()),
            cache_ids: Vec::new(),
            cache_inv_ata: Matrix3::zeros(),
            cache_condition: f64::INFINITY,
        }
    }

    /// Iteration cap. Default: 100 (noise-free, 0.4–1.5 m from a 0.1 m tetrahedron converges in 8–20).
    #[must_use]
    pub fn max_iterations(mut self, max_iterations: u32) -> Self {
        self.max_iterations = max_iterations.max(1);
        self
    }

    /// Convergence tolerance on `max |Δεᵢ|` (dimensionless). Default: 1e-12.
    #[must_use]
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Largest accepted condition number of the object matrix `A` (ratio of its extreme singular
    /// values); above it the points count as (nearly) coplanar or collinear and the frame is refused
    /// as `Degenerate`: out-of-plane noise grows in proportion. Default: 100 (the regular
    /// tetrahedron has 2; posit.md: 150 for a 1 mm apex on a 0.1 m base). Planar targets are for
    /// [`crate::CoplanarPosit`].
    #[must_use]
    pub fn max_condition(mut self, max_condition: f64) -> Self {
        self.max_condition = max_condition;
        self
    }

    /// The camera model.
    #[must_use]
    pub fn intrinsics(&self) -> &PinholeIntrinsics {
        &self.intrinsics
    }

    /// Refreshes `(AᵀA)⁻¹` and its condition for the current id sequence.
    fn update_object_matrix(&mut self) -> Result<(), EstimateError> {
        let ids_match = self.cache_ids.len() == self.correspondences.len()
            && self.cache_ids.iter().zip(&self.correspondences).all(|(id, c)| *id == c.id);
        if !ids_match {
            let m0 = self.correspondences[0].point_in_object;
            let ata: Matrix3<f64> = self.correspondences[1..]
                .iter()
                .map(|c| {
                    let a = c.point_in_object - m0;
                    a * a.transpose()
                })
                .sum();
            let eigen = ata.symmetric_eigenvalues();
            let (lo, hi) = (eigen.min(), eigen.max());
            // cond(A) = σmax/σmin = √(λmax/λmin) of AᵀA
            self.cache_condition = if lo > 0.0 { (hi / lo).sqrt() } else { f64::INFINITY };
            self.cache_inv_ata = ata.try_inverse().unwrap_or_else(Matrix3::zeros);
            self.cache_ids.clear();
            self.cache_ids.extend(self.correspondences.iter().map(|c| c.id));
        }
        if self.cache_condition.is_nan() || self.cache_condition > self.max_condition {
            return Err(EstimateError::Degenerate {
                reason: "model points are coplanar or collinear (POSIT needs a rank-3 object matrix)",
                condition: self.cache_condition,
            });
        }
        Ok(())
    }

    /// Precomputes the iteration's constant terms: with `B = (AᵀA)⁻¹`,
    /// `I = B Σ aᵢ(xᵢ − x₀) + Σ εᵢ (B aᵢ xᵢ)`, and the same for `J` with `y`.
    fn prepare(&mut self) {
        let c0 = self.correspondences[0];
        let xy0 = self.intrinsics.normalise(&c0.uv);
        let (mut base_x, mut base_y) = (Vector3::zeros(), Vector3::zeros());
        self.terms.clear();
        for c in &self.correspondences[1..] {
            let a = c.point_in_object - c0.point_in_object;
            let xy = self.intrinsics.normalise(&c.uv);
            base_x += a * (xy.x - xy0.x);
            base_y += a * (xy.y - xy0.y);
            let ba = self.cache_inv_ata * a;
            self.terms.push(PointTerms { a, bx: ba * xy.x, by: ba * xy.y, epsilon: 0.0 });
        }
        self.base = (self.cache_inv_ata * base_x, self.cache_inv_ata * base_y, xy0);
    }

    /// The iteration's only need: `w = s·k` with `k = (I × J)/‖I × J‖`, `s = √(‖I‖‖J‖)`, so that
    /// `εᵢ = aᵢ · w`. (The symmetric orthonormalisation of `(i, j)` has the same normal, so this
    /// is the same fixed point as [`Posit::pass`] at a third of the square roots.)
    #[inline]
    fn scaled_normal(&self) -> Option<Vector3<f64>> {
        let (mut big_i, mut big_j, _) = self.base;
        for t in &self.terms {
            big_i += t.bx * t.epsilon;
            big_j += t.by * t.epsilon;
        }
        let n = big_i.cross(&big_j);
        let nn = n.norm_squared();
        let s2 = (big_i.norm_squared() * big_j.norm_squared()).sqrt(); // ‖I‖‖J‖ = s²
        if !(nn > 0.0 && s2.is_finite()) {
            return None;
        }
        Some(n * (s2.sqrt() / nn.sqrt()))
    }

    /// One full POSIT pass from the current `ε`: the rotation rows and the scale.
    fn pass(&self) -> Option<Pass> {
        let (mut big_i, mut big_j, _) = self.base;
        for t in &self.terms {
            big_i += t.bx * t.epsilon;
            big_j += t.by * t.epsilon;
        }
        let (s1, s2) = (big_i.norm(), big_j.norm());
        if !(s1 > 0.0 && s2 > 0.0 && s1.is_finite() && s2.is_finite()) {
            return None;
        }
        let (i, j) = orthonormal_pair(&(big_i / s1), &(big_j / s2))?;
        Some(Pass { i, j, k: i.cross(&j), s: (s1 * s2).sqrt() })
    }

    fn pose_from(&self, Pass { i, j, k, s }: Pass) -> Pose {
        let c0 = &self.correspondences[0];
        let xy0 = self.base.2;
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            i.transpose(),
            j.transpose(),
            k.transpose(),
        ]));
        let reference_in_camera = Vector3::new(xy0.x / s, xy0.y / s, 1.0 / s);
        let t = reference_in_camera - rotation * c0.point_in_object.coords;
        Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rotation))
    }

    /// RMS reprojection error (px), or the first point behind the camera.
    fn reprojection_rms(&self, c_from_o: &Pose) -> Result<f64, EstimateError> {
        let mut sum = 0.0;
        for c in &self.correspondences {
            let p: Point3<f64> = c_from_o * c.point_in_object;
            let uv = self
                .intrinsics
                .project(&p)
                .ok_or(EstimateError::PointBehindCamera { id: c.id, depth_m: p.z })?;
            sum += (uv - c.uv).norm_squared();
        }
        Ok((sum / self.correspondences.len() as f64).sqrt())
    }
}

impl PoseEstimator for Posit {
    /// # Errors
    /// * `TooFewPoints` (fewer than 4), `NonFinitePixel`, `UnknownLed`, `DuplicateLed`;
    /// * `Degenerate` when the visible LEDs are (nearly) coplanar, or the image points are
    ///   collinear or coincident;
    /// * `PointBehindCamera` when the solution puts an LED at `Z ≤ 0`;
    /// * `NotConverged` after `max_iterations`, with the last iterate.
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        collect_correspondences(observation, &self.target, 4, &mut self.correspondences)?;
        self.update_object_matrix()?;
        self.prepare();

        let degenerate_image = EstimateError::Degenerate {
            reason: "image points are collinear or coincident",
            condition: f64::INFINITY,
        };
        let mut converged = false;
        let mut iterations = 0;
        while iterations < self.max_iterations {
            iterations += 1;
            let w = self.scaled_normal().ok_or_else(|| degenerate_image.clone())?;
            let mut change: f64 = 0.0;
            for t in &mut self.terms {
                let new = t.a.dot(&w);
                change = change.max((new - t.epsilon).abs());
                t.epsilon = new;
            }
            if change < self.tolerance {
                converged = true;
                break;
            }
        }
        let c_from_o = self.pose_from(self.pass().ok_or(degenerate_image)?);
        let rms = self.reprojection_rms(&c_from_o)?;
        let estimate = PoseEstimate {
            reprojection_rms_px: rms,
            iterations,
            ..PoseEstimate::from_pose(observation.stamp, c_from_o)
        };
        if converged {
            Ok(estimate)
        } else {
            Err(EstimateError::NotConverged { iterations, rms_px: rms, best: Box::new(estimate) })
        }
    }

    fn min_points(&self) -> usize {
        4
    }

    fn reset(&mut self) {
        self.cache_ids.clear();
    }

    fn name(&self) -> &str {
        "posit"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::{LedPoint, Situation};

    fn observe(c_from_o: &Pose, target: &LedTarget) -> Observation {
        let k = PinholeIntrinsics::default();
        let points = target
            .points_in_object()
            .iter()
            .enumerate()
            .map(|(id, p)| LedPoint { id: Some(id as u32), uv: k.project(&(c_from_o * p)).unwrap() })
            .collect();
        Observation { points, ..Default::default() }
    }

    #[test]
    fn exact_on_the_papers_situations() {
        let target = LedTarget::default();
        let mut posit = Posit::new(PinholeIntrinsics::default(), target.clone());
        for s in
            [Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0), Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0)]
        {
            let truth = s.to_pose();
            let est = posit.estimate(&observe(&truth, &target)).unwrap();
            assert!((est.c_from_o.translation.vector - truth.translation.vector).norm() < 1e-12);
            assert!(est.c_from_o.rotation.angle_to(&truth.rotation) < 1e-12);
            assert!(est.reprojection_rms_px < 1e-9);
        }
    }

    #[test]
    fn one_pass_is_pos_and_does_not_converge() {
        let target = LedTarget::default();
        let truth = Situation::new(0.05, 0.02, 0.5, 15.0, -15.0, -30.0).to_pose();
        let mut posit = Posit::new(PinholeIntrinsics::default(), target.clone()).max_iterations(1);
        match posit.estimate(&observe(&truth, &target)) {
            Err(EstimateError::NotConverged { iterations: 1, best, .. }) => {
                // POS alone is a few centimetres off at 0.5 m (posit.md: ~26 mm from a vertex reference)
                let err = (best.c_from_o.translation.vector - truth.translation.vector).norm();
                assert!(err > 1e-3 && err < 0.1, "{err}");
            }
            other => panic!("expected NotConverged, got {other:?}"),
        }
    }
}
