//! Coplanar POSIT — Oberkampf, DeMenthon & Davis, *Iterative pose estimation using coplanar
//! feature points*, CVIU 63(3), 1996 — for planar targets, where the object matrix has rank 2 and
//! POSIT's `I`, `J` are free along the plane normal `u`:
//!
//! ```text
//! I = I₀ + λu,  J = J₀ + μu,   I₀ = B Σ aᵢ(xᵢ(1+εᵢ) − x₀),  J₀ likewise,  B = (AᵀA)⁺ (in-plane)
//! ‖I‖ = ‖J‖, I·J = 0   ⇔   (λ + iμ)² = (‖J₀‖² − ‖I₀‖²) − 2i (I₀·J₀)
//!                      ⇒   two solutions ±(λ, μ): the two mirror-symmetric poses of a plane
//! ```
//!
//! The first pass opens two branches (one per sign); each branch is iterated, keeping at every
//! pass the solution closest to the branch's previous one (continuity of the optical-axis row k),
//! until its `ε` stop changing. Near fronto-parallel views the iteration alone can settle on a
//! spurious fixed point (measured: keeping the lower-error solution each pass got 31 of 200
//! random poses wrong, continuity 29), so each branch's final pose and its first,
//! scaled-orthographic pose are polished by LM PnP; the best of these and the best with a
//! different rotation (> 1°) are the two solutions (0 of 200 wrong). Both final poses
//! are returned with their reprojection errors ([`CoplanarSolutions`]): on a nearly fronto-parallel
//! plane they fit almost equally well, and only more points or time (a filter) can tell them
//! apart — the "pose flipping" users of planar markers report. Nothing is guessed: the estimator
//! returns the better one and keeps both ([`CoplanarPosit::last_solutions`]).

use crate::{LmPnp, posit::orthonormal_pair};
use pbvs_core::{
    Correspondences, EstimateError, LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimate,
    PoseEstimator, collect_correspondences,
    nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3},
};

/// The two poses of a planar target.
#[derive(Clone, Debug, PartialEq)]
pub struct CoplanarSolutions {
    /// The pose with the lower reprojection error.
    pub best: PoseEstimate,
    /// The other branch's pose, if it converged in front of the camera.
    pub alternative: Option<PoseEstimate>,
}

impl CoplanarSolutions {
    /// `best RMS / alternative RMS`: near 1 means the two poses are indistinguishable.
    #[must_use]
    pub fn ambiguity_ratio(&self) -> f64 {
        self.alternative.as_ref().map_or(0.0, |a| self.best.reprojection_rms_px / a.reprojection_rms_px)
    }
}

/// POSIT for coplanar LED targets (4 or more points in a plane, not collinear).
#[derive(Clone, Debug)]
pub struct CoplanarPosit {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    max_iterations: u32,
    tolerance: f64,
    max_condition: f64,
    planarity_tolerance: f64,
    correspondences: Correspondences,
    epsilons: Vec<f64>,
    lm: LmPnp,
    last: Option<CoplanarSolutions>,
}

/// Per-frame constants: pseudo-inverse, plane normal.
struct Plane {
    pinv: Matrix3<f64>,
    normal: Vector3<f64>,
}

