//! A transform tree from a log (`tf2_msgs/TFMessage` on `/tf` and `/tf_static`, a pose topic):
//! what ground truth is looked up in, by frame names.
//!
//! Each edge `parent → child` holds `parent_from_child` samples in time order, or one static
//! transform. A lookup of `a_from_b` at time `t` walks the tree from `a` to `b` (the path found
//! once, by breadth-first search over edges in either direction), interpolating each dynamic
//! edge between the samples around `t` (linear in translation, slerp in rotation) when they are
//! at most [`MAX_INTERPOLATION_GAP_NS`] apart, and taking a sample within
//! [`MAX_INTERPOLATION_GAP_NS`] / 2 at either end. Nothing is extrapolated further: outside its
//! samples a lookup gives `None`, and that frame has no truth.

use std::collections::{BTreeMap, VecDeque};

use pbvs_core::{Pose, nalgebra::Translation3};

/// Samples further apart than this (100 ms) are not interpolated between.
pub const MAX_INTERPOLATION_GAP_NS: u64 = 100_000_000;

#[derive(Clone, Debug, Default)]
struct Edge {
    /// `(stamp ns, parent_from_child)`, sorted by stamp.
    samples: Vec<(u64, Pose)>,
    fixed: Option<Pose>,
}

impl Edge {
    fn at(&self, t: u64) -> Option<Pose> {
        if let Some(p) = self.fixed {
            return Some(p);
        }
        let s = &self.samples;
        let i = s.partition_point(|(ts, _)| *ts < t);
        if let Some((ts, p)) = s.get(i)
            && *ts == t
        {
            return Some(*p);
        }
        match (i.checked_sub(1).map(|j| s[j]), s.get(i).copied()) {
            (Some((t0, p0)), Some((t1, p1))) if t1 - t0 <= MAX_INTERPOLATION_GAP_NS => {
                let a = (t - t0) as f64 / (t1 - t0) as f64;
                let tr = p0.translation.vector.lerp(&p1.translation.vector, a);
                let rot = p0.rotation.try_slerp(&p1.rotation, a, 1e-12).unwrap_or(if a < 0.5 {
                    p0.rotation
                } else {
                    p1.rotation
                });
                Some(Pose::from_parts(Translation3::from(tr), rot))
            }
            (Some((t0, p0)), _) if t - t0 <= MAX_INTERPOLATION_GAP_NS / 2 => Some(p0),
            (_, Some((t1, p1))) if t1 - t <= MAX_INTERPOLATION_GAP_NS / 2 => Some(p1),
            _ => None,
        }
    }
}

/// The transform tree.
#[derive(Clone, Debug, Default)]
pub struct TransformTree {
    edges: BTreeMap<(String, String), Edge>,
}

impl TransformTree {
    /// Adds a sample of `parent_from_child` at `stamp` (or a static transform: `stamp = None`).
    pub fn insert(&mut self, parent: &str, child: &str, stamp: Option<u64>, parent_from_child: Pose) {
        let edge = self.edges.entry((parent.to_owned(), child.to_owned())).or_default();
        match stamp {
            None => edge.fixed = Some(parent_from_child),
            Some(t) => edge.samples.push((t, parent_from_child)),
        }
    }

    /// Sorts every edge's samples by stamp (stably: of two samples at one stamp, a lookup at that
    /// stamp takes the first logged).
    pub fn finish(&mut self) {
        for e in self.edges.values_mut() {
            if !e.samples.is_sorted_by_key(|(t, _)| *t) {
                e.samples.sort_by_key(|(t, _)| *t);
            }
        }
    }

    /// Whether the tree knows `frame`.
    #[must_use]
    pub fn has_frame(&self, frame: &str) -> bool {
        self.edges.keys().any(|(p, c)| p == frame || c == frame)
    }

    /// Every frame named, sorted.
    #[must_use]
    pub fn frames(&self) -> Vec<String> {
        let mut f: Vec<String> = self.edges.keys().flat_map(|(p, c)| [p.clone(), c.clone()]).collect();
        f.sort();
        f.dedup();
        f
    }

    /// The path from `a` to `b`: each step an edge key and whether it is walked child → parent.
    #[must_use]
    pub fn path(&self, a: &str, b: &str) -> Option<Path> {
        if a == b {
            return Some(Path { steps: Vec::new(), rigid: true });
        }
        let mut previous: BTreeMap<&str, (&str, &(String, String), bool)> = BTreeMap::new();
        let mut queue = VecDeque::from([a]);
        while let Some(f) = queue.pop_front() {
            for key in self.edges.keys() {
                let (p, c) = (key.0.as_str(), key.1.as_str());
                let (next, inverse) = if p == f {
                    (c, false)
                } else if c == f {
                    (p, true)
                } else {
                    continue;
                };
                if next == a || previous.contains_key(next) {
                    continue;
                }
                previous.insert(next, (f, key, inverse));
                if next == b {
                    let mut steps = Vec::new();
                    let mut at = b;
                    while at != a {
                        let (from, key, inverse) = previous[at];
                        steps.push((key.clone(), inverse));
                        at = from;
                    }
                    steps.reverse();
                    let rigid = steps.iter().all(|(k, _)| self.edges[k].fixed.is_some());
                    return Some(Path { steps, rigid });
                }
                queue.push_back(next);
            }
        }
        None
    }

    /// `a_from_b` at `t` along `path` (from [`Self::path`]).
    #[must_use]
    pub fn lookup(&self, path: &Path, t: u64) -> Option<Pose> {
        let mut out = Pose::identity();
        for (key, inverse) in &path.steps {
            let p = self.edges.get(key)?.at(t)?;
            out *= if *inverse { p.inverse() } else { p };
        }
        Some(out)
    }
}

/// A route through the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    steps: Vec<((String, String), bool)>,
    /// Every edge on it is static: the two frames are rigidly attached.
    pub rigid: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::nalgebra::{UnitQuaternion, Vector3};

    fn pose(x: f64, yaw: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    #[test]
    fn chains_inverts_and_interpolates() {
        let mut tf = TransformTree::default();
        // world → camera (moving), world → target (static)
        tf.insert("world", "camera", Some(0), pose(0.0, 0.0));
        tf.insert("world", "camera", Some(20_000_000), pose(0.2, 0.2));
        tf.insert("world", "target", None, pose(1.0, 0.0));
        tf.finish();
        let path = tf.path("camera", "target").unwrap();
        assert!(!path.rigid);
        let mid = tf.lookup(&path, 10_000_000).unwrap();
        let expected = pose(0.1, 0.1).inverse() * pose(1.0, 0.0);
        assert!((mid.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!(mid.rotation.angle_to(&expected.rotation) < 1e-12);
        // No extrapolation beyond half the gap.
        assert!(tf.lookup(&path, 20_000_000 + MAX_INTERPOLATION_GAP_NS).is_none());
        assert!(tf.path("camera", "nowhere").is_none());
        assert!(tf.path("world", "target").unwrap().rigid);
    }

    #[test]
    fn samples_too_far_apart_are_not_interpolated() {
        let mut tf = TransformTree::default();
        tf.insert("a", "b", Some(0), pose(0.0, 0.0));
        tf.insert("a", "b", Some(1_000_000_000), pose(1.0, 0.0));
        tf.finish();
        let path = tf.path("a", "b").unwrap();
        assert!(tf.lookup(&path, 500_000_000).is_none());
        assert!(tf.lookup(&path, 1_000_000_000).is_some());
    }
}
