//! No heap allocation per frame on the estimator and filter hot paths: a counting global
//! allocator (its own test binary, so no other test's allocations interfere).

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

// SAFETY: forwards every call unchanged to the system allocator; it only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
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

#[test]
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
