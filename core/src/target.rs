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

use nalgebra::{Point3, Vector3};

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
}

#[cfg(test)]
mod tests {
    use super::*;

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
