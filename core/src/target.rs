//! The LED target model.
//!
//! The paper's target is four LEDs on the vertices of a regular tetrahedron of edge `a`. In the
//! object frame `o` the origin is the centroid; three LEDs lie in the plane `z = −h/4` and the apex
//! is at `z = +3h/4` with `h = a·√(2/3)` (so at the identity pose the apex points away from the camera):
//!
//! ```text
//! P0 = (0, 0, 0) − g          P2 = (a/2, a√3/2, 0) − g
//! P1 = (a, 0, 0) − g          P3 = (a/2, a√3/6, h) − g,    g = centroid
//! ```

use nalgebra::{Matrix3, Point3, Vector3};

/// The largest condition number of a target's centred point cloud (ratio of its extreme
/// singular values) for it to count as three-dimensional: POSIT's default limit.
pub const MAX_TARGET_CONDITION: f64 = 100.0;

/// Why a target cannot give a pose to the estimators (POSIT, LM from POSIT, the EKF).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TargetError {
    /// Fewer than 4 LEDs.
    #[error("{count} LEDs: a target needs 4 at least")]
    TooFew {
        /// LEDs given.
        count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("LED {id}: a coordinate is not finite")]
    NonFinite {
        /// The LED.
        id: usize,
    },
    /// A coordinate beyond ±[`MAX_TARGET_COORDINATE_M`]: no camera sees such a target, and its
    /// millimetres and second moments overflow (an edge of 1e308 m was written as `null`).
    #[error("LED {id}: a coordinate of {value:e} m is beyond ±{} m", MAX_TARGET_COORDINATE_M)]
    OutOfRange {
        /// The LED.
        id: usize,
        /// The coordinate.
        value: f64,
    },
    /// Two LEDs at the same place (within 1 µm).
    #[error("LEDs {first} and {second} are at the same place")]
    Duplicate {
        /// The first LED.
        first: usize,
        /// The second.
        second: usize,
    },
    /// The LEDs lie on a line.
    #[error("the LEDs are collinear: no pose can be recovered")]
    Collinear,
    /// The LEDs lie in (nearly) a plane.
    #[error(
        "the LEDs are coplanar (condition number {condition:.3e} > {limit}): POSIT needs a three-dimensional target"
    )]
    Coplanar {
        /// `σ_max/σ_min` of the centred points.
        condition: f64,
        /// The limit, [`MAX_TARGET_CONDITION`].
        limit: f64,
    },
}

/// The largest LED coordinate a target may have (m).
pub const MAX_TARGET_COORDINATE_M: f64 = 1e4;

/// LED positions in the object frame (metres). An LED's id is its index.
#[derive(Clone, Debug, PartialEq)]
pub struct LedTarget {
    points_in_object: Vec<Point3<f64>>,
}

impl Default for LedTarget {
    /// The paper's regular tetrahedron with a 0.10 m edge.
    fn default() -> Self {
        Self::tetrahedron(0.10)
    }
}

