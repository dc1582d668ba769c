//! The commanded camera twists and when each took effect: what a latency-aware estimator needs to
//! move a pose from the instant its image was exposed to the instant a command is applied.
//!
//! A robot under velocity control holds each commanded twist `Uᵢ` (camera frame) from its command
//! instant `tᵢ` until the next one. Over a stretch of constant twist `U` of length `h` the camera
//! moves by `exp(U h)` (composed on the right of `w_from_c`), so a static object's pose in the camera
//! moves by the inverse:
//!
//! ```text
//! c(t+h)_from_o = exp(−U h) · c(t)_from_o
//! c(b)_from_c(a) = Π over the stretches of [a, b], latest on the left, of exp(−Uᵢ hᵢ)
//! ```
//!
//! Before the first recorded command the camera is at rest. A command pushed at or before the
//! start of a recorded one supersedes it and everything after it (a re-planned command).

use std::collections::VecDeque;

use nalgebra::Matrix6;

use crate::{Pose, PoseEstimate, Timestamp, Twist, adjoint};

/// The most commands a history keeps, whatever its horizon (12.8 s at 80 ms).
const MAX_ENTRIES: usize = 160;

/// Commanded camera twists with their command instants, the last `horizon` of them.
#[derive(Clone, Debug, PartialEq)]
pub struct TwistHistory {
    entries: VecDeque<(Timestamp, Twist)>,
    horizon_ns: u64,
    max_entries: usize,
}

impl Default for TwistHistory {
    /// A history of the last 2 s (25 periods of 80 ms; the longest latency a sensor model accepts
    /// is 1 s).
    fn default() -> Self {
        Self::new(2.0)
    }
}

impl TwistHistory {
    /// An empty history that keeps what it needs to reach `horizon_s` back from its last command
    /// (and at most 160 commands).
    #[must_use]
    pub fn new(horizon_s: f64) -> Self {
        Self {
            entries: VecDeque::new(),
            horizon_ns: Timestamp::from_secs(horizon_s).0,
            max_entries: MAX_ENTRIES,
        }
    }

    /// A history that forgets nothing: a whole log's commands, for replaying it.
    #[must_use]
    pub fn unbounded() -> Self {
        Self { entries: VecDeque::new(), horizon_ns: u64::MAX, max_entries: usize::MAX }
    }

    /// The equivalent constant twist of the motion between `from` and `to` (`from < to`): the
    /// twist `ū` with `exp(ū·(to − from))` the camera's displacement over the interval
    /// (`c(from)_from_c(to)`), the one constant twist a model with one twist per interval must use.
    /// Zero for an empty interval.
    #[must_use]
    pub fn mean_twist(&self, from: Timestamp, to: Timestamp) -> Twist {
        if to <= from {
            return Twist::zero();
        }
        // One stretch: its own twist, exactly (no round trip through exp and log).
        if self.entries.get(self.first_after(from)).is_none_or(|(start, _)| *start >= to) {
            return self.twist_at(from);
        }
        let dt = (to.0 - from.0) as f64 * 1e-9;
        Twist::log(&self.camera_motion(from, to).inverse()).scaled(1.0 / dt)
    }

    /// Records that the camera moves with `camera_twist` from `start` until the next command. A
    /// `start` at or before a recorded command's replaces that command and the ones after it.
    pub fn push(&mut self, start: Timestamp, camera_twist: Twist) {
        while self.entries.back().is_some_and(|(t, _)| *t >= start) {
            self.entries.pop_back();
        }
        self.entries.push_back((start, camera_twist));
        // The oldest command is kept while the second one starts within the horizon: it covers the
        // horizon's beginning.
        let oldest_needed = start.0.saturating_sub(self.horizon_ns);
        while self.entries.len() > self.max_entries
            || self.entries.get(1).is_some_and(|(t, _)| t.0 <= oldest_needed)
        {
            self.entries.pop_front();
        }
    }

    /// Forgets every command.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// The index of the first command that starts after `t` (the commands are in time order: a
    /// binary search, so a whole log's history is searched in O(log n)).
    fn first_after(&self, t: Timestamp) -> usize {
        self.entries.partition_point(|(start, _)| *start <= t)
    }

