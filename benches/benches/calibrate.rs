//! Calibration from a servo log (the LED model, the hand-eye; the time offset held, so one solve
//! and its re-weighing at the estimated noise): a 200-frame closed-loop log of a 4-, 50- and
//! 200-LED target, and 1, 5 and 20 such logs of the tetrahedron jointly. The cost is linear in the
//! points: each point touches its own log's pose and LED's coordinates, and each is eliminated on
//! its own (`docs/calibration.md`).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use pbvs_benches::{FAR, NEAR, target};
use pbvs_calibrate::{CalibrationOptions, Log, calibrate};
use pbvs_control::{NonlinearPbvs, ServoLoop, StopRule};
use pbvs_core::{LedTarget, Observation, PinholeIntrinsics, Timestamp, Twist};
use pbvs_estimators::{LmPnp, Passthrough};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The images and the commands (each sent at its image's stamp) of a servo run from the paper's
/// start to its goal, 0.3 px.
fn servo_log(leds: &LedTarget, frames: usize, seed: u64) -> (Vec<Observation>, Vec<(Timestamp, Twist)>) {
    let k = PinholeIntrinsics::default();
    let plant = SimulatedEyeInHand::new(k, leds.clone(), NEAR.to_pose(), ChaCha8Rng::seed_from_u64(seed))
        .noise_std_px(0.3);
    let mut servo = ServoLoop::new(
        plant,
        LmPnp::new(k, leds.clone()),
        Passthrough::default(),
        NonlinearPbvs::new(FAR.to_pose()),
    );
    let run = servo.run(StopRule::iterations(frames));
    run.steps.iter().map(|s| (s.observation.clone(), (s.observation.stamp, s.twist))).unzip()
}

fn calibration(c: &mut Criterion) {
    let mut g = c.benchmark_group("calibrate");
    g.sample_size(10);
    let options = CalibrationOptions { time_offset: false, ..CalibrationOptions::default() };
    for leds in [4, 50, 200] {
        let model = target(leds);
        let (observations, twists) = servo_log(&model, 200, 2);
        let points: usize = observations.iter().map(|o| o.points.len()).sum();
        let log = [Log { observations: &observations, twists: &twists }];
        g.throughput(Throughput::Elements(points as u64));
        g.bench_with_input(BenchmarkId::new("leds", leds), &leds, |b, _| {
            b.iter(|| {
                calibrate(black_box(&log), PinholeIntrinsics::default(), &model, &options).unwrap().iterations
            })
        });
    }
    // logs of one setup calibrated jointly: the tetrahedron, each log from its own seed
    let model = LedTarget::default();
    let runs: Vec<_> = (0..20).map(|seed| servo_log(&model, 200, seed)).collect();
    for logs in [1, 5, 20] {
        let log: Vec<Log<'_>> =
            runs[..logs].iter().map(|(observations, twists)| Log { observations, twists }).collect();
        g.throughput(Throughput::Elements(logs as u64 * 800));
        g.bench_with_input(BenchmarkId::new("logs", logs), &logs, |b, _| {
            b.iter(|| {
                calibrate(black_box(&log), PinholeIntrinsics::default(), &model, &options).unwrap().iterations
            })
        });
    }
    g.finish();
}

criterion_group!(benches, calibration);
criterion_main!(benches);
