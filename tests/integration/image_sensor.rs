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