    /// The twist held at `t` (zero before the first command).
    #[must_use]
    pub fn twist_at(&self, t: Timestamp) -> Twist {
        match self.first_after(t) {
            0 => Twist::zero(),
            i => self.entries[i - 1].1,
        }
    }

    /// Calls `piece(twist, seconds)` for each stretch of constant twist between `from` and `to`
    /// (`from ≤ to`), in time order; nothing when `to ≤ from`. Stretches before the first command
    /// have the zero twist.
    pub fn for_each_piece(&self, from: Timestamp, to: Timestamp, mut piece: impl FnMut(&Twist, f64)) {
        if to <= from {
            return;
        }
        let mut t = from;
        let mut held = self.twist_at(from);
        let later = self.entries.range(self.first_after(from)..);
        for (start, twist) in later.take_while(|(start, _)| *start < to) {
            piece(&held, (start.0 - t.0) as f64 * 1e-9);
            t = *start;
            held = *twist;
        }
        piece(&held, (to.0 - t.0) as f64 * 1e-9);
    }

    /// How the camera moved between `from` and `to`, as the map of a static object's pose:
    /// `c(to)_from_c(from)`, so that `c(to)_from_o = motion · c(from)_from_o`. For `to < from` it is
    /// the inverse of the forward motion.
    #[must_use]
    pub fn camera_motion(&self, from: Timestamp, to: Timestamp) -> Pose {
        if to < from {
            return self.camera_motion(to, from).inverse();
        }
        let mut motion = Pose::identity();
        self.for_each_piece(from, to, |u, h| {
            if h > 0.0 && *u != Twist::zero() {
                motion = u.scaled(-1.0).exp(h) * motion;
            }
        });
        motion
    }

