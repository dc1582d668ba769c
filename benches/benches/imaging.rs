//! The image level: rendering a 768 × 576 frame of the tetrahedron, full-frame detection of its
//! 4 LEDs (8-bit), tracking them in windows around the previous frame's points, and the
//! detector's parts (background estimate, Gaussian-fit refinement).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pbvs_benches::NEAR;
use pbvs_core::{LedTarget, PinholeIntrinsics, nalgebra::Point2};
use pbvs_imaging::{DetectorConfig, LedDetector, RenderConfig, Renderer};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn imaging(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let r = Renderer::new(RenderConfig::default(), k, LedTarget::default()).unwrap();
    let pose = NEAR.to_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let rendered = r.render(&|_| pose, 0.0, &mut rng);
    let truths: Vec<Point2<f64>> = rendered.leds.iter().filter_map(|l| l.uv_px).collect();
    let mut g = c.benchmark_group("imaging");
    g.bench_function("render/768x576", |b| b.iter(|| r.render(&|_| pose, 0.0, &mut rng).image.width()));
    g.bench_function("render_mean/768x576", |b| b.iter(|| r.render_mean(&|_| pose, 0.0).leds.len()));
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    assert_eq!(detector.detect(&rendered.image).unwrap().blobs.len(), 4);
    g.bench_function("detect/full/768x576/4-leds", |b| {
        b.iter(|| detector.detect(black_box(&rendered.image)).unwrap().blobs.len())
    });
    let mut unrefined =
        LedDetector::new(DetectorConfig { refine: false, ..DetectorConfig::default() }).unwrap();
    g.bench_function("detect/full/768x576/4-leds/centroid-only", |b| {
        b.iter(|| unrefined.detect(black_box(&rendered.image)).unwrap().blobs.len())
    });
    g.bench_function("detect/track/4-leds", |b| {
        b.iter(|| detector.track(black_box(&rendered.image), &truths).unwrap().blobs.len())
    });
    unrefined.detect(&rendered.image).unwrap();
    g.bench_function("detect/track/4-leds/centroid-only", |b| {
        b.iter(|| unrefined.track(black_box(&rendered.image), &truths).unwrap().blobs.len())
    });
    g.finish();
}

criterion_group!(benches, imaging);
criterion_main!(benches);
