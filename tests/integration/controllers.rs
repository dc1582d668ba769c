//! The control laws: the closed form of A⁻¹, ẏ = AΩ, the singularity policy, saturation, PD.

use pbvs_control::{
    NonlinearPbvs, PdBaseline, ServoLoop, SingularityPolicy, StopReason, StopRule, ThetaUPbvs,
    VelocityLimits, a_inverse, interaction_a,
};
use pbvs_core::{
    ControlError, ControlRegime, Controller, LedTarget, PbvsState, PinholeIntrinsics, Pose, PoseEstimate,
    Situation, Timestamp, Twist,
    nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3},
    vee,
};
use pbvs_estimators::{Passthrough, TruthEstimator};
use pbvs_plants::SimulatedEyeInHand;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::support::arb_rotation;

fn y_of(r: &Matrix3<f64>) -> Vector3<f64> {
    vee(&((r.transpose() - r) * 0.5))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn a_times_a_inverse_is_identity_below_89_degrees(q in arb_rotation(89f64.to_radians())) {
        let r = *q.to_rotation_matrix().matrix();
        let a_inv = a_inverse(&r).unwrap();
        let err = (interaction_a(&r) * a_inv - Matrix3::identity()).amax();
        prop_assert!(err < 1e-12, "|A A⁻¹ − I| = {err:e} at {:.2}°", q.angle().to_degrees());
        let lu = interaction_a(&r).try_inverse().unwrap();
        prop_assert!((lu - a_inv).amax() <= 1e-11 * lu.amax());
    }

    #[test]
    fn y_dot_is_a_omega(q in arb_rotation(3.1), w in proptest::array::uniform3(-1.0..1.0f64)) {
        let r = *q.to_rotation_matrix().matrix();
        let omega = Vector3::from(w);
        let h = 1e-6;
        let turn = |s: f64| *UnitQuaternion::from_scaled_axis(omega * s).to_rotation_matrix().matrix();
        let fd = (y_of(&(r * turn(h))) - y_of(&(r * turn(-h)))) / (2.0 * h);
        let err = (fd - interaction_a(&r) * omega).amax();
        prop_assert!(err < 1e-8, "finite difference vs AΩ: {err:e}");
    }

    #[test]
    fn the_law_linearises_the_loop(q in arb_rotation(85f64.to_radians()), t in proptest::array::uniform3(-0.5..0.5f64)) {
        // Ẋ = B(X)·U = −K·X for the commanded U (K = 0.5), when no limit is active.
        let cd_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
        let cd_from_c = Pose::from_parts(Translation3::from(Vector3::from(t)), q);
        let c_from_o = cd_from_c.inv_mul(&cd_from_o);
        let mut law = NonlinearPbvs::new(cd_from_o)
            .limits(VelocityLimits::unlimited())
            .singularity_policy(SingularityPolicy::Refuse { limit_rad: 89f64.to_radians() });
        let out = law.command(&PoseEstimate::from_pose(Timestamp(0), c_from_o), 0.08).unwrap();
        let state = PbvsState::from_cd_from_c(&cd_from_c);
        let x_dot = state.rotation * out.twist.linear;
        let y_dot = interaction_a(&state.rotation) * out.twist.angular;
        prop_assert!((x_dot + state.x * 0.5).amax() < 1e-12);
        prop_assert!((y_dot + state.y * 0.5).amax() < 1e-9 / state.cos_theta());
        // Ω = k tan θ about the fixed axis
        let theta = q.angle();
        prop_assert!((out.twist.angular.norm() - 0.5 * theta.tan()).abs() < 1e-9 * (1.0 + theta.tan()));
    }
}