    /// `estimate` moved from its own stamp to `to` along the commanded motion, for a static
    /// object: the pose by [`TwistHistory::camera_motion`], the covariance of its left perturbation
    /// by the motion's adjoint (`Σ' = Ad Σ Adᵀ`, exact for the commanded motion; the robot's
    /// execution error over the interval is not added). Its stamp becomes `to`; its rate, when it
    /// has one, is the rate at `to` with the twist then held.
    #[must_use]
    pub fn propagate(&self, estimate: &PoseEstimate, to: Timestamp) -> PoseEstimate {
        if to == estimate.stamp {
            return estimate.clone();
        }
        let motion = self.camera_motion(estimate.stamp, to);
        let a: Matrix6<f64> = adjoint(&motion);
        let mut out = estimate.clone();
        out.c_from_o = motion * estimate.c_from_o;
        out.c_from_o.rotation.renormalize();
        out.covariance = estimate.covariance.map(|c| a * c * a.transpose());
        out.c_from_o_rate = estimate.c_from_o_rate.map(|rate| {
            // The rate is w − U(t): the object's own part, moved into the new camera frame, minus
            // the twist held at `to`.
            let own = rate.to_vector() + self.twist_at(estimate.stamp).to_vector();
            crate::twist_from_vector(&(a * own - self.twist_at(to).to_vector()))
        });
        out.stamp = to;
        out
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    fn ms(t: u64) -> Timestamp {
        Timestamp(t * 1_000_000)
    }

    fn u1() -> Twist {
        Twist::new(Vector3::new(0.05, -0.02, 0.2), Vector3::new(0.1, 0.35, -0.2))
    }

    fn u2() -> Twist {
        Twist::new(Vector3::new(-0.1, 0.03, 0.0), Vector3::new(0.0, -0.2, 0.3))
    }

    #[test]
    fn pieces_split_at_the_command_instants() {
        let mut h = TwistHistory::default();
        h.push(ms(80), u1());
        h.push(ms(160), u2());
        let mut pieces = Vec::new();
        h.for_each_piece(ms(40), ms(200), |u, dt| pieces.push((*u, dt)));
        assert_eq!(pieces.len(), 3);
        assert_eq!(pieces[0].0, Twist::zero(), "at rest before the first command");
        assert_eq!((pieces[1].0, pieces[2].0), (u1(), u2()));
        let lengths: Vec<f64> = pieces.iter().map(|p| p.1).collect();
        assert!(
            (lengths[0] - 0.04).abs() < 1e-15
                && (lengths[1] - 0.08).abs() < 1e-15
                && (lengths[2] - 0.04).abs() < 1e-15
        );
        h.for_each_piece(ms(200), ms(100), |_, _| panic!("no piece backwards"));
    }

    #[test]
    fn the_motion_composes_and_inverts() {
        let mut h = TwistHistory::default();
        h.push(ms(0), u1());
        h.push(ms(80), u2());
        let whole = h.camera_motion(ms(20), ms(150));
        let parts = h.camera_motion(ms(80), ms(150)) * h.camera_motion(ms(20), ms(80));
        assert!((whole.to_homogeneous() - parts.to_homogeneous()).amax() < 1e-14);
        let explicit = u2().scaled(-1.0).exp(0.07) * u1().scaled(-1.0).exp(0.06);
        assert!((whole.to_homogeneous() - explicit.to_homogeneous()).amax() < 1e-14);
        let back = h.camera_motion(ms(150), ms(20));
        assert!(((back * whole).to_homogeneous() - Pose::identity().to_homogeneous()).amax() < 1e-14);
    }

    #[test]
    fn a_new_command_supersedes_later_ones_and_the_horizon_prunes() {
        let mut h = TwistHistory::new(0.2);
        h.push(ms(0), u1());
        h.push(ms(80), u2());
        h.push(ms(80), u1());
        assert_eq!(h.twist_at(ms(100)), u1(), "re-planned at the same instant");
        for k in 2..100 {
            h.push(ms(80 * k), u2());
        }
        assert!(h.entries.len() <= 5, "{} kept", h.entries.len());
        assert_eq!(h.twist_at(ms(80 * 99 - 200)), u2(), "the horizon is still covered");
    }

    #[test]
    fn the_mean_twist_reproduces_the_piecewise_motion() {
        let mut h = TwistHistory::unbounded();
        h.push(ms(0), u1());
        h.push(ms(20), u2());
        let mean = h.mean_twist(ms(0), ms(80));
        let motion = h.camera_motion(ms(0), ms(80));
        assert!(((mean.scaled(-1.0).exp(0.08)).to_homogeneous() - motion.to_homogeneous()).amax() < 1e-12);
        assert_eq!(h.mean_twist(ms(40), ms(40)), Twist::zero());
        let held = h.mean_twist(ms(30), ms(70));
        assert!((held.to_vector() - u2().to_vector()).amax() < 1e-12, "one stretch: its own twist");
    }

    /// The propagated covariance is the covariance of the propagated perturbation: a perturbed
    /// pose `exp(δ)·T` moves to `M·exp(δ)·T = exp(Ad(M)δ)·M·T`.
    #[test]
    fn the_covariance_moves_with_the_adjoint() {
        let mut h = TwistHistory::default();
        h.push(ms(0), u1());
        let c_from_o = Pose::from_parts(
            nalgebra::Translation3::new(0.1, -0.05, 0.8),
            nalgebra::UnitQuaternion::from_euler_angles(0.2, -0.1, 0.3),
        );
        let e = PoseEstimate {
            covariance: Some(Matrix6::identity() * 1e-6),
            ..PoseEstimate::from_pose(ms(0), c_from_o)
        };
        let out = h.propagate(&e, ms(60));
        let m = h.camera_motion(ms(0), ms(60));
        let delta = crate::twist_from_vector(&nalgebra::Vector6::new(1e-6, -2e-6, 3e-6, 1e-6, 2e-6, -1e-6));
        let moved = m * delta.exp(1.0) * c_from_o;
        let predicted = crate::twist_from_vector(&(adjoint(&m) * delta.to_vector())).exp(1.0) * out.c_from_o;
        assert!((moved.to_homogeneous() - predicted.to_homogeneous()).amax() < 1e-15);
        assert_eq!(out.stamp, ms(60));
        let a = adjoint(&m);
        assert!((out.covariance.unwrap() - a * a.transpose() * 1e-6).amax() < 1e-18);
    }
}
