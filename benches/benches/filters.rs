//! Pose filters — "filter latency" in both senses:
//! * compute time per update (criterion), for the passthrough and the CV Kalman filter, and the
//!   EKF's per-frame cost for comparison (see `estimators` for the EKF at larger N);
//! * the lag each filter adds behind the truth on a constant-velocity approach (printed first, as
//!   a table: it is a property of the filter, not a timing).

use std::hint::black_box;

use criterion::Criterion;
use pbvs_benches::{FAR, observe};
use pbvs_core::{
    LedTarget, PinholeIntrinsics, PoseEstimate, PoseEstimator, PoseFilter, Situation, Timestamp, Twist,
    nalgebra::Vector3,
};
use pbvs_estimators::{CvKalman, FeatureEkf, LmPnp, Passthrough};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// An estimator and the filter after it.
type Pipeline = (Box<dyn PoseEstimator>, Box<dyn PoseFilter>);
/// Builds a fresh [`Pipeline`] per seed.
type MakePipeline = Box<dyn Fn() -> Pipeline>;

const SIGMA: f64 = 0.5;
const DT: f64 = 0.08;

/// Lag (ms) of `estimate → filter` behind the truth while the camera approaches the target along
/// its axis from 1.5 m: `Σ(Z_est − Z_true) / Σ v` over frames 20–79 of 80, 20 seeds (after the
/// start-up transient). Negative means ahead of the truth. `decay` is the speed's exponential decay
/// rate (1/s): 0 for a constant-velocity approach, 0.5 for the servo's own profile `v = v₀e^{−Kt}`.
fn lag_ms(make: &dyn Fn() -> Pipeline, decay: f64) -> f64 {
    let t = LedTarget::default();
    let (mut offset, mut travelled) = (0.0, 0.0);
    for seed in 0..20 {
        let (mut estimator, mut filter) = make();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut c_from_o = Situation::new(0.02, -0.01, 1.5, 5.0, 10.0, 0.0).to_pose();
        for frame in 0..80u64 {
            let speed = 0.1 * (-decay * frame as f64 * DT).exp();
            let u = Twist::new(Vector3::new(0.0, 0.0, speed), Vector3::zeros());
            let mut obs = observe(&t, &c_from_o, SIGMA, &mut rng);
            obs.stamp = Timestamp(frame * 80_000_000);
            let est = estimator.estimate(&obs).expect("estimate");
            let out = filter.update(&est).expect("filter");
            if frame >= 20 {
                offset += out.c_from_o.translation.z - c_from_o.translation.z;
                travelled += speed;
            }
            estimator.apply_camera_motion(&u, obs.stamp, DT);
            filter.apply_camera_motion(&u, obs.stamp, DT);
            c_from_o = u.scaled(-1.0).exp(DT) * c_from_o;
        }
    }
    offset / travelled * 1e3
}

fn lag_table() {
    let k = PinholeIntrinsics::default();
    let t = LedTarget::default();
    let lm = move || {
        Box::new(LmPnp::new(k, LedTarget::default()).pixel_noise_std_px(Some(SIGMA)))
            as Box<dyn PoseEstimator>
    };
    let rows: Vec<(&str, MakePipeline)> = vec![
        ("lm + none", Box::new(move || (lm(), Box::new(Passthrough::default()) as Box<dyn PoseFilter>))),
        (
            "lm + cv-kalman (control input)",
            Box::new(move || (lm(), Box::new(CvKalman::new()) as Box<dyn PoseFilter>)),
        ),
        (
            "lm + cv-kalman (no control input)",
            Box::new(move || {
                (lm(), Box::new(CvKalman::new().use_control_input(false)) as Box<dyn PoseFilter>)
            }),
        ),
        ("ekf (control input) + none", {
            let t = t.clone();
            Box::new(move || {
                (
                    Box::new(FeatureEkf::new(k, t.clone()).pixel_std_px(SIGMA)) as Box<dyn PoseEstimator>,
                    Box::new(Passthrough::default()) as Box<dyn PoseFilter>,
                )
            })
        }),
        ("ekf (no control input) + none", {
            let t = t.clone();
            Box::new(move || {
                (
                    Box::new(FeatureEkf::new(k, t.clone()).pixel_std_px(SIGMA).use_control_input(false))
                        as Box<dyn PoseEstimator>,
                    Box::new(Passthrough::default()) as Box<dyn PoseFilter>,
                )
            })
        }),
    ];
    println!(
        "\nlag behind the truth on an approach from 1.5 m, σ = 0.5 px, 20 seeds (ms; negative = ahead):"
    );
    println!("  {:<36} {:>14} {:>22}", "estimator + filter", "v = 0.1 m/s", "v = 0.1·e^(−0.5 t) m/s");
    for (name, make) in &rows {
        println!("  {name:<36} {:>14.1} {:>22.1}", lag_ms(make.as_ref(), 0.0), lag_ms(make.as_ref(), 0.5));
    }
    println!();
}

fn updates(c: &mut Criterion) {
    let mut g = c.benchmark_group("filter_update");
    let truth = FAR.to_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut lm =
        LmPnp::new(PinholeIntrinsics::default(), LedTarget::default()).pixel_noise_std_px(Some(SIGMA));
    let measurements: Vec<PoseEstimate> = (0..256)
        .map(|i| {
            let mut e = lm.estimate(&observe(&LedTarget::default(), &truth, SIGMA, &mut rng)).unwrap();
            e.stamp = Timestamp(i * 80_000_000);
            e
        })
        .collect();
    let mut filters: Vec<(&str, Box<dyn PoseFilter>)> =
        vec![("none", Box::new(Passthrough::default())), ("cv-kalman", Box::new(CvKalman::new()))];
    for (name, filter) in &mut filters {
        let mut frame = 0u64;
        g.bench_function(*name, |b| {
            b.iter(|| {
                frame += 1;
                let mut m = measurements[(frame % 256) as usize].clone();
                m.stamp = Timestamp(frame * 80_000_000);
                filter.update(black_box(&m)).unwrap()
            })
        });
    }
    g.finish();
}

fn main() {
    lag_table();
    let mut c = Criterion::default().configure_from_args();
    updates(&mut c);
    c.final_summary();
}
