//! Each controller's command, and one whole servo-loop step.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pbvs_benches::{FAR, NEAR};
use pbvs_control::{NonlinearPbvs, PdBaseline, ServoLoop, ThetaUPbvs};
use pbvs_core::{Controller, LedTarget, PinholeIntrinsics, PoseEstimate, Timestamp};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
    // observe (0.5 px noise) → POSIT → passthrough → non-linear law → SE(3) step, recorded.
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

criterion_group!(benches, controllers, loop_step);
criterion_main!(benches);
