//! The forward-motion study: its verdict names the same mechanism for two base seeds, the
//! physics it rests on holds (geometry alone makes experiment 2's start noisier in depth), and
//! every sentence of the report is backed by the typed result it is rendered from.

use pbvs_lab::experiments::forward_motion::{Level, Mechanism, Options, Quantity, run};

#[test]
fn the_verdict_is_stable_across_base_seeds() {
    let study = |seed| {
        run(
            &Options { seeds: 200, base_seed: seed, iterations: 40, threads: 2, level: Level::Points },
            |_, _| {},
        )
    };
    let (a, b) = (study(1), study(2));
    assert_eq!(a.rows.len(), Mechanism::ALL.len() * Quantity::ALL.len());
    assert_eq!(a.verdict.reproducing, Some(Mechanism::SmearNoise), "{}", a.verdict.text());
    assert_eq!(
        a.verdict.reproducing,
        b.verdict.reproducing,
        "{}\n---\n{}",
        a.verdict.text(),
        b.verdict.text()
    );
    // Pixel noise alone: experiment 2 starts at 1.2 m, so its early depth noise is higher.
    let floor_z = &a.rows[0];
    assert_eq!((floor_z.mechanism, floor_z.quantity), (Mechanism::PixelNoise, Quantity::Z));
    assert!(floor_z.ratio.low > 1.0, "{floor_z:?}");
    assert!(a.verdict.geometric.0.above_one());
    // Same seed, any thread count: the same numbers.
    let one = run(
        &Options { seeds: 20, base_seed: 5, iterations: 40, threads: 1, ..Options::default() },
        |_, _| {},
    );
    let two = run(
        &Options { seeds: 20, base_seed: 5, iterations: 40, threads: 2, ..Options::default() },
        |_, _| {},
    );
    assert_eq!(one.rows, two.rows);
}

#[test]
fn each_sentence_rests_on_a_number_it_checked() {
    let study = run(
        &Options { seeds: 200, base_seed: 1, iterations: 40, threads: 2, ..Options::default() },
        |_, _| {},
    );
    let v = &study.verdict;
    let text = v.text();
    // The plain-smear sentence appears exactly when its excess interval contains 1 in Z and y.
    let plain = v.finding(Mechanism::PlainSmear).unwrap();
    assert_eq!(text.contains("A plain smear"), plain.neutral(), "{text}");
    // The explanation names the peak speeds and depths it measured, which say what it claims:
    // the fastest turn is at the start, and experiment 2 starts further away.
    let [(w1, k1), (w2, k2)] = v.motion.peak_angular;
    assert!(k1 < 5 && k2 < 5 && w1 > 10.0 && w2 > 10.0, "{:?}", v.motion);
    assert!(v.motion.start_depth_m[1] > v.motion.start_depth_m[0]);
    assert!(text.contains(&format!("{w1:.1}°/s")), "{text}");
    // A reproducing mechanism is above geometry in both quantities; a neutral one is listed as such.
    let best = v.finding(v.reproducing.unwrap()).unwrap();
    assert!(best.excess_z.low > 1.0 && best.excess_y.low > 1.0, "{best:?}");
    for f in &v.findings {
        if f.neutral() {
            assert!(text.contains(f.mechanism.name()), "{} missing from {text}", f.mechanism.name());
        }
    }
}

/// The image-level study: rendered images and the detector, each physical mechanism alone. Its
/// floor (a constant photon budget) gives the geometric ratio; the fading photon budget raises
/// it; a 40 ms exposure with that budget — an LED of fixed intensity seen as the paper's camera
/// saw it — raises it most, by more than the two alone multiply to; and the report says so with
/// the image speeds and ratios it measured.
#[test]
fn the_image_level_study_measures_each_mechanism_from_physics() {
    let study =
        run(&Options { seeds: 80, base_seed: 3, iterations: 40, threads: 2, level: Level::Image }, |_, _| {});
    assert_eq!(study.rows.len(), Mechanism::IMAGE.len() * Quantity::ALL.len());
    let v = &study.verdict;
    assert_eq!(v.floor, Mechanism::ImageFloor);
    let text = v.text();
    assert!(text.contains("the image floor alone"), "{text}");
    let budget = v.finding(Mechanism::PhotonBudget).unwrap();
    assert!(budget.excess_z.above_one(), "{budget:?}");
    let (smear, both) =
        (v.finding(Mechanism::ImageSmear).unwrap(), v.finding(Mechanism::SmearBudget).unwrap());
    assert!(both.above_geometry(), "{both:?}");
    assert!(both.excess_z.low > smear.excess_z.value * budget.excess_z.value, "{both:?}");
    assert!(text.contains("The two compound") && text.contains(&both.excess_z.text()), "{text}");
    // The smear sentence states the image speeds it measured: the LEDs move fastest at the
    // window's start, in both experiments.
    for &(start, mean) in &v.motion.image_speed_px_s {
        assert!(start > mean && mean > 0.0, "{:?}", v.motion);
        assert!(text.contains(&format!("{start:.0} px/s")), "{text}");
    }
    for f in &v.findings {
        if f.below_geometry() {
            assert!(text.contains("Below geometry") && text.contains(f.mechanism.name()), "{text}");
        }
    }
    // The detector's centroid noise from physics: with the electrons falling as 1/Z², a static
    // LED's noise grows with its distance; a 12 px streak (40 ms at 300 px/s) multiplies it
    // along the motion, at every distance.
    let cell = |depth: f64, exposure: f64, speed: f64| {
        study
            .centroid
            .iter()
            .find(|r| r.depth_m == depth && r.exposure_ms == exposure && r.speed_px_s == speed)
            .unwrap_or_else(|| panic!("no cell {depth} m, {exposure} ms, {speed} px/s"))
    };
    let still: Vec<f64> = [0.5, 0.85, 1.2].iter().map(|&d| cell(d, 1.0, 0.0).along_px).collect();
    assert!(still[0] < still[1] && still[1] < still[2], "{still:?}");
    for d in [0.5, 0.85, 1.2] {
        let (s, m) = (cell(d, 1.0, 0.0), cell(d, 40.0, 300.0));
        assert!(m.along_px > 3.0 * s.along_px, "{d} m: {} vs {}", m.along_px, s.along_px);
        assert!((m.smear_px - 12.0).abs() < 1e-9 && (m.electrons / s.electrons - 1.0).abs() < 1e-3);
    }
    // Every configuration's noise is measured (no run lost its LEDs).
    assert!(
        study.rows.iter().all(|r| r.exp1.mean.is_finite() && r.exp2.mean.is_finite() && r.exp1.mean > 0.0)
    );
}