impl LedTarget {
    /// A regular tetrahedron of edge `edge_m`, centred on its centroid.
    #[must_use]
    pub fn tetrahedron(edge_m: f64) -> Self {
        let a = edge_m;
        let h = a * (2.0_f64 / 3.0).sqrt();
        let raw = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(a, 0.0, 0.0),
            Point3::new(a / 2.0, a * 3.0_f64.sqrt() / 2.0, 0.0),
            Point3::new(a / 2.0, a * 3.0_f64.sqrt() / 6.0, h),
        ];
        Self::from_points(raw.to_vec()).centred()
    }

    /// A target with arbitrary LED positions (id = index).
    #[must_use]
    pub fn from_points(points_in_object: Vec<Point3<f64>>) -> Self {
        Self { points_in_object }
    }

    /// The same LEDs with the origin moved to their centroid.
    #[must_use]
    pub fn centred(mut self) -> Self {
        let g = self.centroid().coords;
        for p in &mut self.points_in_object {
            *p -= g;
        }
        self
    }

    /// The centroid of the LEDs.
    #[must_use]
    pub fn centroid(&self) -> Point3<f64> {
        let n = self.points_in_object.len().max(1) as f64;
        let sum: Vector3<f64> = self.points_in_object.iter().map(|p| p.coords).sum();
        Point3::from(sum / n)
    }

    /// LED positions in the object frame, indexed by id.
    #[must_use]
    pub fn points_in_object(&self) -> &[Point3<f64>] {
        &self.points_in_object
    }

    /// The position of LED `id`, if the target has it.
    #[must_use]
    pub fn point(&self, id: u32) -> Option<&Point3<f64>> {
        self.points_in_object.get(id as usize)
    }

    /// Number of LEDs.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points_in_object.len()
    }

    /// Whether the target has no LED.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points_in_object.is_empty()
    }

    /// The condition number of the centred points, `σ_max/σ_min` (∞ when they are coplanar).
    #[must_use]
    pub fn condition_number(&self) -> f64 {
        let c = self.centroid().coords;
        let m: Matrix3<f64> =
            self.points_in_object.iter().map(|p| (p.coords - c) * (p.coords - c).transpose()).sum();
        let e = m.symmetric_eigenvalues();
        let (lo, hi) = (e.min(), e.max());
        if lo > 0.0 { (hi / lo).sqrt() } else { f64::INFINITY }
    }

    /// Checks that the target can give a pose: at least 4 finite, distinct LEDs, neither
    /// collinear nor coplanar (condition number at most [`MAX_TARGET_CONDITION`]). Linear in the
    /// number of LEDs (duplicates are found on a 1 µm grid).
    ///
    /// # Errors
    /// The [`TargetError`] saying which.
    pub fn validate(&self) -> Result<(), TargetError> {
        let p = &self.points_in_object;
        if p.len() < 4 {
            return Err(TargetError::TooFew { count: p.len() });
        }
        if let Some(id) = p.iter().position(|q| !q.iter().all(|v| v.is_finite())) {
            return Err(TargetError::NonFinite { id });
        }
        if let Some((id, q)) =
            p.iter().enumerate().find(|(_, q)| q.iter().any(|v| v.abs() > MAX_TARGET_COORDINATE_M))
        {
            let value = q.iter().copied().max_by(|a, b| a.abs().total_cmp(&b.abs())).unwrap_or(0.0);
            return Err(TargetError::OutOfRange { id, value });
        }
        const CELL_M: f64 = 1e-6;
        let cell = |q: &Point3<f64>| q.coords.map(|v| (v / CELL_M).floor() as i64);
        let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<usize>> =
            std::collections::HashMap::new();
        for (id, q) in p.iter().enumerate() {
            let c = cell(q);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        for &other in grid.get(&(c.x + dx, c.y + dy, c.z + dz)).into_iter().flatten() {
                            if (p[other] - q).norm() < CELL_M {
                                return Err(TargetError::Duplicate { first: other, second: id });
                            }
                        }
                    }
                }
            }
            grid.entry((c.x, c.y, c.z)).or_default().push(id);
        }
        let c = self.centroid().coords;
        let m: Matrix3<f64> = p.iter().map(|q| (q.coords - c) * (q.coords - c).transpose()).sum();
        let mut e: Vec<f64> = m.symmetric_eigenvalues().iter().copied().collect();
        e.sort_by(f64::total_cmp);
        if e[1].is_nan() || e[1] <= 1e-12 * e[2] {
            return Err(TargetError::Collinear);
        }
        let condition = if e[0] > 0.0 { (e[2] / e[0]).sqrt() } else { f64::INFINITY };
        if condition.is_nan() || condition > MAX_TARGET_CONDITION {
            return Err(TargetError::Coplanar { condition, limit: MAX_TARGET_CONDITION });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degenerate_targets_are_refused() {
        assert!(LedTarget::tetrahedron(0.1).validate().is_ok());
        let square = |z: f64| {
            LedTarget::from_points(vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(0.1, 0.0, 0.0),
                Point3::new(0.1, 0.1, z),
                Point3::new(0.0, 0.1, 0.0),
            ])
        };
        assert!(matches!(square(0.0).validate(), Err(TargetError::Coplanar { .. })));
        assert!(square(0.05).validate().is_ok());
        let line =
            LedTarget::from_points((0..4).map(|i| Point3::new(0.1 * f64::from(i), 0.0, 0.0)).collect());
        assert_eq!(line.validate(), Err(TargetError::Collinear));
        let mut p = LedTarget::tetrahedron(0.1).points_in_object().to_vec();
        p.push(p[2] + Vector3::new(1e-8, 0.0, 0.0));
        assert_eq!(LedTarget::from_points(p).validate(), Err(TargetError::Duplicate { first: 2, second: 4 }));
        assert_eq!(
            LedTarget::from_points(vec![Point3::origin(); 3]).validate(),
            Err(TargetError::TooFew { count: 3 })
        );
        // Finite but beyond what the log's millimetres and the moments can hold.
        assert!(LedTarget::tetrahedron(1e4).validate().is_ok());
        assert!(matches!(LedTarget::tetrahedron(1e5).validate(), Err(TargetError::OutOfRange { id: 0, .. })));
    }

    #[test]
    fn tetrahedron_is_regular_and_centred() {
        let t = LedTarget::tetrahedron(0.1);
        assert!(t.centroid().coords.norm() < 1e-16);
        let p = t.points_in_object();
        for i in 0..4 {
            for j in (i + 1)..4 {
                assert!(((p[i] - p[j]).norm() - 0.1).abs() < 1e-15);
            }
        }
    }
}
