//! Estimators per frame: POSIT, LM PnP (cold and warm), the feature EKF (predict + update), at the
//! 4-LED tetrahedron and at N = 16, 64, 256 points; and the Rust peers on the same pixels:
//! `sqpnp_simple` (SQPnP) and `kornia-3d` (EPnP, EPnP + LM refinement), with `--features peers`;
//! the correspondence search for identical LEDs; coplanar POSIT.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use pbvs_benches::{FAR, NEAR, observe, random_poses, target};
use pbvs_core::{
    LedTarget, Observation, PinholeIntrinsics, PoseEstimator, Situation, Timestamp, nalgebra::Point3,
};
use pbvs_estimators::{CoplanarPosit, FeatureEkf, LedMatcher, LmInit, LmPnp, Posit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SIGMA: f64 = 0.5;

/// 256 noisy frames of the 4-LED target at random poses (0.4–1.5 m, ≤ 40°), σ = 0.5 px.
fn random_frames(n_leds: usize) -> Vec<Observation> {
    let t = target(n_leds);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    random_poses(256, 7).iter().map(|p| observe(&t, p, SIGMA, &mut rng)).collect()
}

fn posit(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let mut g = c.benchmark_group("posit");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (name, s) in [("4/0.5m-noise-free", NEAR), ("4/1.2m-noise-free", FAR)] {
        let obs = observe(&target(4), &s.to_pose(), 0.0, &mut rng);
        let mut posit = Posit::new(k, target(4));
        g.bench_function(name, |b| b.iter(|| posit.estimate(black_box(&obs)).unwrap()));
    }
    for n in [4, 16, 64, 256] {
        let frames = random_frames(n);
        let mut posit = Posit::new(k, target(n));
        let mut i = 0;
        g.bench_with_input(BenchmarkId::new("random-0.5px", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                posit.estimate(black_box(&frames[i]))
            })
        });
    }
    g.finish();
    // Large targets: the cost per frame is linear in the LEDs (pairing included).
    let mut g = c.benchmark_group("posit-large");
    g.sample_size(10);
    for n in [1_000, 10_000, 100_000] {
        let obs = observe(&target(n), &FAR.to_pose(), 0.5, &mut rng);
        let mut posit = Posit::new(k, target(n));
        g.bench_with_input(BenchmarkId::new("1.2m-0.5px", n), &n, |b, _| {
            b.iter(|| posit.estimate(black_box(&obs)))
        });
    }
    g.finish();
}

fn lm(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let mut g = c.benchmark_group("lm");
    for n in [4, 16, 64, 256] {
        let frames = random_frames(n);
        let mut cold = LmPnp::new(k, target(n));
        let mut i = 0;
        g.bench_with_input(BenchmarkId::new("cold-random-0.5px", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                cold.estimate(black_box(&frames[i]))
            })
        });
    }
    // Warm start: the previous frame of a sequence at a fixed pose (the tracking case).
    for n in [4, 16, 64, 256] {
        let t = target(n);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let frames: Vec<_> = (0..256).map(|_| observe(&t, &FAR.to_pose(), SIGMA, &mut rng)).collect();
        let mut warm = LmPnp::new(k, t).init(LmInit::Previous);
        warm.estimate(&frames[0]).unwrap();
        let mut i = 0;
        g.bench_with_input(BenchmarkId::new("warm-1.2m-0.5px", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                warm.estimate(black_box(&frames[i]))
            })
        });
    }
    g.finish();
}

fn ekf(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let mut g = c.benchmark_group("ekf");
    for n in [4, 16, 64, 256] {
        let t = target(n);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let frames: Vec<_> = (0..256).map(|_| observe(&t, &FAR.to_pose(), SIGMA, &mut rng)).collect();
        // the EKF, the iterated EKF and the unscented filter (as the `iekf` and `ukf` estimators
        // build them) on the same frames
        for (name, variant) in [
            ("predict+update-1.2m-0.5px", "ekf"),
            ("iterated/predict+update-1.2m-0.5px", "iekf"),
            ("unscented/predict+update-1.2m-0.5px", "ukf"),
        ] {
            let mut ekf = match variant {
                "iekf" => FeatureEkf::iekf(k, t.clone()),
                "ukf" => FeatureEkf::ukf(k, t.clone()),
                _ => FeatureEkf::new(k, t.clone()),
            }
            .pixel_std_px(SIGMA);
            ekf.estimate(&frames[0]).unwrap();
            let mut frame = 0u64;
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    frame += 1;
                    let mut obs = frames[(frame % 256) as usize].clone();
                    obs.stamp = Timestamp(frame * 80_000_000);
                    ekf.estimate(black_box(&obs))
                })
            });
        }
    }
    g.finish();
}

