//! The batch smoother over a whole closed-loop log (experiment 1, POSIT + the non-linear law,
//! 0.5 px), 200 and 2000 frames: the time `pbvs evaluate` spends building its reference.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use pbvs_benches::{FAR, NEAR};
use pbvs_control::{NonlinearPbvs, ServoLoop, StopRule};
use pbvs_core::{LedTarget, Observation, PinholeIntrinsics, Twist};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::SimulatedEyeInHand;
use pbvs_smoother::Smoother;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn episode(frames: usize) -> (Vec<Observation>, Vec<Twist>) {
    let k = PinholeIntrinsics::default();
    let plant =
        SimulatedEyeInHand::new(k, LedTarget::default(), NEAR.to_pose(), ChaCha8Rng::seed_from_u64(1))
            .noise_std_px(0.5);
    let mut servo = ServoLoop::new(
        plant,
        Posit::new(k, LedTarget::default()),
        Passthrough::default(),
        NonlinearPbvs::new(FAR.to_pose()),
    );
    let run = servo.run(StopRule::iterations(frames));
    run.steps.iter().map(|s| (s.observation.clone(), s.twist)).unzip()
}

fn smoother(c: &mut Criterion) {
    let mut g = c.benchmark_group("smoother");
    g.sample_size(10);
    for frames in [200, 2000] {
        let (obs, twists) = episode(frames);
        let s = Smoother::new(PinholeIntrinsics::default(), LedTarget::default());
        g.throughput(Throughput::Elements(frames as u64));
        g.bench_with_input(BenchmarkId::new("smooth", frames), &frames, |b, _| {
            b.iter(|| s.smooth(black_box(&obs), Some(&twists)).unwrap().iterations)
        });
    }
    g.finish();
}

criterion_group!(benches, smoother);
criterion_main!(benches);
