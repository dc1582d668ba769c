//! A constant-velocity state on SE(3), shared by the pose filter and the feature EKF.
//!
//! ```text
//! state      T = c_from_o,  w = [v; ω]  (camera-frame left twist of the target's own motion)
//! error      T = exp(δ)·T̂,  w = ŵ + δw,   12-vector [δρ; δφ; δv; δω]      (no Euler angles)
//! predict    T⁻ = exp(−U·Δ) · exp(ŵ·Δ) · T̂          U: commanded camera twist (control input),
//!            one stretch of constant U at a time between the two stamps (`TwistHistory`)
//!            F  = | A   Δ·A |,   A = Ad(exp(−U·Δ)·exp(ŵ·Δ))
//!                 | 0    I  |
//!            P⁻ = F P Fᵀ + Q(Δ)   (white acceleration: `pbvs_core::ProcessNoise`)
//! correct    T = exp(δ̂[0..6])·T⁻,  w = ŵ + δ̂[6..12]
//! ```
//! A static target seen by a camera moving with `U` has `ŵ = 0`; without the control input the
//! velocity states must carry the camera's motion instead (`ŵ = −U`), with the lag that implies.

use pbvs_core::{
    Pose, ProcessNoise, Timestamp, Twist, TwistHistory, adjoint,
    nalgebra::{Matrix6, SVector, Vector6},
    twist_from_vector,
};

pub(crate) use pbvs_core::Matrix12;
pub(crate) type Vector12 = SVector<f64, 12>;

#[derive(Clone, Debug)]
pub(crate) struct Se3Cv {
    pub c_from_o: Pose,
    pub velocity: Vector6<f64>,
    pub p: Matrix12,
    pub stamp: Timestamp,
}

impl Se3Cv {
    pub fn new(stamp: Timestamp, c_from_o: Pose, pose_cov: &Matrix6<f64>, velocity_std: [f64; 2]) -> Self {
        let mut p = Matrix12::zeros();
        p.fixed_view_mut::<6, 6>(0, 0).copy_from(pose_cov);
        for i in 0..3 {
            p[(6 + i, 6 + i)] = velocity_std[0] * velocity_std[0];
            p[(9 + i, 9 + i)] = velocity_std[1] * velocity_std[1];
        }
        Self { c_from_o, velocity: Vector6::zeros(), p, stamp }
    }

    /// Moves the state to `stamp` along the commanded twists of `history`, one stretch of
    /// constant twist at a time (a delayed image is fused at its own stamp: the twists held
    /// between the two stamps are the ones commanded then, not the latest). A `stamp` at or before
    /// the state's leaves it unchanged.
    pub fn predict(&mut self, stamp: Timestamp, history: &TwistHistory, q: &ProcessNoise) {
        if stamp <= self.stamp {
            return;
        }
        history.for_each_piece(self.stamp, stamp, |u, dt| self.predict_piece(u, dt, q));
        self.stamp = stamp;
    }

    /// Moves the state by `dt` with the camera twist `u` held (the stamp is the caller's).
    fn predict_piece(&mut self, u: &Twist, dt: f64, q: &ProcessNoise) {
        if dt <= 0.0 {
            return;
        }
        let motion = u.scaled(-1.0).exp(dt) * twist_from_vector(&self.velocity).exp(dt);
        self.c_from_o = motion * self.c_from_o;
        let a = adjoint(&motion);
        // P ← F P Fᵀ with F = [[A, ΔA], [0, I]], block-wise: M = [A, ΔA] = A·[I, ΔI]
        let p = &self.p;
        let p_pp = p.fixed_view::<6, 6>(0, 0);
        let p_pv = p.fixed_view::<6, 6>(0, 6);
        let p_vv = p.fixed_view::<6, 6>(6, 6);
        let b_pp = p_pp + (p_pv + p_pv.transpose()) * dt + p_vv * (dt * dt);
        let b_pv = p_pv + p_vv * dt;
        let new_pp = a * b_pp * a.transpose();
        let new_pv = a * b_pv;
        let mut next = Matrix12::zeros();
        next.fixed_view_mut::<6, 6>(0, 0).copy_from(&new_pp);
        next.fixed_view_mut::<6, 6>(0, 6).copy_from(&new_pv);
        next.fixed_view_mut::<6, 6>(6, 0).copy_from(&new_pv.transpose());
        next.fixed_view_mut::<6, 6>(6, 6).copy_from(&p_vv);
        q.add_covariance(dt, &mut next);
        self.p = next;
    }

    /// Applies a correction `δ` (12-vector) and symmetrises `P`.
    pub fn correct(&mut self, delta: &Vector12) {
        let d_pose: Vector6<f64> = delta.fixed_rows::<6>(0).into_owned();
        self.c_from_o = twist_from_vector(&d_pose).exp(1.0) * self.c_from_o;
        self.c_from_o.rotation.renormalize();
        self.velocity += delta.fixed_rows::<6>(6);
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Pose covariance block.
    pub fn pose_covariance(&self) -> Matrix6<f64> {
        self.p.fixed_view::<6, 6>(0, 0).into_owned()
    }

    /// `√(tr Σ_ρ)`: one number for the position uncertainty (m).
    pub fn position_std_m(&self) -> f64 {
        (self.p[(0, 0)] + self.p[(1, 1)] + self.p[(2, 2)]).sqrt()
    }

    /// The rate of `c_from_o` including the camera's own motion `u`: `w − U`.
    pub fn relative_rate(&self, u: &Twist) -> Twist {
        twist_from_vector(&(self.velocity - u.to_vector()))
    }
}
