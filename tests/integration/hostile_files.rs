//! Property tests over the files and logs a user hands pbvs: topic maps, target files, and
//! `calibrate` on random but valid logs. Whatever they hold: a value or a typed error, never a
//! panic, never a non-finite result.

use pbvs_calibrate::{CalibrationOptions, Log, calibrate};
use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, Situation, Timestamp, Twist, nalgebra::Point2,
};
use pbvs_lab::import::parse_target_points;
use pbvs_lab::logs::topics_from_toml;
use proptest::prelude::*;

/// The topic map's keys and two it does not have.
fn keys() -> Vec<&'static str> {
    pbvs_lab::logs::TOPIC_MAP_KEYS.iter().copied().chain(["led", "x"]).collect()
}
const TABLES: [&str; 5] = ["topics", "topic", "Topics", "other", "camera"];

/// A TOML document of random tables, keys and values from the vocabulary a topics file uses.
fn toml_document() -> impl Strategy<Value = String> {
    let value = prop_oneof![
        "[a-z/_]{0,12}".prop_map(|s| format!("{s:?}")),
        proptest::collection::vec("[a-z/]{0,6}", 0..3).prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|i| i.to_string()),
        any::<bool>().prop_map(|b| b.to_string()),
    ];
    let line = (0..keys().len(), value).prop_map(|(k, v)| format!("{} = {v}\n", keys()[k]));
    let table = (0..TABLES.len(), proptest::collection::vec(line.clone(), 0..4))
        .prop_map(|(t, lines)| format!("[{}]\n{}", TABLES[t], lines.concat()));
    (proptest::collection::vec(line, 0..2), proptest::collection::vec(table, 0..3))
        .prop_map(|(top, tables)| format!("{}{}", top.concat(), tables.concat()))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, ..ProptestConfig::default() })]

    /// Any text: a map or an error. A map comes only from a `[topics]` table.
    #[test]
    fn topic_maps_parse_or_name_their_error(text in prop_oneof![toml_document(), ".{0,200}"]) {
        if let Ok(map) = topics_from_toml(&text) {
            prop_assert!(text.contains("[topics]"), "a map from {text:?}: {map:?}");
        }
    }

    /// Any CSV-ish text of coordinates (huge, tiny, NaN, missing): a target that validates, or an
    /// error naming the line.
    #[test]
    fn target_files_give_a_valid_target_or_an_error(
        rows in proptest::collection::vec(
            proptest::collection::vec(prop_oneof![any::<f64>().prop_map(|v| v.to_string()), Just(String::new()), "[a-z]{1,3}"], 0..5),
            0..9,
        ),
        header in any::<bool>(),
    ) {
        let mut text = if header { "x_m,y_m,z_m\n".to_owned() } else { String::new() };
        for r in &rows {
            text.push_str(&r.join(","));
            text.push('\n');
        }
        if let Ok(target) = parse_target_points(&text) {
            prop_assert!(target.validate().is_ok(), "{text:?}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// `calibrate` on random but valid logs: the target seen from random poses, random commanded
    /// twists (their motion need not match), random noise, some LEDs missing. A calibration whose
    /// every figure is finite, or a typed error; never a panic.
    #[test]
    fn calibrate_on_random_logs_gives_finite_figures_or_an_error(
        seed in any::<u64>(),
        frames in 10usize..40,
        twist_scale in prop_oneof![Just(0.0), 0.0f64..2.0, Just(1e6)],
        drop_every in 0usize..5,
    ) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
        let mut observations = Vec::new();
        let mut twists = Vec::new();
        for f in 0..frames {
            let pose = Situation::new(
                rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(0.4..1.5),
                rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-180.0..180.0),
            ).to_pose();
            let points = target.points_in_object().iter().enumerate().filter_map(|(j, p)| {
                if drop_every > 0 && (f + j) % (drop_every + 3) == 0 { return None; }
                let uv = k.project(&(pose * p))?;
                Some(LedPoint { id: Some(j as u32), uv: Point2::new(uv.x + rng.random_range(-1.0..1.0), uv.y + rng.random_range(-1.0..1.0)) })
            }).collect::<Vec<_>>();
            let stamp = Timestamp((f as u64 + 1) * 80_000_000);
            observations.push(Observation { stamp, points, ground_truth_c_from_o: None });
            let v = |r: &mut rand_chacha::ChaCha8Rng| r.random_range(-1.0..1.0) * twist_scale;
            twists.push((stamp, Twist::new([v(&mut rng), v(&mut rng), v(&mut rng)].into(), [v(&mut rng), v(&mut rng), v(&mut rng)].into())));
        }
        let logs = [Log { observations: &observations, twists: &twists }];
        if let Ok(c) = calibrate(&logs, k, &target, &CalibrationOptions::default()) {
            prop_assert!(c.time_offset_s.is_finite() && c.pixel_std_px.is_finite() && c.reprojection_rms_px.is_finite());
            prop_assert!(c.leds.iter().all(|p| p.iter().all(|v| v.is_finite())));
            prop_assert!(c.covariance.iter().all(|v| v.is_finite()), "a non-finite covariance");
        }
    }
}
