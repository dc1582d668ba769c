//! `--sensor image`: the closed loop through rendered images and the LED detector.

use pbvs_lab::{Scenario, SensorKind};

fn image_scenario(n: u8) -> Scenario {
    let mut s = Scenario::experiment(n).unwrap();
    s.sensor.model = SensorKind::Image;
    s.iterations = 200;
    s
}

/// Both experiments servo to the goal through images: the first image's measured state is the
/// true one within the detector's noise, and the run ends within 1 mm and 0.05°.
#[test]
fn the_loop_converges_through_rendered_images() {
    for n in [1, 2] {
        let s = image_scenario(n);
        let run = s.build().unwrap().run(s.stop_rule());
        assert_eq!(pbvs_control::EpisodeSummary::of(&run).estimator_failures, 0, "experiment {n}");
        let first = &run.steps[0];
        let (measured, truth) = (first.estimated_state.unwrap(), first.true_state.unwrap());
        assert!(
            (measured.x - truth.x).norm() < 3e-3,
            "experiment {n}: x(0) {:?} vs {:?}",
            measured.x,
            truth.x
        );
        assert!(
            (measured.y - truth.y).norm() < 3e-3,
            "experiment {n}: y(0) {:?} vs {:?}",
            measured.y,
            truth.y
        );
        let last = run.steps.last().unwrap().true_state.unwrap();
        assert!(last.x.norm() < 1e-3, "experiment {n}: final ‖x‖ {}", last.x.norm());
        assert!(last.y.norm() < (0.05f64).to_radians(), "experiment {n}: final ‖y‖ {}", last.y.norm());
        // Every image gave the four LEDs (the matcher labels all of them).
        assert!(run.steps.iter().all(|st| st.observation.points.len() == 4), "experiment {n}");
        assert!(run.steps.iter().all(|st| st.observation.points.iter().all(|p| p.id.is_none())));
    }
}

#[test]
fn image_settings_are_checked_and_named_and_round_trip_through_toml() {
    let mut s = image_scenario(1);
    s.sensor.noise_px = 0.3;
    let e = s.validate().unwrap_err();
    assert_eq!(e.key, "sensor.noise_px", "{e}");
    let mut s = image_scenario(1);
    s.image.render.optics.f_number = 0.0;
    assert_eq!(s.validate().unwrap_err().key, "image.render.optics.f_number");
    let mut s = image_scenario(1);
    s.image.detector.max_blobs = 0;
    assert_eq!(s.validate().unwrap_err().key, "image.detector.max_blobs");
    let text = "[sensor]\nmodel = \"image\"\n\n[image.render.optics]\npsf_sigma_px = 1.2\n\n[image.render.exposure]\ninterlace_offset_s = 0.02\n";
    let parsed = Scenario::from_toml(text).unwrap();
    assert_eq!(parsed.sensor.model, SensorKind::Image);
    assert_eq!(parsed.image.render.optics.psf_sigma_px, 1.2);
    assert_eq!(parsed.image.render.exposure.interlace_offset_s, Some(0.02));
    let again = Scenario::from_toml(&parsed.to_toml().unwrap()).unwrap();
    assert_eq!(again, parsed);
}

