//! The paper's state vector `X = (x, y)`.
//!
//! ```text
//! M  = M_o · M_pt⁻¹ = cd_from_o · (c_from_o)⁻¹ = cd_from_c = | R  x |
//!                                                            | 0  1 |
//! [y]× = (Rᵀ − R)/2,   y = sin θ · u   (paper: R = exp(−[θu]×); with R = exp(+[θ u_R]×), y = −sin θ u_R)
//! cos θ = (tr R − 1)/2
//! ```

use nalgebra::{Matrix3, Vector3, Vector6};

use crate::{Pose, geometry::vee};

/// The state `X = (x, y)` of the seed paper, with the rotation it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PbvsState {
    /// Position of the camera in the desired camera frame, `t(cd_from_c)` (m).
    pub x: Vector3<f64>,
    /// Orientation feature `vee((Rᵀ − R)/2)`, `‖y‖ = sin θ` (dimensionless).
    pub y: Vector3<f64>,
    /// `R = R(cd_from_c)`.
    pub rotation: Matrix3<f64>,
}

impl PbvsState {
    /// The state of a camera pose in the desired frame.
    #[must_use]
    pub fn from_cd_from_c(cd_from_c: &Pose) -> Self {
        let rotation = *cd_from_c.rotation.to_rotation_matrix().matrix();
        Self { x: cd_from_c.translation.vector, y: vee(&((rotation.transpose() - rotation) * 0.5)), rotation }
    }

    /// The state from the desired and the current object poses: `M = cd_from_o · c_from_o⁻¹`.
    #[must_use]
    pub fn from_poses(cd_from_o: &Pose, c_from_o: &Pose) -> Self {
        Self::from_cd_from_c(&(cd_from_o * c_from_o.inverse()))
    }

    /// `cos θ = (tr R − 1)/2`, clamped to `[−1, 1]`.
    #[must_use]
    pub fn cos_theta(&self) -> f64 {
        ((self.rotation.trace() - 1.0) * 0.5).clamp(-1.0, 1.0)
    }

    /// `X` as a 6-vector `[x; y]`.
    #[must_use]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(self.x.x, self.x.y, self.x.z, self.y.x, self.y.y, self.y.z)
    }
}
