//! No heap allocation per frame on the estimator and filter hot paths, and a long log smoothed
//! in bounded memory: a counting global allocator (its own test binary with a single test, so
//! no other test's allocations interfere).

// A `GlobalAlloc` implementation is `unsafe` by definition; this one only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, PoseEstimator, PoseFilter, Situation, Timestamp,
    nalgebra::Point2,
};
use pbvs_estimators::{CvKalman, FeatureEkf, LmInit, LmPnp, Posit};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator; it only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        PEAK.fetch_max(live, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// The most heap `f` holds at once beyond what was live before it (bytes).
fn peak_during<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let r = f();
    (r, PEAK.load(Ordering::Relaxed) - before)
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn frames() -> Vec<Observation> {
    let k = PinholeIntrinsics::default();
    let c_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    (0..20u64)
        .map(|i| {
            let wobble = 0.3 * ((i as f64) * 1.7).sin();
            let points = LedTarget::default()
                .points_in_object()
                .iter()
                .enumerate()
                .map(|(id, p)| {
                    let uv = k.project(&(c_from_o * p)).unwrap();
                    LedPoint {
                        id: Some(id as u32),
                        uv: Point2::new(uv.x + wobble, uv.y - wobble * (id as f64 - 1.5)),
                    }
                })
                .collect();
            Observation { stamp: Timestamp(i * 80_000_000), points, ground_truth_c_from_o: None }
        })
        .collect()
}

fn allocations_during(mut f: impl FnMut()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    f();
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// One test, so that nothing else allocates while it measures.
#[test]
fn allocation() {
    estimators_and_filters_allocate_nothing_per_frame();
    a_long_log_is_smoothed_in_bounded_memory();
}

fn estimators_and_filters_allocate_nothing_per_frame() {
    // The counter sees allocations at all (so a zero below means something).
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
    let frames = frames();
    let k = PinholeIntrinsics::default();
    let mut estimators: Vec<Box<dyn PoseEstimator>> = vec![
        Box::new(Posit::new(k, LedTarget::default())),
        Box::new(LmPnp::new(k, LedTarget::default())),
        Box::new(LmPnp::new(k, LedTarget::default()).init(LmInit::Previous)),
        Box::new(FeatureEkf::new(k, LedTarget::default())),
        Box::new(FeatureEkf::iekf(k, LedTarget::default())),
        Box::new(FeatureEkf::ukf(k, LedTarget::default())),
    ];
    for e in &mut estimators {
        e.estimate(&frames[0]).unwrap(); // buffers grow on the first frame
        let n = allocations_during(|| {
            for f in &frames[1..] {
                e.estimate(f).unwrap();
            }
        });
        assert_eq!(n, 0, "{} allocated {n} times in {} frames", e.name(), frames.len() - 1);
    }
    let mut lm = LmPnp::new(k, LedTarget::default()).pixel_noise_std_px(Some(0.3));
    let estimates: Vec<_> = frames.iter().map(|f| lm.estimate(f).unwrap()).collect();
    let mut filter = CvKalman::new();
    filter.update(&estimates[0]).unwrap();
    let n = allocations_during(|| {
        for e in &estimates[1..] {
            filter.update(e).unwrap();
        }
    });
    assert_eq!(n, 0, "cv-kalman allocated {n} times");
}

/// A servo run of `n` frames at 0.5 px: its images and commanded twists.
fn servo_log(n: usize) -> (Vec<Observation>, Vec<pbvs_core::Twist>) {
    let mut s = pbvs_lab::Scenario::experiment_2();
    s.sensor.noise_px = 0.5;
    s.sensor.seed = 9;
    s.iterations = n;
    let mut frames = Vec::with_capacity(n);
    let mut twists = Vec::with_capacity(n);
    s.build().unwrap().run_streaming(s.stop_rule(), |step| {
        frames.push(step.observation);
        twists.push(step.twist);
        std::ops::ControlFlow::Continue(())
    });
    (frames, twists)
}

fn a_long_log_is_smoothed_in_bounded_memory() {
    // The whole-log solver holds ~15 KB a frame (normal equations, factor, states): a 400k-frame
    // log needed 6 GB and aborted. In windows, only the prepared frames and the result grow with
    // the log (well under 2 KB a frame); the solver's share is one window's.
    let smoother = || pbvs_smoother::Smoother::new(PinholeIntrinsics::default(), LedTarget::default());
    // Both long enough to hold full 2400-frame windows, so only the per-frame data differ.
    let (short, long) = (servo_log(5000), servo_log(13000));
    let per_frame = |whole: bool| {
        let run = |log: &(Vec<Observation>, Vec<pbvs_core::Twist>)| {
            let s = if whole { smoother().window_frames(usize::MAX / 4) } else { smoother() };
            let (t, peak) = peak_during(|| s.smooth(&log.0, Some(&log.1)).unwrap());
            assert_eq!(t.windows, if whole { 1 } else { log.0.len().div_ceil(2000) });
            peak
        };
        (run(&long) as f64 - run(&short) as f64) / 8000.0
    };
    let (windowed, whole) = (per_frame(false), per_frame(true));
    assert!(windowed < 2048.0, "windowed: {windowed:.0} bytes per extra frame");
    assert!(whole > 4.0 * windowed, "whole-log {whole:.0} vs windowed {windowed:.0} bytes per frame");
}