fn pure_rotation_run(theta_deg: f64, policy: SingularityPolicy) -> (StopReason, f64) {
    let cd_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    let axis = Vector3::new(1.0, 1.0, 0.0).normalize();
    let cd_from_c = Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(axis * theta_deg.to_radians()),
    );
    let c_from_o = cd_from_c.inv_mul(&cd_from_o);
    let plant = SimulatedEyeInHand::new(
        PinholeIntrinsics::default(),
        LedTarget::default(),
        c_from_o,
        ChaCha8Rng::seed_from_u64(0),
    );
    let law = NonlinearPbvs::new(cd_from_o).singularity_policy(policy);
    let episode =
        ServoLoop::new(plant, TruthEstimator, Passthrough::default(), law).run(StopRule::iterations(600));
    let last = episode.final_true_state.unwrap();
    let final_theta = last.y.norm().atan2(last.cos_theta());
    (episode.stop, final_theta)
}

#[test]
fn large_rotations_converge_with_the_default_policy() {
    // docs/control-law.md, "Near the singularities": the bare law overshoots from 89.5° and converges to the half-turn from
    // anything beyond 90°. With the θu switch every start converges to θ = 0.
    for theta in [60.0, 88.0, 89.5, 91.0, 100.0, 150.0, 179.0, 180.0] {
        let (stop, final_theta) = pure_rotation_run(theta, SingularityPolicy::default());
        assert!(matches!(stop, StopReason::MaxIterations), "{theta}°: {stop:?}");
        assert!(final_theta < 1e-6, "from {theta}° the loop ended at {:.4}°", final_theta.to_degrees());
    }
}

#[test]
fn refuse_policy_errors_and_the_half_turn_is_no_false_zero() {
    // Under Refuse, a 100° start is a typed error, not a silent convergence to the half-turn.
    let (stop, _) = pure_rotation_run(100.0, SingularityPolicy::Refuse { limit_rad: 80f64.to_radians() });
    match stop {
        StopReason::Aborted(pbvs_control::LoopError::Control(ControlError::NearSingularity {
            theta_rad,
            ..
        })) => {
            assert!((theta_rad.to_degrees() - 100.0).abs() < 1e-9)
        }
        other => panic!("expected NearSingularity, got {other:?}"),
    }
    // And at exactly the half-turn, where y = 0 but R ≠ I, the law is not fooled into stopping.
    let cd_from_o = Pose::identity();
    let c_from_o = Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI),
    );
    let out = NonlinearPbvs::new(cd_from_o)
        .command(&PoseEstimate::from_pose(Timestamp(0), c_from_o), 0.08)
        .unwrap();
    assert_eq!(out.regime, ControlRegime::Fallback);
    assert!(out.twist.angular.norm() > 0.1, "a half-turn must command rotation, got {:?}", out.twist);
}

#[test]
fn fallback_speed_is_continuous_at_the_switch() {
    let switch = 80f64.to_radians();
    let speed = |theta: f64| {
        let c_from_o = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(Vector3::y() * theta),
        );
        let mut law = NonlinearPbvs::new(Pose::identity())
            .limits(VelocityLimits::unlimited())
            .singularity_policy(SingularityPolicy::SwitchToThetaU { switch_rad: switch });
        let out = law.command(&PoseEstimate::from_pose(Timestamp(0), c_from_o), 0.08).unwrap();
        (out.twist.angular, out.regime)
    };
    let (below, r1) = speed(switch - 1e-9);
    let (above, r2) = speed(switch + 1e-9);
    assert_eq!((r1, r2), (ControlRegime::Nominal, ControlRegime::Fallback));
    assert!((below - above).norm() < 1e-6 * below.norm(), "{below} vs {above}");
}

#[test]
fn saturation_scales_the_whole_twist() {
    let cd_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    let c_from_o = Situation::new(0.5, -0.3, 3.0, 20.0, 5.0, -10.0).to_pose();
    let est = PoseEstimate::from_pose(Timestamp(0), c_from_o);
    let free = NonlinearPbvs::new(cd_from_o).limits(VelocityLimits::unlimited()).command(&est, 0.08).unwrap();
    let limits = VelocityLimits { max_linear_m_per_s: 0.25, max_angular_rad_per_s: 10.0 };
    let capped = NonlinearPbvs::new(cd_from_o).limits(limits).command(&est, 0.08).unwrap();
    assert!((capped.twist.linear.norm() - 0.25).abs() < 1e-12);
    assert!(capped.saturation_scale < 1.0);
    let expected = free.twist.scaled(capped.saturation_scale);
    assert!((capped.twist.linear - expected.linear).norm() < 1e-15);
    assert!((capped.twist.angular - expected.angular).norm() < 1e-15);
}