/// The Rust peers on the same frames (normalised or pixel inputs as each expects, built outside
/// the timed loop).
#[cfg(feature = "peers")]
fn peers(c: &mut Criterion) {
    use kornia_3d::pnp::{EPnP, EPnPParams, LMRefineParams, PnPSolver, refine_pose_lm};
    use kornia_algebra::{Mat3AF32, Vec2F32, Vec3AF32};
    let k = PinholeIntrinsics::default();
    let mut g = c.benchmark_group("peers");
    let kk = Mat3AF32::from_cols_array(&[
        k.fx as f32,
        0.0,
        0.0,
        0.0,
        k.fy as f32,
        0.0,
        k.cx as f32,
        k.cy as f32,
        1.0,
    ]);
    for n in [4, 16, 64, 256] {
        let t = target(n);
        let frames = random_frames(n);
        let model: Vec<(f64, f64, f64)> = t.points_in_object().iter().map(|p| (p.x, p.y, p.z)).collect();
        let normalised: Vec<Vec<(f64, f64)>> = frames
            .iter()
            .map(|f| {
                f.points
                    .iter()
                    .map(|p| {
                        let xy = k.normalise(&p.uv);
                        (xy.x, xy.y)
                    })
                    .collect()
            })
            .collect();
        let world: Vec<Vec3AF32> =
            t.points_in_object().iter().map(|p| Vec3AF32::new(p.x as f32, p.y as f32, p.z as f32)).collect();
        let pixels: Vec<Vec<Vec2F32>> = frames
            .iter()
            .map(|f| f.points.iter().map(|p| Vec2F32::new(p.uv.x as f32, p.uv.y as f32)).collect())
            .collect();
        let mut i = 0;
        g.bench_with_input(BenchmarkId::new("sqpnp_simple", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                sqpnp_simple::sqpnp_solve(black_box(&model), black_box(&normalised[i]))
            })
        });
        let params = EPnPParams::default();
        g.bench_with_input(BenchmarkId::new("kornia-epnp", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                EPnP::solve(black_box(&world), black_box(&pixels[i]), &kk, None, &params)
            })
        });
        let lm_params = LMRefineParams::default();
        g.bench_with_input(BenchmarkId::new("kornia-epnp+lm", n), &n, |b, _| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                EPnP::solve(&world, &pixels[i], &kk, None, &params).and_then(|r| {
                    refine_pose_lm(&world, &pixels[i], &kk, &r.rotation, &r.translation, None, &lm_params)
                })
            })
        });
    }
    g.finish();
}

/// The correspondence search for identical LEDs, and coplanar POSIT.
fn correspondence(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let mut g = c.benchmark_group("correspondence");
    let truth = FAR.to_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut unlabeled = observe(&target(4), &truth, SIGMA, &mut rng);
    unlabeled.points.reverse();
    for p in &mut unlabeled.points {
        p.id = None;
    }
    let mut out = Observation::default();
    let mut with_mirror = LedMatcher::new(k, target(4)).with_prior(truth);
    g.bench_function("tetrahedron/prior+mirror", |b| {
        b.iter(|| with_mirror.assign(black_box(&unlabeled), &mut out))
    });
    let mut plain = LedMatcher::new(k, target(4)).with_prior(truth).report_mirror(false);
    g.bench_function("tetrahedron/prior", |b| b.iter(|| plain.assign(black_box(&unlabeled), &mut out)));
    // No prior: 120 POSIT runs over the assignments of 5 points of an asymmetric target.
    let asymmetric = LedTarget::from_points(vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.12, 0.0, 0.0),
        Point3::new(0.03, 0.08, 0.0),
        Point3::new(0.05, 0.02, 0.09),
        Point3::new(-0.04, 0.06, 0.03),
    ])
    .centred();
    let mut five = observe(&asymmetric, &truth, SIGMA, &mut rng);
    five.points.reverse();
    for p in &mut five.points {
        p.id = None;
    }
    let mut cold = LedMatcher::new(k, asymmetric).report_mirror(false);
    g.bench_function("asymmetric-5/no-prior", |b| b.iter(|| cold.assign(black_box(&five), &mut out)));
    g.finish();

    let square = LedTarget::from_points(vec![
        Point3::new(-0.05, -0.05, 0.0),
        Point3::new(0.05, -0.05, 0.0),
        Point3::new(0.05, 0.05, 0.0),
        Point3::new(-0.05, 0.05, 0.0),
    ]);
    let planar =
        observe(&square, &Situation::new(0.0, 0.0, 1.0, 25.0, -10.0, 5.0).to_pose(), SIGMA, &mut rng);
    let mut coplanar = CoplanarPosit::new(k, square);
    c.bench_function("posit-coplanar/square-1m-0.5px", |b| b.iter(|| coplanar.solve(black_box(&planar))));
}

#[cfg(feature = "peers")]
criterion_group!(benches, posit, lm, ekf, peers, correspondence);
#[cfg(not(feature = "peers"))]
criterion_group!(benches, posit, lm, ekf, correspondence);
criterion_main!(benches);
