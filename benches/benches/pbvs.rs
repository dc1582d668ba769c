//! Criterion benches: POSIT per frame, each controller's command, one servo-loop step.
//!
//! Inputs are built once, from fixed seeds, outside `b.iter`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pbvs_control::{NonlinearPbvs, PdBaseline, ServoLoop, ThetaUPbvs};
use pbvs_core::{
    Controller, LedPoint, LedTarget, Observation, PinholeIntrinsics, PoseEstimate, PoseEstimator, Situation,
    Timestamp,
};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const NEAR: Situation = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0);
const FAR: Situation = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0);

fn observation(s: Situation) -> Observation {
    let k = PinholeIntrinsics::default();
    let c_from_o = s.to_pose();
    let points = LedTarget::default()
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| LedPoint { id: id as u32, uv: k.project(&(c_from_o * p)).unwrap() })
        .collect();
    Observation { points, ..Default::default() }
}

fn posit(c: &mut Criterion) {
    let mut g = c.benchmark_group("posit");
    for (name, s) in [("0.5m", NEAR), ("1.2m", FAR)] {
        let obs = observation(s);
        let mut posit = Posit::new(PinholeIntrinsics::default(), LedTarget::default());
        g.bench_function(name, |b| b.iter(|| posit.estimate(black_box(&obs)).unwrap()));
    }
    g.finish();
}

fn controllers(c: &mut Criterion) {
    let cd_from_o = FAR.to_pose();
    let est = PoseEstimate::from_pose(Timestamp(0), NEAR.to_pose());
    let mut g = c.benchmark_group("command");
    let mut laws: Vec<(&str, Box<dyn Controller>)> = vec![
        ("nonlinear", Box::new(NonlinearPbvs::new(cd_from_o))),
        ("theta-u", Box::new(ThetaUPbvs::new(cd_from_o))),
        ("pd", Box::new(PdBaseline::new(cd_from_o))),
    ];
    for (name, law) in &mut laws {
        g.bench_function(*name, |b| b.iter(|| law.command(black_box(&est), 0.08).unwrap()));
    }
    g.finish();
}

fn loop_step(c: &mut Criterion) {
    // observe → POSIT → passthrough → non-linear law → SE(3) step, with 0.5 px noise.
    let intrinsics = PinholeIntrinsics::default();
    let plant = SimulatedEyeInHand::new(
        intrinsics,
        LedTarget::default(),
        NEAR.to_pose(),
        ChaCha8Rng::seed_from_u64(1),
    )
    .noise_std_px(0.5);
    let mut servo = ServoLoop::new(
        plant,
        Posit::new(intrinsics, LedTarget::default()),
        Passthrough::default(),
        NonlinearPbvs::new(FAR.to_pose()),
    );
    // Converge first so every timed step sees the same near-goal situation.
    let mut k = 0;
    for _ in 0..400 {
        servo.step(k).unwrap();
        k += 1;
    }
    c.bench_function("loop_step/posit+nonlinear", |b| {
        b.iter(|| {
            k += 1;
            servo.step(black_box(k)).unwrap()
        })
    });
}

criterion_group!(benches, posit, controllers, loop_step);
criterion_main!(benches);