#[test]
fn controllers_reject_bad_input() {
    let mut bad = PoseEstimate::from_pose(Timestamp(0), Pose::identity());
    bad.c_from_o.translation.x = f64::NAN;
    let good = PoseEstimate::from_pose(Timestamp(0), Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose());
    let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    let mut laws: Vec<Box<dyn Controller>> = vec![
        Box::new(NonlinearPbvs::new(cd_from_o)),
        Box::new(ThetaUPbvs::new(cd_from_o)),
        Box::new(PdBaseline::new(cd_from_o)),
    ];
    for law in &mut laws {
        assert!(matches!(law.command(&bad, 0.08), Err(ControlError::InvalidInput)), "{}", law.name());
        assert!(matches!(law.command(&good, 0.0), Err(ControlError::InvalidInput)), "{}", law.name());
        assert!(matches!(law.command(&good, f64::NAN), Err(ControlError::InvalidInput)), "{}", law.name());
    }
}

#[test]
fn theta_u_and_nonlinear_share_translation_and_axis() {
    let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    let est = PoseEstimate::from_pose(Timestamp(0), Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose());
    let a = NonlinearPbvs::new(cd_from_o).command(&est, 0.08).unwrap();
    let b = ThetaUPbvs::new(cd_from_o).command(&est, 0.08).unwrap();
    assert!((a.twist.linear - b.twist.linear).norm() < 1e-15);
    assert!(a.twist.angular.normalize().dot(&b.twist.angular.normalize()) > 1.0 - 1e-12);
    // speed k tan θ versus λ θ
    let theta = a.rotation_error_rad;
    assert!((a.twist.angular.norm() / b.twist.angular.norm() - theta.tan() / theta).abs() < 1e-12);
}

#[test]
fn pd_derivative_from_history_and_from_a_rate() {
    let cd_from_o = Situation::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0).to_pose();
    let c0 = Situation::new(0.0, 0.0, 0.6, 0.0, 0.0, 0.0).to_pose();
    // the object approaches along the optical axis at 0.1 m/s (camera-frame twist −0.1 z)
    let rate = Twist::new(Vector3::new(0.0, 0.0, -0.1), Vector3::zeros());
    let c1 = rate.exp(0.08) * c0;
    let p = |kd: f64| PdBaseline::new(cd_from_o).kp(0.5).kd(kd);
    // history: the second command's D term is kd·Δe/Δt
    let mut pd = p(1.0);
    let first = pd.command(&PoseEstimate::from_pose(Timestamp(0), c0), 0.08).unwrap();
    let p_only = p(0.0).command(&PoseEstimate::from_pose(Timestamp(0), c0), 0.08).unwrap();
    assert_eq!(first.twist, p_only.twist, "no derivative at the first step");
    let second = pd.command(&PoseEstimate::from_pose(Timestamp(80_000_000), c1), 0.08).unwrap();
    let p_second = p(0.0).command(&PoseEstimate::from_pose(Timestamp(80_000_000), c1), 0.08).unwrap();
    // e = x = t(cd_from_c): x_z = 1.0 − z_object grows at 0.1 m/s as the object comes closer,
    // so the D term pushes the camera back along −z: v_D = −kd·ẋ = (0, 0, −0.1)
    let d_term = second.twist.linear - p_second.twist.linear;
    assert!((d_term - Vector3::new(0.0, 0.0, -0.1)).norm() < 1e-9, "{d_term}");
    // the same from a filter's rate, without history
    let mut with_rate = PoseEstimate::from_pose(Timestamp(0), c1);
    with_rate.c_from_o_rate = Some(rate);
    let from_rate = p(1.0).command(&with_rate, 0.08).unwrap();
    assert!((from_rate.twist.linear - p_second.twist.linear - Vector3::new(0.0, 0.0, -0.1)).norm() < 1e-7);
}