/// `--record` writes the camera images; `pbvs detect` turns them back into points at the
/// detector's accuracy (against the log's truth), for both formats; an image log without LED
/// points is detected by `evaluate` first and scored.
#[test]
fn recorded_images_are_detected_back_and_an_image_only_log_evaluates() {
    use pbvs_datasets::{EpisodeWriter, LogFormat, read_episode};
    use pbvs_lab::{detect::DetectSettings, evaluate, logs, run};

    let dir = std::env::temp_dir().join(format!("pbvs-image-log-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = image_scenario(1);
    s.iterations = 30;
    for format in [LogFormat::Json, LogFormat::Ros2] {
        let recorded = dir.join(format!("run-{}.mcap", format.name()));
        let outputs =
            run::Outputs { record: Some(recorded.clone()), record_format: format, ..run::Outputs::default() };
        run::run(&s, &outputs, &|| false).unwrap();
        let log = read_episode(&std::fs::read(&recorded).unwrap()).unwrap();
        assert_eq!(log.images.len(), 30, "{format:?}");
        let out = dir.join(format!("detected-{}.mcap", format.name()));
        let (_, report) =
            logs::detect(&logs::LogInput::default(), &recorded, &out, format, &DetectSettings::default())
                .unwrap();
        assert_eq!((report.images, report.blobs, report.undecodable), (30, 120, 0), "{report:?}");
        let (median, p95) = report.centroid_error_px.unwrap();
        assert!(median < 0.03 && p95 < 0.1, "centroid error {median} / {p95} px");
        let detected = read_episode(&std::fs::read(&out).unwrap()).unwrap();
        assert!(detected.observations.iter().all(|o| o.points.len() == 4));
        assert_eq!(detected.images.len(), 30, "the images are kept");
        // Searching every image whole finds the same centres as the tracking windows.
        let whole = dir.join(format!("whole-{}.mcap", format.name()));
        let settings = DetectSettings { tracking: false, ..DetectSettings::default() };
        let (_, report) =
            logs::detect(&logs::LogInput::default(), &recorded, &whole, format, &settings).unwrap();
        assert_eq!((report.blobs, report.fell_back), (120, 0), "{report:?}");
        let whole = read_episode(&std::fs::read(&whole).unwrap()).unwrap();
        for (a, b) in detected.observations.iter().zip(&whole.observations) {
            for p in &a.points {
                let nearest = b.points.iter().map(|q| (q.uv - p.uv).norm()).fold(f64::INFINITY, f64::min);
                assert!(nearest < 1e-3, "{nearest} px at {:?}: beyond the fit's step tolerance", a.stamp);
            }
        }
    }
    // Images alone (a camera's log): evaluate detects first, then scores against the smoother.
    let recorded = read_episode(&std::fs::read(dir.join("run-json.mcap")).unwrap()).unwrap();
    let only = dir.join("images-only.mcap");
    {
        let mut w = EpisodeWriter::options().create(std::fs::File::create(&only).unwrap()).unwrap();
        // The scenario metadata gives the identical LEDs' matcher its starting pose.
        for (name, entries) in &recorded.metadata {
            w.write_metadata(name, entries.clone()).unwrap();
        }
        w.write_calibration(&recorded.intrinsics.unwrap(), pbvs_core::Timestamp(0)).unwrap();
        w.write_target(recorded.target.as_ref().unwrap(), pbvs_core::Timestamp(0)).unwrap();
        for image in &recorded.images {
            w.write_image(image.stamp, &image.decode().unwrap()).unwrap();
        }
        for (t, u) in &recorded.twists {
            w.write_twist(*t, u).unwrap();
        }
        w.finish().unwrap();
    }
    let mut warnings = Vec::new();
    let rows =
        evaluate::evaluate_log(&only, &evaluate::Options::default(), &mut warnings, &mut |_| {}).unwrap();
    assert!(warnings.iter().any(|w| w.contains("detected 120 blobs in 30 images")), "{warnings:?}");
    for r in rows.iter().filter(|r| r.estimator != evaluate::SMOOTHER_ROW.0) {
        assert_eq!(
            r.reference,
            evaluate::ReferenceKind::Smoother,
            "{}+{}: {warnings:?}",
            r.estimator,
            r.filter
        );
        assert_eq!(r.estimated, 30, "{}+{}: {:?}", r.estimator, r.filter, r.failures);
    }
}

/// A 12-bit sensor's images keep their depth through a log (a 16-bit PNG with `sBIT` = 12), so
/// `pbvs detect` knows that 4095 is the saturation level and flags the saturated LEDs, for both
/// formats.
#[test]
fn a_12_bit_log_keeps_its_saturation_level() {
    use pbvs_datasets::{LogFormat, read_episode};
    use pbvs_imaging::{DetectorConfig, GrayImage, LedDetector};
    use pbvs_lab::run;

    let dir = std::env::temp_dir().join(format!("pbvs-12-bit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = image_scenario(1);
    s.iterations = 3;
    s.image.render.sensor.bit_depth = 12;
    // The default LEDs saturate the 10,000 e⁻ wells at 0.5 m.
    for format in [LogFormat::Json, LogFormat::Ros2] {
        let path = dir.join(format!("run-{}.mcap", format.name()));
        let outputs =
            run::Outputs { record: Some(path.clone()), record_format: format, ..run::Outputs::default() };
        run::run(&s, &outputs, &|| false).unwrap();
        let log = read_episode(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(log.images.len(), 3);
        let mut detector = LedDetector::new(DetectorConfig::default()).unwrap();
        for logged in &log.images {
            let d = logged.decode().unwrap();
            assert_eq!(d.bit_depth, 12, "{format:?}");
            assert_eq!(d.pixels.iter().max(), Some(&4095), "{format:?}: the LEDs saturate");
            let image = GrayImage::from_pixels(d.width, d.height, d.bit_depth, d.pixels).unwrap();
            let found = detector.detect(&image).unwrap();
            assert_eq!(found.blobs.len(), 4);
            assert!(found.blobs.iter().all(|b| b.saturated), "{format:?}: {:?}", found.blobs);
        }
    }
}

/// Through a lens with distortion, the log says so: `--record` writes the distorted calibration
/// with its already-undistorted points (the `pbvs.points` record), `pbvs detect` undistorts the
/// images' detections and writes the calibration as logged, and detecting that log's images again
/// gives the same points — the calibration still describes the images. Every generation reads
/// back at the detector's accuracy against the truth.
#[test]
fn a_distorted_image_log_detects_the_same_points_twice() {
    use pbvs_core::Distortion;
    use pbvs_datasets::{LogFormat, read_episode};
    use pbvs_lab::{detect::DetectSettings, logs, run};

    let dir = std::env::temp_dir().join(format!("pbvs-distorted-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = image_scenario(1);
    s.iterations = 10;
    s.image.render.optics.distortion = Distortion::plumb_bob(-0.25, 0.08, 0.001, -0.0005, 0.0);
    for format in [LogFormat::Json, LogFormat::Ros2] {
        let name = |stem: &str| dir.join(format!("{stem}-{}.mcap", format.name()));
        let outputs =
            run::Outputs { record: Some(name("run")), record_format: format, ..run::Outputs::default() };
        run::run(&s, &outputs, &|| false).unwrap();
        let recorded = read_episode(&std::fs::read(name("run")).unwrap()).unwrap();
        let calibration = recorded.calibration.as_ref().unwrap();
        assert_eq!(calibration.logged.d, vec![-0.25, 0.08, 0.001, -0.0005, 0.0], "{format:?}");
        let input = logs::LogInput::default();
        // Weighed by the sensor's gain, as the loop's detector was.
        let mut settings = DetectSettings::default();
        settings.detector.gain_dn_per_e = Some(s.image.render.sensor.gain());
        let (_, first) = logs::detect(&input, &name("run"), &name("once"), format, &settings).unwrap();
        let (_, second) = logs::detect(&input, &name("once"), &name("twice"), format, &settings).unwrap();
        for report in [&first, &second] {
            let (median, p95) = report.centroid_error_px.unwrap();
            assert!(median < 0.03 && p95 < 0.1, "{format:?}: centroid error {median} / {p95} px");
        }
        let logs: Vec<_> = ["run", "once", "twice"]
            .iter()
            .map(|stem| read_episode(&std::fs::read(name(stem)).unwrap()).unwrap())
            .collect();
        for log in &logs[1..] {
            assert_eq!(log.calibration.as_ref().unwrap().logged.d, calibration.logged.d, "{format:?}");
        }
        for (k, ((a, b), c)) in
            logs[0].observations.iter().zip(&logs[1].observations).zip(&logs[2].observations).enumerate()
        {
            assert_eq!((a.points.len(), b.points.len(), c.points.len()), (4, 4, 4), "frame {k}");
            for p in &b.points {
                let d = c.points.iter().map(|q| (q.uv - p.uv).norm()).fold(f64::INFINITY, f64::min);
                assert!(d < 1e-3, "{format:?} frame {k}: the second detection moved a point {d} px");
                // The loop's own points (undistorted when it ran) agree with the detections.
                let d = a.points.iter().map(|q| (q.uv - p.uv).norm()).fold(f64::INFINITY, f64::min);
                assert!(d < 1e-3, "{format:?} frame {k}: {d} px from the loop's point");
            }
        }
    }
}

/// An image of another size than the calibration's is not the calibrated camera's: `pbvs detect`
/// counts it as undecodable with the typed size error (its frame keeps no points), instead of
/// mapping its LEDs through the wrong model.
#[test]
fn an_image_of_the_wrong_size_for_the_calibration_is_refused() {
    use pbvs_datasets::{EpisodeWriter, LogFormat, image::DecodedImage};
    use pbvs_lab::{detect::DetectSettings, logs};

    let dir = std::env::temp_dir().join(format!("pbvs-wrong-size-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("wrong.mcap");
    {
        let mut w = EpisodeWriter::options().create(std::fs::File::create(&path).unwrap()).unwrap();
        let k = pbvs_core::PinholeIntrinsics::default();
        assert!(k.image_size.is_some_and(|s| (s.width, s.height) == (768, 576)));
        w.write_calibration(&k, pbvs_core::Timestamp(0)).unwrap();
        w.write_target(&pbvs_core::LedTarget::default(), pbvs_core::Timestamp(0)).unwrap();
        for i in 0..3u64 {
            let image = DecodedImage { width: 64, height: 48, bit_depth: 8, pixels: vec![5; 64 * 48] };
            w.write_image(pbvs_core::Timestamp(i * 80_000_000), &image).unwrap();
        }
        w.finish().unwrap();
    }
    let (log, report) = logs::detect(
        &logs::LogInput::default(),
        &path,
        &dir.join("points.mcap"),
        LogFormat::Json,
        &DetectSettings::default(),
    )
    .unwrap();
    assert_eq!((report.images, report.undecodable), (0, 3), "{report:?}");
    let e = report.first_error.unwrap();
    assert!(e.contains("64 × 48") && e.contains("768 × 576"), "{e}");
    assert!(log.episode.observations.iter().all(|o| o.points.is_empty()));
}
