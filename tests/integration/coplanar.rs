//! Coplanar POSIT: both poses of a plane, the near-planar and collinear cases reported.

use pbvs_core::{EstimateError, LedTarget, PinholeIntrinsics, PoseEstimator, Situation, nalgebra::Point3};
use pbvs_estimators::{CoplanarPosit, Posit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::support::{observe, pose_error, random_c_from_o};

fn square() -> LedTarget {
    LedTarget::from_points(vec![
        Point3::new(-0.05, -0.05, 0.0),
        Point3::new(0.05, -0.05, 0.0),
        Point3::new(0.05, 0.05, 0.0),
        Point3::new(-0.05, 0.05, 0.0),
        Point3::new(0.0, 0.02, 0.0),
    ])
}

#[test]
fn one_of_the_two_poses_is_exact_on_noise_free_pixels() {
    let k = PinholeIntrinsics::default();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for _ in 0..200 {
        let truth = random_c_from_o(&mut rng, 50.0);
        let obs = observe(&k, &square(), &truth);
        let mut posit = CoplanarPosit::new(k, square());
        let s = posit.solve(&obs).unwrap();
        let (dt, dr) = pose_error(&s.best.c_from_o, &truth);
        assert!(dt < 1e-8 && dr < 1e-8, "best pose off by {dt:e} m {dr:e} rad");
        assert!(s.best.reprojection_rms_px < 1e-6);
        if let Some(alt) = &s.alternative {
            assert!(alt.reprojection_rms_px >= s.best.reprojection_rms_px);
        }
    }
}

#[test]
fn a_fronto_parallel_plane_has_two_nearly_equal_poses() {
    // Users of planar markers see the pose "flip": when the plane nearly faces the camera and
    // looks small, both poses fit almost equally. A 10 cm square at 1.5 m tilted 10°: the other
    // pose is 18° away and fits to 0.28 px (measured), within typical centroid noise.
    let k = PinholeIntrinsics::default();
    let truth = Situation::new(0.0, 0.0, 1.5, 10.0, 0.0, 0.0).to_pose();
    let s = CoplanarPosit::new(k, square()).solve(&observe(&k, &square(), &truth)).unwrap();
    let alt = s.alternative.as_ref().expect("two local minima");
    assert!(alt.reprojection_rms_px < 0.5, "alternative {} px", alt.reprojection_rms_px);
    assert!(pose_error(&alt.c_from_o, &truth).1 > 10f64.to_radians(), "and it is a different pose");
    assert!(s.ambiguity_ratio() < 1e-3);
}

#[test]
fn non_planar_near_planar_and_collinear_targets_are_reported() {
    let k = PinholeIntrinsics::default();
    let truth = Situation::new(0.0, 0.0, 0.8, 10.0, 10.0, 0.0).to_pose();
    // the tetrahedron is not planar: coplanar POSIT refuses it, POSIT takes it
    let tetra = LedTarget::default();
    let obs = observe(&k, &tetra, &truth);
    assert!(matches!(
        CoplanarPosit::new(k, tetra.clone()).estimate(&obs),
        Err(EstimateError::Degenerate { .. })
    ));
    assert!(Posit::new(k, tetra).estimate(&obs).is_ok());
    // 0.5 mm out of plane on a 10 cm square: too flat for POSIT, not flat enough for coplanar POSIT
    let mut points = square().points_in_object().to_vec();
    points[4].z = 5e-4;
    let near = LedTarget::from_points(points);
    let obs = observe(&k, &near, &truth);
    assert!(matches!(Posit::new(k, near.clone()).estimate(&obs), Err(EstimateError::Degenerate { .. })));
    assert!(matches!(CoplanarPosit::new(k, near).estimate(&obs), Err(EstimateError::Degenerate { .. })));
    // collinear
    let line = LedTarget::from_points((0..4).map(|i| Point3::new(0.03 * f64::from(i), 0.0, 0.0)).collect());
    let obs = observe(&k, &line, &truth);
    match CoplanarPosit::new(k, line).estimate(&obs) {
        Err(EstimateError::Degenerate { reason, .. }) => assert!(reason.contains("collinear")),
        other => panic!("expected collinear, got {other:?}"),
    }
}
