//! The renderer against closed-form physics, the detector against the renderer's truth and the
//! Cramér–Rao bound, and every bad input as a typed error.

use pbvs_core::{
    Distortion, LedTarget, PinholeIntrinsics, Pose, Timestamp,
    nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3},
};
use pbvs_imaging::{
    DetectorConfig, GrayImage, ImageError, LedDetector, Mode, RenderConfig, RenderError, Renderer,
    crb::{Spot, centroid_crb},
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn one_led() -> LedTarget {
    LedTarget::from_points(vec![Point3::origin()])
}

fn at(x: f64, y: f64, z: f64) -> Pose {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

fn mean_and_variance(image: &[f64], width: usize) -> ((f64, f64), (f64, f64)) {
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (i, &v) in image.iter().enumerate() {
        let (x, y) = ((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
        s += v;
        sx += v * x;
        sy += v * y;
    }
    let (mx, my) = (sx / s, sy / s);
    let (mut vx, mut vy) = (0.0, 0.0);
    for (i, &v) in image.iter().enumerate() {
        let (x, y) = ((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
        vx += v * (x - mx) * (x - mx);
        vy += v * (y - my) * (y - my);
    }
    ((mx, my), (vx / s, vy / s))
}

#[test]
fn electrons_follow_the_inverse_square_law_and_the_closed_form() {
    let k = PinholeIntrinsics::centred(800.0, 128, 128);
    let config = RenderConfig::default();
    let r = Renderer::new(config.clone(), k, one_led()).unwrap();
    // On the optical axis, facing the camera: rate = I·A·QE/Z², every cosine 1.
    let a = std::f64::consts::PI * (0.008 / 4.0_f64).powi(2) / 4.0;
    for z in [0.5, 1.2] {
        let expected =
            config.emitter.intensity_photons_per_s_sr * a * config.sensor.quantum_efficiency / (z * z);
        let rate = r.electron_rate(&at(0.0, 0.0, z), 0);
        assert!((rate / expected - 1.0).abs() < 1e-12, "{rate} vs {expected}");
        // The rendered image holds all of it (the window reaches 5 σ + 1 px).
        let mean = r.render_mean(&|_| at(0.0, 0.0, z), 0.0);
        let total: f64 = mean.signal_e.iter().sum();
        let exposure = rate * config.exposure.duration_s;
        assert!((total / exposure - 1.0).abs() < 1e-6, "{total} vs {exposure}");
        assert!((mean.leds[0].electrons / exposure - 1.0).abs() < 1e-12);
    }
    let ratio = r.electron_rate(&at(0.0, 0.0, 0.5), 0) / r.electron_rate(&at(0.0, 0.0, 1.2), 0);
    assert!((ratio - (1.2f64 / 0.5).powi(2)).abs() < 1e-9, "{ratio}");
    // Off axis: the emitter's cos^m θ and the aperture's cos α, both closed form.
    let mut lambertian = config.clone();
    lambertian.emitter.pattern_exponent = 3.0;
    let r3 = Renderer::new(lambertian, k, one_led()).unwrap();
    let p = at(0.1, 0.0, 0.8);
    let d = 0.1f64.hypot(0.8);
    let cos = 0.8 / d;
    let expected = config.emitter.intensity_photons_per_s_sr * cos.powi(3) * a * cos * 0.5 / (d * d);
    assert!((r3.electron_rate(&p, 0) / expected - 1.0).abs() < 1e-12);
    // Facing away: no light.
    let away = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.8),
        UnitQuaternion::from_euler_angles(0.0, 3.0, 0.0),
    );
    assert_eq!(r.electron_rate(&away, 0), 0.0);
}

#[test]
fn the_spot_has_the_psf_s_width_plus_the_pixel_s_and_defocus_follows_the_thin_lens() {
    let k = PinholeIntrinsics::centred(800.0, 96, 96);
    let mut config = RenderConfig::default();
    config.optics.psf_sigma_px = 1.3;
    let r = Renderer::new(config.clone(), k, one_led()).unwrap();
    let pose = at(0.0011, -0.0007, 1.0);
    let mean = r.render_mean(&|_| pose, 0.0);
    let ((mx, my), (vx, vy)) = mean_and_variance(&mean.signal_e, 96);
    let truth = mean.leds[0].uv_px.unwrap();
    assert!((mx - truth.x).abs() < 1e-6 && (my - truth.y).abs() < 1e-6, "({mx}, {my}) vs {truth}");
    assert!((truth.x - (48.0 + 800.0 * 0.0011)).abs() < 1e-12);
    // Pixel integration adds a pixel's variance, 1/12 (Sheppard).
    for v in [vx, vy] {
        assert!((v - (1.3 * 1.3 + 1.0 / 12.0)).abs() < 1e-4, "{v}");
    }
    // Defocus: blur circle b = (f/N)·f·|Z_f − Z| / (Z·(Z_f − f)) on the sensor, σ² = σ_psf² + (b/4)².
    config.optics.focus_distance_m = Some(0.6);
    let r = Renderer::new(config, k, one_led()).unwrap();
    assert!((r.spot_sigma_px(0.6) - 1.3).abs() < 1e-12);
    let (f, n, pitch) = (0.008, 4.0, 0.008 / 800.0);
    let b = (f / n) * f * (0.6f64 - 1.2).abs() / (1.2 * (0.6 - f)) / pitch;
    assert!((r.spot_sigma_px(1.2) - (1.69 + b * b / 16.0).sqrt()).abs() < 1e-12);
}

#[test]
fn motion_smears_the_spot_uniformly_and_interlaced_fields_see_two_instants() {
    let k = PinholeIntrinsics::centred(800.0, 160, 96);
    let mut config = RenderConfig::default();
    config.optics.psf_sigma_px = 1.0;
    config.exposure.duration_s = 0.02;
    // The target moves along x at 0.5 m/s at 1 m: 8 px in the exposure's 20 ms.
    let moving = |t: f64| at(-0.005 + 0.5 * t, 0.0, 1.0);
    let r = Renderer::new(config.clone(), k, one_led()).unwrap();
    let mean = r.render_mean(&moving, 0.0);
    let ((mx, _), (vx, vy)) = mean_and_variance(&mean.signal_e, 160);
    assert!((mx - 80.0).abs() < 1e-6, "centre {mx}: the exposure's mid point");
    assert!((mean.leds[0].uv_px.unwrap().x - 80.0).abs() < 1e-9);
    let length: f64 = 8.0;
    assert!((vx - (1.0 + 1.0 / 12.0 + length * length / 12.0)).abs() < 0.01, "{vx}");
    assert!((vy - (1.0 + 1.0 / 12.0)).abs() < 1e-4, "{vy}");
    // Interlaced: even rows exposed for 0.1 ms from t = 0 (at −5 mm: 4 px left of the centre),
    // odd rows 10 ms later (5 mm, i.e. 4 px, further).
    config.exposure.duration_s = 1e-4;
    config.exposure.interlace_offset_s = Some(0.01);
    let r = Renderer::new(config, k, one_led()).unwrap();
    let mean = r.render_mean(&moving, 0.0);
    let field = |parity: usize| {
        let rows: Vec<f64> = mean
            .signal_e
            .iter()
            .enumerate()
            .map(|(i, &v)| if (i / 160) % 2 == parity { v } else { 0.0 })
            .collect();
        mean_and_variance(&rows, 160).0.0
    };
    let (even, odd) = (field(0), field(1));
    assert!((even - (80.0 - 4.0 + 0.02)).abs() < 1e-3, "{even}");
    assert!((odd - even - 4.0).abs() < 1e-3, "{odd} − {even}");
}

#[test]
fn the_sensor_adds_shot_and_read_noise_and_saturates() {
    let k = PinholeIntrinsics::centred(800.0, 256, 256);
    let mut config = RenderConfig::default();
    config.sensor.bit_depth = 12;
    config.sensor.background_e = 400.0;
    let r = Renderer::new(config.clone(), k, one_led()).unwrap();
    let far = at(10.0, 0.0, 1.0); // out of view: a flat background frame
    let image = r.render(&|_| far, 0.0, &mut ChaCha8Rng::seed_from_u64(3)).image;
    let v: Vec<f64> = image.pixels().iter().map(|&p| f64::from(p)).collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let s = &config.sensor;
    let g = s.gain();
    let expected_mean = s.dark_level_dn + g * s.background_e;
    let expected_var = g * g * (s.background_e + s.read_noise_e * s.read_noise_e) + 1.0 / 12.0;
    // Four standard errors of the mean of n pixels.
    let tolerance = 4.0 * (expected_var / n).sqrt();
    assert!((mean - expected_mean).abs() < tolerance, "{mean} vs {expected_mean} ± {tolerance}");
    assert!((var / expected_var - 1.0).abs() < 0.02, "{var} vs {expected_var}");
    // A very bright LED saturates at the largest grey level.
    let mut bright = config;
    bright.emitter.intensity_photons_per_s_sr *= 1e3;
    let r = Renderer::new(bright, k, one_led()).unwrap();
    let rendered = r.render(&|_| at(0.0, 0.0, 0.5), 0.0, &mut ChaCha8Rng::seed_from_u64(4));
    assert!(rendered.leds[0].saturated);
    let max = *rendered.image.pixels().iter().max().unwrap();
    assert_eq!(max, s_max_dn(&rendered.image));
}

fn s_max_dn(image: &GrayImage) -> u16 {
    // dark + gain·full well = the largest grey level with the default gain.
    image.max_value()
}

/// A static LED at about half the full well, σ_PSF = 1 px, shot and read noise: the detector's
/// centre over 400 seeds and sub-pixel positions has an RMS error ≤ 0.05 px, |bias| ≤ 0.01 px,
/// and is within 1.5× the Cramér–Rao bound of that spot.
#[test]
fn the_detector_reaches_the_cramer_rao_bound_on_a_static_led() {
    for bits in [8u8, 12] {
        let k = PinholeIntrinsics::centred(800.0, 48, 48);
        let mut config = RenderConfig::default();
        config.optics.psf_sigma_px = 1.0;
        config.sensor.bit_depth = bits;
        let probe = Renderer::new(config.clone(), k, one_led()).unwrap();
        // Half the full well in the brightest pixel of a centred spot (fraction 0.3829² of N).
        let n_half = 0.5 * config.sensor.full_well_e / 0.3829f64.powi(2);
        let rate = probe.electron_rate(&at(0.0, 0.0, 1.0), 0) * config.exposure.duration_s;
        config.emitter.intensity_photons_per_s_sr *= n_half / rate;
        let r = Renderer::new(config.clone(), k, one_led()).unwrap();
        let gain = config.sensor.gain();
        let mut detector =
            LedDetector::new(DetectorConfig { gain_dn_per_e: Some(gain), ..DetectorConfig::default() })
                .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(u64::from(bits));
        let (mut sum, mut sum_sq, mut crb_sq, mut n) = (Point2::new(0.0, 0.0).coords, 0.0, 0.0, 0.0);
        let mut evaluations = 0.0;
        for i in 0..400 {
            // Sub-pixel positions spread over a pixel.
            let (dx, dy) = ((i % 20) as f64 / 20.0, (i / 20) as f64 / 20.0);
            let pose = at(dx / 800.0, dy / 800.0, 1.0);
            let rendered = r.render(&|_| pose, 0.0, &mut rng);
            let truth = rendered.leds[0].uv_px.unwrap();
            let d = detector.detect(&rendered.image).unwrap();
            assert_eq!(d.blobs.len(), 1, "{bits} bits, frame {i}: {:?}", d.blobs);
            let b = d.blobs[0];
            assert!(b.refined && !b.saturated);
            evaluations += f64::from(b.fit_evaluations);
            let e = b.uv_px - truth;
            sum += e;
            sum_sq += e.norm_squared() / 2.0;
            let spot = Spot {
                uv_px: truth,
                electrons: rendered.leds[0].electrons,
                sigma_px: 1.0,
                background_e: config.sensor.background_e,
                read_noise_e: config.sensor.read_noise_e,
                gain_dn_per_e: gain,
            };
            let (su, sv) = centroid_crb(&spot, 5).unwrap();
            crb_sq += (su * su + sv * sv) / 2.0;
            n += 1.0;
        }
        let rms = (sum_sq / n).sqrt();
        let bias = sum / n;
        let crb = (crb_sq / n).sqrt();
        eprintln!(
            "{bits} bits: RMS {rms:.4} px per axis, bias ({:.4}, {:.4}), CRB {crb:.4} px, {:.2} evaluations per fit",
            bias.x,
            bias.y,
            evaluations / n
        );
        assert!(rms <= 0.05, "{bits} bits: RMS {rms}");
        assert!(bias.x.abs() <= 0.01 && bias.y.abs() <= 0.01, "{bits} bits: bias {bias}");
        assert!(rms <= 1.5 * crb, "{bits} bits: RMS {rms} vs CRB {crb}");
    }
}

#[test]
fn the_detector_finds_every_led_the_renderer_drew() {
    let k = PinholeIntrinsics::default();
    let target = LedTarget::tetrahedron(0.1);
    let r = Renderer::new(RenderConfig::default(), k, target.clone()).unwrap();
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for i in 0..40 {
        let z = 0.5 + 0.025 * f64::from(i);
        let pose = Isometry3::from_parts(
            Translation3::new(0.02 * (f64::from(i) * 0.7).sin(), -0.015, z),
            UnitQuaternion::from_euler_angles(0.2 * (f64::from(i) * 0.3).cos(), -0.15, 0.4),
        );
        let rendered = r.render(&|_| pose, 0.0, &mut rng);
        let d = detector.detect(&rendered.image).unwrap();
        let truths: Vec<Point2<f64>> = rendered.leds.iter().filter_map(|l| l.uv_px).collect();
        assert_eq!(d.blobs.len(), truths.len(), "frame {i}: {:?}", d.blobs);
        for t in &truths {
            let nearest = d.blobs.iter().map(|b| (b.uv_px - t).norm()).fold(f64::INFINITY, f64::min);
            assert!(nearest < 0.15, "frame {i}: {nearest} px from {t}");
        }
        // Tracking from the truth finds the same blobs, in the predictions' order.
        let tracked = detector.track(&rendered.image, &truths).unwrap();
        assert_eq!(tracked.mode, Mode::Tracked);
        for (b, t) in tracked.blobs.iter().zip(&truths) {
            assert!((b.uv_px - t).norm() < 0.15);
        }
    }
}

#[test]
fn a_lost_blob_falls_back_to_the_full_frame_and_distortion_is_undone() {
    let k = PinholeIntrinsics::default();
    let target = LedTarget::tetrahedron(0.1);
    let mut config = RenderConfig::default();
    config.optics.distortion = Distortion::plumb_bob(-0.25, 0.08, 0.001, -0.0005, 0.0);
    let r = Renderer::new(config.clone(), k, target.clone()).unwrap();
    let pose = at(0.05, -0.03, 0.6);
    let rendered = r.render(&|_| pose, 0.0, &mut ChaCha8Rng::seed_from_u64(2));
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    let full = detector.detect(&rendered.image).unwrap();
    let wrong = vec![Point2::new(20.0, 20.0); 4];
    let d = detector.track(&rendered.image, &wrong).unwrap();
    assert_eq!(d.mode, Mode::FellBack { lost: 4 });
    assert_eq!(d.blobs, full.blobs);
    // Undistorted, the points are the pinhole projections of the LEDs.
    let obs = d.observation(Timestamp(0), &k, Some(&config.optics.distortion));
    assert_eq!(obs.points.len(), 4);
    for p in target.points_in_object() {
        let ideal = k.project(&(pose * p)).unwrap();
        let nearest = obs.points.iter().map(|q| (q.uv - ideal).norm()).fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.15, "{nearest} px from {ideal}");
        assert!(obs.points.iter().all(|q| q.id.is_none()));
    }
}

/// A fast LED is where the previous image's prediction puts it at the edge of its search
/// window: the window bounds the search for the blob, not the blob, so the centre is that of the
/// whole spot — the full frame's — not that of the part inside the window.
#[test]
fn a_blob_at_the_search_window_s_edge_is_measured_whole() {
    let k = PinholeIntrinsics::default();
    let mut config = RenderConfig::default();
    config.optics.psf_sigma_px = 2.0;
    let r = Renderer::new(config, k, one_led()).unwrap();
    let rendered = r.render(&|_| at(0.0, 0.0, 0.6), 0.0, &mut ChaCha8Rng::seed_from_u64(4));
    let truth = rendered.leds[0].uv_px.unwrap();
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    let full = detector.detect(&rendered.image).unwrap();
    assert_eq!(full.blobs.len(), 1);
    let radius = DetectorConfig::default().search_radius_px;
    for offset in [radius - 0.5, radius + 0.5, radius + 1.5] {
        for direction in [Vector3::x(), -Vector3::y()] {
            let predicted = truth + offset * direction.xy();
            let d = detector.track(&rendered.image, &[predicted]).unwrap();
            assert_eq!(d.mode, Mode::Tracked, "{offset} px off");
            let shift = (d.blobs[0].uv_px - full.blobs[0].uv_px).norm();
            assert!(shift < 1e-3, "{offset} px off along {direction:?}: the centre moved {shift} px");
            assert_eq!(d.blobs[0].area_px, full.blobs[0].area_px);
        }
    }
}

#[test]
fn a_distractor_is_one_more_blob_and_bad_input_is_a_typed_error() {
    let k = PinholeIntrinsics::centred(800.0, 64, 64);
    let mut config = RenderConfig::default();
    config.distractors.push(pbvs_imaging::Distractor { uv_px: [10.0, 12.0], electrons: 2e4, sigma_px: 1.5 });
    let r = Renderer::new(config.clone(), k, one_led()).unwrap();
    let rendered = r.render(&|_| at(0.0, 0.0, 0.8), 0.0, &mut ChaCha8Rng::seed_from_u64(5));
    let d = LedDetector::new(DetectorConfig::default()).unwrap().detect(&rendered.image).unwrap();
    assert_eq!(d.blobs.len(), 2);
    assert!(d.blobs.iter().any(|b| (b.uv_px - Point2::new(10.0, 12.0)).norm() < 0.2));

    assert!(matches!(GrayImage::new(100_000, 100_000, 8), Err(ImageError::TooLarge { .. })));
    assert!(matches!(GrayImage::new(0, 10, 8), Err(ImageError::Empty { .. })));
    assert!(matches!(GrayImage::new(10, 10, 17), Err(ImageError::BitDepth(17))));
    assert!(matches!(
        GrayImage::from_pixels(2, 2, 8, vec![0, 1, 2]),
        Err(ImageError::DataLength { expected: 4, actual: 3 })
    ));
    let e = GrayImage::from_pixels(2, 2, 8, vec![0, 1, 256, 3]).unwrap_err();
    assert_eq!(e.kind(), "value_too_large");
    let mut bad = config.clone();
    bad.optics.f_number = 0.0;
    let err = Renderer::new(bad, k, one_led()).unwrap_err();
    assert!(matches!(err, RenderError::Setting { field: "optics.f_number", .. }), "{err}");
    assert_eq!(
        Renderer::new(config, PinholeIntrinsics::new(800.0, 800.0, 32.0, 32.0), one_led()).unwrap_err(),
        RenderError::NoImageSize
    );
    let zero = DetectorConfig { max_blobs: 0, ..DetectorConfig::default() };
    assert_eq!(LedDetector::new(zero).unwrap_err().kind(), "setting");
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    let image = GrayImage::new(32, 32, 8).unwrap();
    assert_eq!(detector.detect(&image).unwrap().blobs.len(), 0, "a black image has no blob");
    assert_eq!(
        detector.track(&image, &[Point2::new(f64::NAN, 1.0)]).unwrap_err().kind(),
        "non_finite_prediction"
    );
    let _ = Vector3::<f64>::zeros();
}

/// Windowed rendering: the pixels near the LEDs are rendered as in a full frame, the rest is the
/// background's median, and tracking finds the same LEDs.
#[test]
fn windowed_rendering_keeps_what_tracking_sees() {
    let k = PinholeIntrinsics::default();
    let target = LedTarget::tetrahedron(0.1);
    let r = Renderer::new(RenderConfig::default(), k, target).unwrap();
    let pose = at(0.03, 0.01, 0.9);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let full = r.render(&|_| pose, 0.0, &mut rng);
    let windowed = r.render_windows(&|_| pose, 0.0, 20.0, &mut rng);
    assert_eq!(full.leds, windowed.leds);
    let truths: Vec<Point2<f64>> = full.leds.iter().filter_map(|l| l.uv_px).collect();
    let w = k.image_size.unwrap().width as usize;
    let mut outside = std::collections::BTreeSet::new();
    for (i, &v) in windowed.image.pixels().iter().enumerate() {
        let p = Point2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        if truths.iter().all(|t| (p.x - t.x).abs() > 21.0 || (p.y - t.y).abs() > 21.0) {
            outside.insert(v);
        }
    }
    assert_eq!(outside.len(), 1, "one grey level outside the windows: {outside:?}");
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    detector.detect(&full.image).unwrap();
    let d = detector.track(&windowed.image, &truths).unwrap();
    assert_eq!(d.mode, Mode::Tracked);
    for (b, t) in d.blobs.iter().zip(&truths) {
        assert!((b.uv_px - t).norm() < 0.15, "{} px", (b.uv_px - t).norm());
    }
}

/// Gaussian noise of `sigma` DN on a background of `mean`, rounded to an 8-bit image.
fn noise_frame(w: u32, h: u32, mean: f64, sigma: f64, rng: &mut ChaCha8Rng) -> Vec<u16> {
    use rand_distr::{Distribution, Normal};
    let normal = Normal::new(mean, sigma).unwrap();
    (0..w * h).map(|_| normal.sample(rng).round().clamp(0.0, 255.0) as u16).collect()
}

/// Frames with no LED, at noise levels from 1 to 3 DN: the noise estimate is the pixels' standard
/// deviation (rounding included) to 4 % (7 % below 1.5 DN), so the 6σ threshold is 6σ and no frame has a false blob
/// (the rate at 6σ over these 2.2 M pixels is 2e-3). With the integer MAD the threshold was 4σ
/// at 2.2 DN and every such frame had about 20 false blobs.
#[test]
fn the_false_alarm_rate_is_the_threshold_s_at_every_noise_level() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
    let (w, h) = (768, 576);
    for &sigma in &[1.0, 1.5, 1.8, 2.0, 2.2, 2.5, 3.0] {
        let mut false_blobs = 0;
        for frame in 0..5 {
            let mean = 10.0 + 0.25 * f64::from(frame);
            let image = GrayImage::from_pixels(w, h, 8, noise_frame(w, h, mean, sigma, &mut rng)).unwrap();
            let d = detector.detect(&image).unwrap();
            let expected = (sigma * sigma + 1.0 / 12.0_f64).sqrt();
            let tolerance = if sigma >= 1.5 { 0.04 } else { 0.07 };
            assert!(
                (d.noise_dn / expected - 1.0).abs() < tolerance,
                "σ {sigma}: noise {} vs {expected}",
                d.noise_dn
            );
            assert!(
                (d.background_dn - mean).abs() < 0.05,
                "σ {sigma}: background {} vs {mean}",
                d.background_dn
            );
            false_blobs += d.blobs.len();
        }
        assert_eq!(false_blobs, 0, "σ {sigma} DN: false blobs in 5 frames without an LED");
    }
}

/// Random images — noise, faint patches, single hot pixels, bright spots, most of them at the
/// borders, of every size from 1 × 1 — through `detect` and `track`, with and without the fit:
/// never a panic, every blob inside the image, every centre finite. (A faint patch beside a bright
/// pixel at the right edge put the centroid outside the image and the fit's window at a negative
/// size: a panic.)
#[test]
fn random_images_give_blobs_inside_the_image_and_never_panic() {
    use rand::RngExt;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut images, mut blobs) = (0, 0);
    for case in 0..3000 {
        let w = if case % 7 == 0 { rng.random_range(1..6) } else { rng.random_range(6..80) };
        let h = if case % 11 == 0 { rng.random_range(1..6) } else { rng.random_range(6..60) };
        let mean: f64 = rng.random_range(0.0..40.0);
        let sigma: f64 = rng.random_range(0.0..6.0);
        let mut px = noise_frame(w, h, mean, sigma.max(1e-9), &mut rng);
        for _ in 0..rng.random_range(0..6) {
            // a spot, a faint patch or a hot pixel, near a border half the time
            let edge = rng.random_bool(0.5);
            let cx = if edge { [0, w - 1][rng.random_range(0..2)] } else { rng.random_range(0..w) };
            let cy = if edge && rng.random_bool(0.5) {
                [0, h - 1][rng.random_range(0..2)]
            } else {
                rng.random_range(0..h)
            };
            let (peak, radius) = match rng.random_range(0..3) {
                0 => (rng.random_range(50.0..255.0), rng.random_range(0.5..3.0)),
                1 => (rng.random_range(3.0..20.0), rng.random_range(1.0..4.0)),
                _ => (255.0, 0.1),
            };
            for y in 0..h {
                for x in 0..w {
                    let d2 = (f64::from(x) - f64::from(cx)).powi(2) + (f64::from(y) - f64::from(cy)).powi(2);
                    let i = (y * w + x) as usize;
                    let v = f64::from(px[i]) + peak * (-0.5 * d2 / (radius * radius)).exp();
                    px[i] = v.round().clamp(0.0, 255.0) as u16;
                }
            }
        }
        let image = GrayImage::from_pixels(w, h, 8, px).unwrap();
        for refine in [true, false] {
            let mut detector =
                LedDetector::new(DetectorConfig { refine, ..DetectorConfig::default() }).unwrap();
            let full = detector.detect(&image).unwrap();
            let predicted: Vec<Point2<f64>> = (0..3)
                .map(|_| {
                    Point2::new(
                        rng.random_range(-5.0..f64::from(w) + 5.0),
                        rng.random_range(-5.0..f64::from(h) + 5.0),
                    )
                })
                .collect();
            let tracked = detector.track(&image, &predicted).unwrap();
            for b in full.blobs.iter().chain(&tracked.blobs) {
                let (u, v) = (b.uv_px.x, b.uv_px.y);
                assert!(
                    (0.0..=f64::from(w)).contains(&u) && (0.0..=f64::from(h)).contains(&v),
                    "case {case}: a blob at ({u}, {v}) in a {w} × {h} image (refine {refine})"
                );
                blobs += 1;
            }
            images += 1;
        }
    }
    assert!(images == 6000 && blobs > 3000, "{images} images, {blobs} blobs");
}
