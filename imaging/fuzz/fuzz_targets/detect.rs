//! Any bytes as an image: the first two bytes its width and height (1–64 px), the third its bit
//! depth (8, 12 or 16), the fourth the settings (fit or centroid, a threshold), then predictions
//! for tracking, then the pixels (repeated to fill the image). `detect` and `track` give blobs
//! inside the image with finite centres, or a typed error; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pbvs_core::nalgebra::Point2;
use pbvs_imaging::{DetectorConfig, GrayImage, LedDetector, Threshold};

fuzz_target!(|data: &[u8]| {
    let [w, h, depth, settings, rest @ ..] = data else { return };
    let (w, h) = (u32::from(*w % 64) + 1, u32::from(*h % 64) + 1);
    let bits = [8u8, 12, 16][usize::from(*depth % 3)];
    let max = (1u32 << bits) - 1;
    let (predictions, pixels) = rest.split_at(rest.len().min(8));
    let n = (w * h) as usize;
    let data: Vec<u16> = if pixels.is_empty() {
        vec![0; n]
    } else {
        (0..n)
            .map(|i| {
                let lo = pixels[(2 * i) % pixels.len()];
                let hi = pixels[(2 * i + 1) % pixels.len()];
                ((u32::from(hi) << 8 | u32::from(lo)) % (max + 1)) as u16
            })
            .collect()
    };
    let image = GrayImage::from_pixels(w, h, bits, data).expect("values within the depth");
    let config = DetectorConfig {
        refine: settings & 1 == 0,
        threshold: if settings & 2 == 0 {
            Threshold::Auto { k_sigma: 1.0 + f64::from(settings >> 4) }
        } else {
            Threshold::Fixed { dn: f64::from(u32::from(settings >> 2) * max / 64) }
        },
        ..DetectorConfig::default()
    };
    let Ok(mut detector) = LedDetector::new(config) else { return };
    let predicted: Vec<Point2<f64>> = predictions
        .chunks(2)
        .map(|p| Point2::new(f64::from(p[0]) * f64::from(w) / 200.0 - 5.0, f64::from(*p.last().unwrap()) * f64::from(h) / 200.0 - 5.0))
        .collect();
    let inside = |d: &pbvs_imaging::Detection| {
        for b in &d.blobs {
            let (u, v) = (b.uv_px.x, b.uv_px.y);
            assert!(
                (0.0..=f64::from(w)).contains(&u) && (0.0..=f64::from(h)).contains(&v),
                "a blob at ({u}, {v}) in a {w} × {h} image"
            );
        }
    };
    if let Ok(d) = detector.detect(&image) {
        inside(&d);
    }
    if let Ok(d) = detector.track(&image, &predicted) {
        inside(&d);
    }
});