impl CoplanarPosit {
    /// Coplanar POSIT with 100 iterations per branch at most and a 1e-12 tolerance on `ε`.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            intrinsics,
            target: target.clone(),
            max_iterations: 100,
            tolerance: 1e-12,
            max_condition: 1e4,
            planarity_tolerance: 1e-3,
            correspondences: Correspondences::new(),
            epsilons: Vec::new(),
            lm: LmPnp::new(intrinsics, target.clone()),
            last: None,
        }
    }

    /// Largest accepted in-plane condition number (above it the points count as collinear).
    /// Default: 1e4.
    #[must_use]
    pub fn max_condition(mut self, c: f64) -> Self {
        self.max_condition = c;
        self
    }

    /// Largest accepted out-of-plane spread, `σ_min/σ_max` of the object matrix. Default: 1e-3
    /// (0.1 mm on a 10 cm target); a target further from planar is for [`crate::Posit`], and
    /// between the two limits both refuse it as nearly coplanar.
    #[must_use]
    pub fn planarity_tolerance(mut self, t: f64) -> Self {
        self.planarity_tolerance = t;
        self
    }

    /// Both solutions of the last successful frame.
    #[must_use]
    pub fn last_solutions(&self) -> Option<&CoplanarSolutions> {
        self.last.as_ref()
    }

    fn plane(&self) -> Result<Plane, EstimateError> {
        let m0 = self.correspondences[0].point_in_object;
        let ata: Matrix3<f64> = self.correspondences[1..]
            .iter()
            .map(|c| {
                let a = c.point_in_object - m0;
                a * a.transpose()
            })
            .sum();
        let eig = ata.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let (l1, l2, l3) =
            (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]], eig.eigenvalues[order[2]].max(0.0));
        let in_plane_condition = if l2 > 0.0 { (l1 / l2).sqrt() } else { f64::INFINITY };
        if in_plane_condition.is_nan() || in_plane_condition > self.max_condition {
            return Err(EstimateError::Degenerate {
                reason: "model points are collinear",
                condition: in_plane_condition,
            });
        }
        let flatness = (l3 / l1).sqrt();
        if flatness > self.planarity_tolerance {
            return Err(EstimateError::Degenerate {
                reason: "model points are not coplanar (use POSIT for a 3D target)",
                condition: 1.0 / flatness,
            });
        }
        let v1 = eig.eigenvectors.column(order[0]).into_owned();
        let v2 = eig.eigenvectors.column(order[1]).into_owned();
        Ok(Plane {
            pinv: v1 * v1.transpose() / l1 + v2 * v2.transpose() / l2,
            normal: eig.eigenvectors.column(order[2]).into_owned(),
        })
    }

    /// One pass with sign `sign` of (λ, μ): the pose, or `None` when the image is degenerate.
    fn pass(&self, plane: &Plane, epsilons: &[f64], sign: f64) -> Option<(Pose, Vector3<f64>, f64)> {
        let c0 = &self.correspondences[0];
        let xy0 = self.intrinsics.normalise(&c0.uv);
        let (mut sx, mut sy) = (Vector3::zeros(), Vector3::zeros());
        for (c, eps) in self.correspondences[1..].iter().zip(&epsilons[1..]) {
            let a = c.point_in_object - c0.point_in_object;
            let xy = self.intrinsics.normalise(&c.uv);
            sx += a * (xy.x * (1.0 + eps) - xy0.x);
            sy += a * (xy.y * (1.0 + eps) - xy0.y);
        }
        let (i0, j0) = (plane.pinv * sx, plane.pinv * sy);
        let re = j0.norm_squared() - i0.norm_squared();
        let im = -2.0 * i0.dot(&j0);
        let rho = (re * re + im * im).sqrt().sqrt();
        let phase = im.atan2(re) * 0.5;
        let (lambda, mu) = (sign * rho * phase.cos(), sign * rho * phase.sin());
        let big_i = i0 + plane.normal * lambda;
        let big_j = j0 + plane.normal * mu;
        let (s1, s2) = (big_i.norm(), big_j.norm());
        if !(s1 > 0.0 && s2 > 0.0 && s1.is_finite() && s2.is_finite()) {
            return None;
        }
        let (i, j) = orthonormal_pair(&(big_i / s1), &(big_j / s2))?;
        let k = i.cross(&j);
        let s = (s1 * s2).sqrt();
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            i.transpose(),
            j.transpose(),
            k.transpose(),
        ]));
        let t = Vector3::new(xy0.x / s, xy0.y / s, 1.0 / s) - rotation * c0.point_in_object.coords;
        Some((Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rotation)), k, s))
    }

    /// Reprojection RMS (px), or `None` if a point is behind the camera.
    fn rms(&self, c_from_o: &Pose) -> Option<f64> {
        let mut sum = 0.0;
        for c in &self.correspondences {
            let uv = self.intrinsics.project(&(c_from_o * c.point_in_object))?;
            sum += (uv - c.uv).norm_squared();
        }
        Some((sum / self.correspondences.len() as f64).sqrt())
    }

    /// Iterates one branch from its first sign; `None` if it ends behind the camera.
    fn branch(
        &mut self,
        plane: &Plane,
        first_sign: f64,
        stamp: pbvs_core::Timestamp,
    ) -> Option<(PoseEstimate, bool, Pose)> {
        let n = self.correspondences.len();
        let mut eps = std::mem::take(&mut self.epsilons);
        eps.clear();
        eps.resize(n, 0.0);
        let mut current: Option<(Pose, f64)> = None;
        let mut first_pass: Option<Pose> = None;
        let mut previous_k: Option<Vector3<f64>> = None;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < self.max_iterations {
            iterations += 1;
            let signs: &[f64] = if iterations == 1 { &[first_sign] } else { &[1.0, -1.0] };
            // Continuity: of the two solutions, keep the one whose optical-axis row k is closest
            // to this branch's previous one, so each branch converges to its own pose.
            let mut chosen: Option<(Pose, Vector3<f64>, f64, f64)> = None;
            for &sign in signs {
                if let Some((pose, k, s)) = self.pass(plane, &eps, sign) {
                    let closeness = previous_k.map_or(0.0, |p| -p.dot(&k));
                    if chosen.as_ref().is_none_or(|c| closeness < c.3) {
                        chosen = Some((pose, k, s, closeness));
                    }
                }
            }
            let Some((pose, k, s, _)) = chosen else { break };
            previous_k = Some(k);
            first_pass.get_or_insert(pose);
            let rms = self.rms(&pose).unwrap_or(f64::INFINITY);
            let c0 = self.correspondences[0].point_in_object;
            let mut change: f64 = 0.0;
            for (c, e) in self.correspondences[1..].iter().zip(&mut eps[1..]) {
                let new = s * (c.point_in_object - c0).dot(&k);
                change = change.max((new - *e).abs());
                *e = new;
            }
            current = Some((pose, rms));
            if change < self.tolerance {
                converged = true;
                break;
            }
        }
        self.epsilons = eps;
        let (pose, rms) = current?;
        if !rms.is_finite() {
            return None;
        }
        Some((
            PoseEstimate { reprojection_rms_px: rms, iterations, ..PoseEstimate::from_pose(stamp, pose) },
            converged,
            first_pass.unwrap_or(pose),
        ))
    }

    /// Polishes a branch's pose with LM (the POSIT iteration alone can stall on a spurious fixed
    /// point near fronto-parallel views); keeps the POSIT pose if LM does not improve it.
    fn polish(
        &mut self,
        observation: &Observation,
        (posit, converged): (PoseEstimate, bool),
    ) -> (PoseEstimate, bool) {
        match self.lm.estimate_from(observation, &posit.c_from_o) {
            Ok(e) if e.reprojection_rms_px <= posit.reprojection_rms_px => {
                (PoseEstimate { iterations: posit.iterations + e.iterations, ..e }, true)
            }
            _ => (posit, converged),
        }
    }

    /// Both poses of this frame, best first.
    ///
    /// # Errors
    /// * input errors (`TooFewPoints` below 4, `NonFinitePixel`, `UnknownLed`, `DuplicateLed`);
    /// * `Degenerate` for collinear model points, or a target that is not coplanar;
    /// * `PointBehindCamera` when neither branch ends with every LED in front;
    /// * `NotConverged` (with the better branch) when neither branch converged.
    pub fn solve(&mut self, observation: &Observation) -> Result<CoplanarSolutions, EstimateError> {
        collect_correspondences(observation, &self.target, 4, &mut self.correspondences)?;
        let plane = self.plane()?;
        // Candidates: each branch's converged pose and its first (scaled-orthographic) pose,
        // each polished by LM; the best, and the best with a different pose.
        let mut candidates: [Option<(PoseEstimate, bool)>; 4] = [None, None, None, None];
        for (slot, sign) in [1.0, -1.0].into_iter().enumerate() {
            if let Some((last, converged, first)) = self.branch(&plane, sign, observation.stamp) {
                let first =
                    PoseEstimate { iterations: 1, ..PoseEstimate::from_pose(observation.stamp, first) };
                let first_rms = self.rms(&first.c_from_o).unwrap_or(f64::INFINITY);
                candidates[2 * slot] = Some(self.polish(observation, (last, converged)));
                candidates[2 * slot + 1] =
                    Some(self.polish(
                        observation,
                        (PoseEstimate { reprojection_rms_px: first_rms, ..first }, false),
                    ));
            }
        }
        let mut found: Vec<(PoseEstimate, bool)> =
            candidates.into_iter().flatten().filter(|(e, _)| e.reprojection_rms_px.is_finite()).collect();
        found.sort_by(|x, y| x.0.reprojection_rms_px.total_cmp(&y.0.reprojection_rms_px));
        let Some((best, best_converged)) = found.first().cloned() else {
            let c = self.correspondences[0];
            return Err(EstimateError::PointBehindCamera { id: c.id, depth_m: f64::NAN });
        };
        let alternative = found
            .iter()
            .find(|(e, _)| e.c_from_o.rotation.angle_to(&best.c_from_o.rotation) > 1f64.to_radians())
            .map(|(e, _)| e.clone());
        let solutions = CoplanarSolutions { best, alternative };
        if !best_converged {
            return Err(EstimateError::NotConverged {
                iterations: solutions.best.iterations,
                rms_px: solutions.best.reprojection_rms_px,
                best: Box::new(solutions.best),
            });
        }
        self.last = Some(solutions.clone());
        Ok(solutions)
    }
}

impl PoseEstimator for CoplanarPosit {
    /// The better of the two poses; both stay in [`CoplanarPosit::last_solutions`].
    ///
    /// # Errors
    /// As [`CoplanarPosit::solve`].
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        self.solve(observation).map(|s| s.best)
    }

    fn min_points(&self) -> usize {
        4
    }

    fn name(&self) -> &str {
        "posit-coplanar"
    }
}
