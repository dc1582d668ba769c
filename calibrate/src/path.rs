//! The commanded motion as a function of continuous time (seconds from the log's first image),
//! so that a time offset can move the images' instants by fractions of a nanosecond and below
//! the log's start.

use pbvs_core::{Pose, Timestamp, Twist};

/// Piecewise-constant commanded twists: `twists[i]` from `starts[i]` until the next start; zero
/// before the first.
#[derive(Clone, Debug, Default)]
pub(crate) struct CommandPath {
    starts: Vec<f64>,
    twists: Vec<Twist>,
}

impl CommandPath {
    /// From a log's `(stamp, twist)` commands, in seconds from `base`. A command at or before an
    /// earlier one's start replaces it (as the loop's history does).
    pub(crate) fn new(commands: &[(Timestamp, Twist)], base: Timestamp) -> Self {
        let mut path = Self::default();
        for (stamp, twist) in commands {
            let t = (i128::from(stamp.0) - i128::from(base.0)) as f64 * 1e-9;
            while path.starts.last().is_some_and(|&s| s >= t) {
                path.starts.pop();
                path.twists.pop();
            }
            path.starts.push(t);
            path.twists.push(*twist);
        }
        path
    }

    /// The twist held at `t`.
    pub(crate) fn twist_at(&self, t: f64) -> Twist {
        match self.starts.partition_point(|&s| s <= t) {
            0 => Twist::zero(),
            i => self.twists[i - 1],
        }
    }

    /// `c′(b)_from_c′(a)` for the commanded motion (`a ≤ b`): the map of a static object's pose,
    /// `c′(b)_from_o = M · c′(a)_from_o`, each stretch of constant twist `U` contributing
    /// `exp(−U·Δ)` on the left.
    pub(crate) fn motion(&self, a: f64, b: f64) -> Pose {
        let mut m = Pose::identity();
        if b <= a {
            return m;
        }
        let mut i = self.starts.partition_point(|&s| s <= a);
        let mut t = a;
        while t < b {
            let end = self.starts.get(i).map_or(b, |&s| s.min(b));
            let twist = if i == 0 { Twist::zero() } else { self.twists[i - 1] };
            if end > t {
                m = twist.scaled(-1.0).exp(end - t) * m;
            }
            t = end;
            i += 1;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::nalgebra::Vector3;

    #[test]
    fn motion_composes_over_pieces() {
        let u1 = Twist::new(Vector3::new(0.1, 0.0, 0.02), Vector3::new(0.0, 0.2, 0.0));
        let u2 = Twist::new(Vector3::new(0.0, -0.05, 0.0), Vector3::new(0.1, 0.0, -0.1));
        let path = CommandPath::new(
            &[(Timestamp(1_000_000_000), u1), (Timestamp(1_080_000_000), u2)],
            Timestamp(1_000_000_000),
        );
        // before the first command the robot is at rest
        assert_eq!(path.motion(-0.5, 0.0), Pose::identity());
        assert_eq!(path.twist_at(-0.01), Twist::zero());
        let whole = path.motion(-0.01, 0.2);
        let split = path.motion(0.05, 0.2) * path.motion(-0.01, 0.05);
        assert!((whole.translation.vector - split.translation.vector).norm() < 1e-15);
        let expected = u2.scaled(-1.0).exp(0.12) * u1.scaled(-1.0).exp(0.08);
        assert!((whole.translation.vector - expected.translation.vector).norm() < 1e-15);
        assert!(whole.rotation.angle_to(&expected.rotation) < 1e-15);
    }
}
