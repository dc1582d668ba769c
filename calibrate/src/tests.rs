use super::*;
use pbvs_core::{LedPoint, Situation, nalgebra::UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The models a simulated log is made with.
#[derive(Clone)]
struct Truth {
    leds: Vec<Point3<f64>>,
    k: PinholeIntrinsics,
    e: Pose,
    tau: f64,
    /// `[k1, k2]`
    radial: [f64; 2],
}

const PERIOD: f64 = 0.08;

fn injected(seed: u64, led_error_m: f64) -> Truth {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, led_error_m.max(1e-300)).unwrap();
    let leds = LedTarget::default()
        .points_in_object()
        .iter()
        .map(|p| p + Vector3::from_fn(|_, _| if led_error_m > 0.0 { normal.sample(&mut rng) } else { 0.0 }))
        .collect();
    let k0 = PinholeIntrinsics::default();
    let k = PinholeIntrinsics::new(k0.fx * 1.02, k0.fy * 1.02, k0.cx, k0.cy);
    let d = 3f64.to_radians() / 3f64.sqrt();
    let e = Pose::from_parts(
        Vector3::new(3e-3, -3e-3, 0.0).into(),
        UnitQuaternion::from_scaled_axis(Vector3::new(d, -d, d)),
    );
    Truth { leds, k, e, tau: 0.06, radial: [-0.2, 0.1] }
}

/// A servo log: a proportional law drives the camera through waypoints (rotations about three
/// axes, changes of depth), the robot moves `c′` with the command, images are exposed `τ` before
/// their stamps. Returns the observations and the commands.
fn simulate(
    truth: &Truth,
    frames: usize,
    sigma_px: f64,
    seed: u64,
) -> (Vec<Observation>, Vec<(Timestamp, Twist)>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(7919).wrapping_add(1));
    let noise = Normal::new(0.0, sigma_px.max(1e-300)).unwrap();
    // the target's image visits the four quadrants, a third of the way to the corners and more
    // (radial distortion needs the radius), rotated about three axes
    let waypoints = [
        Situation::new(0.22, 0.15, 0.65, 12.0, -8.0, 10.0),
        Situation::new(-0.24, 0.16, 0.75, -6.0, 14.0, -12.0),
        Situation::new(-0.2, -0.15, 0.6, -12.0, -10.0, 20.0),
        Situation::new(0.22, -0.17, 0.7, 8.0, 10.0, -20.0),
    ];
    let base = 1.0;
    let mut c_from_o = Situation::new(0.0, 0.0, 0.7, 0.0, 0.0, 0.0).to_pose();
    let mut commands = Vec::new();
    let ad_e = adjoint(&truth.e);
    for k in 0..frames {
        let goal = waypoints[(k * waypoints.len() / frames).min(waypoints.len() - 1)].to_pose();
        // U = 0.8·log(c_from_o·cd_from_o⁻¹): the camera's twist that closes the error
        let u = Twist::log(&(c_from_o * goal.inverse())).scaled(0.8);
        commands.push((Timestamp::from_secs(base + k as f64 * PERIOD), u));
        let executed = twist_from_vector(&(ad_e * u.to_vector()));
        c_from_o = executed.scaled(-1.0).exp(PERIOD) * c_from_o;
    }
    // the true pose at any instant, from the first command's
    let path = CommandPath::new(&commands, Timestamp::from_secs(base));
    let start = Situation::new(0.0, 0.0, 0.7, 0.0, 0.0, 0.0).to_pose();
    let observations = (0..frames)
        .map(|k| {
            let exposure = k as f64 * PERIOD - truth.tau;
            let m = truth.e * path.motion(-1.0, exposure) * truth.e.inverse();
            let pose = m * start;
            let points = truth
                .leds
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    let q = pose * p;
                    let (x, y) = (q.x / q.z, q.y / q.z);
                    let r2 = x * x + y * y;
                    let d = 1.0 + r2 * (truth.radial[0] + r2 * truth.radial[1]);
                    let uv = Point2::new(truth.k.fx * x * d + truth.k.cx, truth.k.fy * y * d + truth.k.cy);
                    let uv = Point2::new(uv.x + noise.sample(&mut rng), uv.y + noise.sample(&mut rng));
                    LedPoint { id: Some(j as u32), uv }
                })
                .collect();
            Observation {
                stamp: Timestamp::from_secs(base + k as f64 * PERIOD),
                points,
                ground_truth_c_from_o: Some(pose),
            }
        })
        .collect();
    (observations, commands)
}

/// One log with the nominal default camera and target.
fn calibrate_one(
    obs: &[Observation],
    twists: &[(Timestamp, Twist)],
    options: &CalibrationOptions,
) -> Calibration {
    calibrate(
        &[Log { observations: obs, twists }],
        PinholeIntrinsics::default(),
        &LedTarget::default(),
        options,
    )
    .unwrap()
}

fn every_part() -> CalibrationOptions {
    CalibrationOptions { intrinsics: true, distortion: true, ..CalibrationOptions::default() }
}

/// The calibrated parameters' errors and their covariance: the hand-eye's left perturbation, τ,
/// the LED set's pairwise distances (its gauge-free shape: 6 for 4 LEDs), fx fy cx cy, k1 k2.
fn errors(c: &Calibration, truth: &Truth, options: &CalibrationOptions) -> (DVector<f64>, DMatrix<f64>) {
    let mut e: Vec<f64> = Twist::log(&(c.hand_eye * truth.e.inverse())).to_vector().iter().copied().collect();
    e.push(c.time_offset_s - truth.tau);
    let (_, n_shape) = c.led_range.unwrap();
    let n = c.leds.len();
    let pairs: Vec<(usize, usize)> = (0..n).flat_map(|a| ((a + 1)..n).map(move |b| (a, b))).collect();
    // ∂dₐᵦ/∂β = uₐᵦᵀ (Bₐ − Bᵦ), u the unit vector between the estimated LEDs
    let mut jd = DMatrix::zeros(pairs.len(), n_shape);
    for (row, &(a, b)) in pairs.iter().enumerate() {
        let diff = c.leds[a] - c.leds[b];
        e.push(diff.norm() - (truth.leds[a] - truth.leds[b]).norm());
        let u = diff / diff.norm();
        for col in 0..n_shape {
            jd[(row, col)] =
                (0..3).map(|x| u[x] * (c.led_basis[(3 * a + x, col)] - c.led_basis[(3 * b + x, col)])).sum();
        }
    }
    if options.intrinsics {
        e.extend([
            c.intrinsics.fx - truth.k.fx,
            c.intrinsics.fy - truth.k.fy,
            c.intrinsics.cx - truth.k.cx,
            c.intrinsics.cy - truth.k.cy,
        ]);
    }
    if options.distortion {
        e.extend([c.radial_distortion[0] - truth.radial[0], c.radial_distortion[1] - truth.radial[1]]);
    }
    // parameters 6.. are (hand-eye 6, τ, β, K 4, k 2): map them to (hand-eye, τ, distances, K, k)
    let n_params = c.covariance.nrows() - 6;
    let mut t = DMatrix::zeros(e.len(), n_params);
    for i in 0..7 {
        t[(i, i)] = 1.0;
    }
    t.view_mut((7, 7), (pairs.len(), n_shape)).copy_from(&jd);
    for i in 0..(n_params - 7 - n_shape) {
        t[(7 + pairs.len() + i, 7 + n_shape + i)] = 1.0;
    }
    let cov = &t * c.covariance.view((6, 6), (n_params, n_params)) * t.transpose();
    (DVector::from_vec(e), cov)
}

/// The calibration problem of one simulated log against the nominal `target` and the default
/// camera.
fn one_log_problem<'a>(
    obs: &[Observation],
    twists: &[(Timestamp, Twist)],
    target: &LedTarget,
    options: &'a CalibrationOptions,
) -> Problem<'a> {
    let frames: Vec<Frame> = obs
        .iter()
        .map(|o| Frame {
            t: (o.stamp.0 - obs[0].stamp.0) as f64 * 1e-9,
            points: o.points.iter().map(|p| (p.id.unwrap() as usize, p.uv)).collect(),
        })
        .collect();
    let basis = gauge_free_basis(target.points_in_object());
    Problem {
        segments: vec![Segment { frames, path: CommandPath::new(twists, obs[0].stamp) }],
        nominal_leds: target.points_in_object().to_vec(),
        nominal_k: PinholeIntrinsics::default(),
        gauge: gauge_directions(target.points_in_object()),
        layout: Layout::new(options, basis.ncols(), 1),
        basis,
        options,
    }
}

#[test]
fn gradient_matches_finite_differences() {
    let truth = injected(1, 1e-3);
    let (obs, twists) = simulate(&truth, 60, 0.5, 1);
    let options = every_part();
    let target = LedTarget::default();
    let problem = one_log_problem(&obs, &twists, &target, &options);
    let layout = problem.layout;
    // a state away from the solution in every parameter
    let mut state = State {
        t0: vec![obs[0].ground_truth_c_from_o.unwrap()],
        e: truth.e,
        tau: 0.03,
        beta: DVector::from_fn(layout.led.unwrap().1, |i, _| 1e-3 * (i as f64 - 2.0)),
        k: PinholeIntrinsics::new(790.0, 812.0, 390.0, 280.0),
        radial: [-0.1, 0.05],
    };
    state.e =
        Twist::new(Vector3::new(0.002, 0.001, -0.004), Vector3::new(0.01, -0.03, 0.02)).exp(1.0) * state.e;
    let sigma = 0.5;
    let lin = problem.linearise(&state, sigma, true).unwrap();
    for i in 0..layout.len {
        let h = if layout.intrinsics.is_some_and(|s| i >= s) { 1e-4 } else { 1e-7 };
        let mut d = DVector::zeros(layout.len);
        d[i] = h;
        let plus = problem.linearise(&problem.apply(&state, &d), sigma, false).unwrap().cost;
        let minus = problem.linearise(&problem.apply(&state, &(-&d)), sigma, false).unwrap().cost;
        let fd = (plus - minus) / (2.0 * h);
        assert!(
            (fd - lin.g[i]).abs() < 1e-4 * (1.0 + lin.g[i].abs()),
            "parameter {i}: finite difference {fd}, gradient {}",
            lin.g[i]
        );
    }
}

#[test]
fn noise_free_logs_give_the_injected_models_back() {
    let truth = injected(2, 1e-3);
    let (obs, twists) = simulate(&truth, 200, 0.0, 2);
    // known tiny noise, so the weak priors pull by nothing measurable
    let options = CalibrationOptions { pixel_std_px: Some(1e-4), ..every_part() };
    let c = calibrate_one(&obs, &twists, &options);
    let (e, _) = errors(&c, &truth, &options);
    assert!(e.amax() < 1e-6, "errors {e}");
    assert!(c.reprojection_rms_px < 1e-5, "{}", c.reprojection_rms_px);
    assert!(c.nominal_rms_px > 1.0, "the nominal models should not fit: {}", c.nominal_rms_px);
    assert!(c.unexcited.is_empty(), "{:?}", c.unexcited);
    // The gauge: the calibrated LEDs are the true ones in the frame they define against the
    // nominal model, their rigid least-squares fit to it (what the robustness sweep scores in).
    let nominal = LedTarget::default();
    let fit = pbvs_core::rigid_fit(&truth.leds, nominal.points_in_object()).unwrap();
    for (estimated, true_led) in c.leds.iter().zip(&truth.leds) {
        let gap = (estimated - fit * true_led).norm();
        assert!(gap < 1e-8, "LED {estimated} against {} ({gap} m)", fit * true_led);
    }
}

/// Over 50 seeds at 0.5 px with every injected error, each calibrated parameter's normalised
/// error has unit variance (within the χ² interval for 50 samples), and the whole vector's NEES
/// averages its dimension: the reported uncertainty is the estimator's actual one.
#[test]
fn reported_uncertainty_matches_the_errors_over_seeds() {
    let options = every_part();
    let seeds = 50;
    let mut z2: Vec<f64> = Vec::new();
    let mut nees = 0.0;
    let mut dim = 0;
    for seed in 0..seeds {
        let truth = injected(100 + seed, 1e-3);
        let (obs, twists) = simulate(&truth, 200, 0.5, 100 + seed);
        let c = calibrate_one(&obs, &twists, &options);
        let (e, cov) = errors(&c, &truth, &options);
        dim = e.len();
        if z2.is_empty() {
            z2 = vec![0.0; dim];
        }
        for i in 0..dim {
            z2[i] += e[i] * e[i] / cov[(i, i)];
            assert!(
                e[i].abs() < 4.5 * cov[(i, i)].sqrt(),
                "seed {seed}, component {i}: {} σ",
                e[i] / cov[(i, i)].sqrt()
            );
        }
        nees += (e.transpose() * cov.try_inverse().unwrap() * &e)[(0, 0)];
    }
    // χ²(50)/50 lies in [0.57, 1.49] with 99.8 % probability (each of the 19 parameters)
    for (i, v) in z2.iter().enumerate() {
        let mean = v / seeds as f64;
        assert!((0.57..1.49).contains(&mean), "parameter {i}: mean z² {mean}");
    }
    // the NEES of the whole vector: χ²(50·dim)/50 has mean dim and standard deviation √(2 dim / 50)
    let mean_nees = nees / seeds as f64;
    let sd = (2.0 * dim as f64 / seeds as f64).sqrt();
    assert!((mean_nees - dim as f64).abs() < 3.0 * sd, "mean NEES {mean_nees}, dimension {dim}");
}

#[test]
fn unexcited_parameters_are_named() {
    // Pure translation along one direction: the hand-eye translation is invisible (a lever arm
    // needs rotation) and stays at its prior.
    let truth = Truth {
        e: Pose::identity(),
        tau: 0.0,
        leds: LedTarget::default().points_in_object().to_vec(),
        k: PinholeIntrinsics::default(),
        radial: [0.0; 2],
    };
    let base = 1.0;
    let u = Twist::new(Vector3::new(0.02, -0.01, -0.05), Vector3::zeros());
    let commands: Vec<_> = (0..100)
        .map(|k| (Timestamp::from_secs(base + k as f64 * PERIOD), u.scaled((-0.03 * k as f64).exp())))
        .collect();
    let path = CommandPath::new(&commands, Timestamp::from_secs(base));
    let start = Situation::new(0.0, 0.0, 0.7, 0.0, 0.0, 0.0).to_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.5).unwrap();
    let obs: Vec<_> = (0..100)
        .map(|k| {
            let pose = path.motion(-1.0, k as f64 * PERIOD) * start;
            Observation {
                stamp: Timestamp::from_secs(base + k as f64 * PERIOD),
                points: truth
                    .leds
                    .iter()
                    .enumerate()
                    .map(|(j, p)| {
                        let uv = truth.k.project(&(pose * p)).unwrap();
                        LedPoint {
                            id: Some(j as u32),
                            uv: Point2::new(uv.x + noise.sample(&mut rng), uv.y + noise.sample(&mut rng)),
                        }
                    })
                    .collect(),
                ground_truth_c_from_o: Some(pose),
            }
        })
        .collect();
    let c = calibrate(
        &[Log { observations: &obs, twists: &commands }],
        truth.k,
        &LedTarget::default(),
        &CalibrationOptions::default(),
    )
    .unwrap();
    let names: Vec<&str> = c.unexcited.iter().map(|u| u.parameter.as_str()).collect();
    for axis in ["hand_eye.ρx", "hand_eye.ρy", "hand_eye.ρz"] {
        assert!(names.contains(&axis), "{axis} should be reported: {names:?}");
    }
    // A translation t sees the hand-eye rotation through t × φ: the rotation about the direction
    // of travel (mostly z here) is invisible, the other two are measured.
    assert!(names.contains(&"hand_eye.φz"), "{names:?}");
    assert!(!names.contains(&"hand_eye.φx") && !names.contains(&"hand_eye.φy"), "{names:?}");
    // The target's image stays within about 100 px of the centre (r < 0.13): radial distortion
    // moves a point there by less than r³·k1, so both coefficients are named.
    let with_distortion = CalibrationOptions { distortion: true, ..CalibrationOptions::default() };
    let c = calibrate(
        &[Log { observations: &obs, twists: &commands }],
        truth.k,
        &LedTarget::default(),
        &with_distortion,
    )
    .unwrap();
    let names: Vec<&str> = c.unexcited.iter().map(|u| u.parameter.as_str()).collect();
    assert!(names.contains(&"k1") && names.contains(&"k2"), "{names:?}");
}

#[test]
fn bad_logs_are_refused() {
    let truth = injected(3, 0.0);
    let (obs, twists) = simulate(&truth, 30, 0.5, 3);
    let (k, target, o) = (PinholeIntrinsics::default(), LedTarget::default(), CalibrationOptions::default());
    assert!(matches!(
        calibrate(&[Log { observations: &obs, twists: &[] }], k, &target, &o),
        Err(CalibrationError::NoMotion)
    ));
    assert!(matches!(
        calibrate(&[Log { observations: &obs[..5], twists: &twists }], k, &target, &o),
        Err(CalibrationError::TooFewFrames { log: 0, frames: 5, .. })
    ));
    let mut shuffled = obs.clone();
    shuffled.swap(3, 4);
    assert!(matches!(
        calibrate(&[Log { observations: &shuffled, twists: &twists }], k, &target, &o),
        Err(CalibrationError::UnorderedImages { log: 0, index: 4 })
    ));
    let mut nan = obs.clone();
    nan[7].points[0].uv.x = f64::NAN;
    let c = calibrate(&[Log { observations: &nan, twists: &twists }], k, &target, &o).unwrap();
    assert_eq!(c.frames, 29, "the frame left with 3 LEDs is skipped");
    assert_eq!(c.skipped_points, 4);
    let bad = CalibrationOptions { pixel_std_px: Some(f64::NAN), ..o };
    assert!(matches!(
        calibrate(&[Log { observations: &obs, twists: &twists }], k, &target, &bad),
        Err(CalibrationError::InvalidOption(_))
    ));
}

#[test]
fn logs_calibrate_jointly() {
    let truth = injected(4, 1e-3);
    let (a, ta) = simulate(&truth, 120, 0.5, 40);
    let (b, tb) = simulate(&truth, 120, 0.5, 41);
    let options = every_part();
    let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
    let one = calibrate(&[Log { observations: &a, twists: &ta }], k, &target, &options).unwrap();
    let both = calibrate(
        &[Log { observations: &a, twists: &ta }, Log { observations: &b, twists: &tb }],
        k,
        &target,
        &options,
    )
    .unwrap();
    assert_eq!(both.c_from_o_first.len(), 2);
    assert_eq!(both.frames, 240);
    // twice the images: the uncertainty falls by about √2
    let ratio = both.time_offset_std_s / one.time_offset_std_s;
    assert!((0.6..0.8).contains(&ratio), "{ratio}");
    assert!((both.time_offset_s - truth.tau).abs() < 4.0 * both.time_offset_std_s);
    let he = Twist::log(&(both.hand_eye * truth.e.inverse())).to_vector();
    for i in 0..6 {
        assert!(
            he[i].abs() < 4.0 * both.hand_eye_std[i],
            "hand-eye {i}: {} vs σ {}",
            he[i],
            both.hand_eye_std[i]
        );
    }
}

/// Images exposed at the very instants the commands change (τ = 0 here: a camera triggered with
/// the servo): the likelihood has a kink in τ at the truth, which the profile search handles.
#[test]
fn exposures_at_the_command_instants() {
    let options = every_part();
    let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
    let mut truth = injected(7, 1e-3);
    truth.tau = 0.0;
    let (obs, twists) = simulate(&truth, 200, 0.0, 7);
    let exact = CalibrationOptions { pixel_std_px: Some(1e-4), ..options };
    let c = calibrate(&[Log { observations: &obs, twists: &twists }], k, &target, &exact).unwrap();
    let (e, _) = errors(&c, &truth, &exact);
    assert!(e.amax() < 1e-6, "errors {e}");
    let mut worst = 0.0f64;
    for seed in 0..10 {
        let (obs, twists) = simulate(&truth, 200, 0.5, 300 + seed);
        let c = calibrate(&[Log { observations: &obs, twists: &twists }], k, &target, &options).unwrap();
        worst = worst.max((c.time_offset_s - truth.tau).abs() / c.time_offset_std_s);
    }
    assert!(worst < 4.0, "τ {worst} σ from the truth");
}

/// The calibration holds its residual against the noise each frame shows on its own, and its τ
/// against its scan: doubled twists (the LEDs came out twice their size and an 11.8 px "pixel
/// noise" absorbed the residual), a log 60 ms late calibrated without τ, and images 1 s late
/// (beyond the ±0.2 s scan) each give a refusing finding; the same log with the right models
/// gives none.
#[test]
fn findings_refuse_models_that_do_not_explain_the_images() {
    let truth = injected(4, 1e-3);
    let (obs, twists) = simulate(&truth, 200, 0.2, 4);
    let options = CalibrationOptions::default();
    let refusing =
        |c: &Calibration| c.findings.iter().filter(|f| f.refuses()).map(Finding::kind).collect::<Vec<_>>();
    let good = calibrate_one(&obs, &twists, &options);
    assert!(refusing(&good).is_empty(), "{:?}", good.findings);
    assert!(good.per_frame_pixel_std_px > 0.1, "{}", good.per_frame_pixel_std_px);
    // The log's focal length is 2 % long and the options keep the nominal one: the hand-eye's
    // translation along the optical axis takes it up, and the finding names it; estimating the
    // intrinsics, it does not.
    let depends = |c: &Calibration| {
        c.findings
            .iter()
            .filter_map(|f| match f {
                Finding::DependsOnKept { parameter, .. } => Some(parameter.clone()),
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    assert!(depends(&good).contains(&"hand_eye.ρz".to_owned()), "{:?}", good.findings);
    let with_k = calibrate_one(&obs, &twists, &CalibrationOptions { intrinsics: true, ..options });
    assert!(depends(&with_k).is_empty(), "{:?}", with_k.findings);

    let doubled: Vec<(Timestamp, Twist)> = twists.iter().map(|(t, u)| (*t, u.scaled(2.0))).collect();
    let c = calibrate_one(&obs, &doubled, &options);
    assert_eq!(refusing(&c), ["models_do_not_explain_images"], "{:?}", c.findings);
    assert!(c.findings.iter().any(|f| matches!(f, Finding::FarFromNominal { .. })), "{:?}", c.findings);

    let no_tau = CalibrationOptions { time_offset: false, ..options };
    let c = calibrate_one(&obs, &twists, &no_tau);
    assert_eq!(
        refusing(&c),
        ["models_do_not_explain_images"],
        "60 ms late, τ not estimated: {:?}",
        c.findings
    );

    let late = Truth { tau: 1.0, ..truth.clone() };
    let (obs, twists) = simulate(&late, 200, 0.2, 5);
    let c = calibrate_one(&obs, &twists, &options);
    assert!(refusing(&c).contains(&"time_offset_at_scan_edge"), "τ {} s: {:?}", c.time_offset_s, c.findings);
}

/// The block-arrow solve is the dense one: a random positive definite matrix of 5 logs' 6 × 6
/// blocks (coupled only to 9 shared parameters), damped, against nalgebra's Cholesky.
#[test]
fn the_block_arrow_solve_is_the_dense_solve() {
    let (logs, m) = (5, 9);
    let n = 6 * logs + m;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let normal = Normal::new(0.0, 1.0).unwrap();
    // H = Σ jᵀj over rows that touch one log's block and the shared block
    let mut h = DMatrix::<f64>::zeros(n, n);
    for _ in 0..200 {
        let log = rand::RngExt::random_range(&mut rng, 0..logs);
        let mut row = DVector::<f64>::zeros(n);
        for i in (6 * log..6 * log + 6).chain(6 * logs..n) {
            row[i] = normal.sample(&mut rng);
        }
        h.ger(1.0, &row, &row, 1.0);
    }
    let g = DVector::from_fn(n, |_, _| normal.sample(&mut rng));
    for lambda in [0.0, 1e-3, 10.0] {
        let mut a = h.clone();
        for i in 0..n {
            a[(i, i)] += lambda * h[(i, i)].max(1e-12);
        }
        let dense = a.cholesky().unwrap().solve(&g);
        let blocks = block_arrow_solve(&h, lambda, logs, &g).unwrap();
        assert!((&dense - &blocks).amax() < 1e-9 * dense.amax(), "λ {lambda}: {}", (&dense - &blocks).amax());
    }
}

/// A target of `n` LEDs on a 0.3 m plate with 5 cm of relief (seeded), centred.
fn many_led_target(n: usize, seed: u64) -> LedTarget {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = Normal::new(0.0, 0.08).unwrap();
    let relief = Normal::new(0.0, 0.04).unwrap();
    LedTarget::from_points(
        (0..n)
            .map(|_| Point3::new(side.sample(&mut rng), side.sample(&mut rng), relief.sample(&mut rng)))
            .collect(),
    )
    .centred()
}

/// `truth` with a `leds`-LED target: the nominal one, and the true LEDs 1 mm from it (seeded).
fn with_many_leds(mut truth: Truth, leds: usize, seed: u64) -> (Truth, LedTarget) {
    let nominal = many_led_target(leds, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let normal = Normal::new(0.0, 1e-3).unwrap();
    truth.leds = nominal
        .points_in_object()
        .iter()
        .map(|p| p + Vector3::from_fn(|_, _| normal.sample(&mut rng)))
        .collect();
    (truth, nominal)
}

/// The LED model's solve in the LEDs' own coordinates, the gauge held by its constraint, is the
/// dense solve in the gauge-free basis of the same damped system (`H + λ·diag`, the LED blocks'
/// diagonal taken in the LEDs' coordinates), and its `δᵀHδ` is the dense one's.
#[test]
fn the_led_solve_is_the_dense_solve_in_the_gauge_free_basis() {
    let (truth, target) = with_many_leds(injected(6, 0.0), 12, 6);
    let (obs, twists) = simulate(&truth, 40, 0.5, 6);
    let options = CalibrationOptions { time_offset: false, ..every_part() };
    let problem = one_log_problem(&obs, &twists, &target, &options);
    let layout = problem.layout;
    let state = State {
        t0: vec![obs[0].ground_truth_c_from_o.unwrap()],
        e: Pose::identity(),
        tau: 0.0,
        beta: DVector::from_fn(layout.led.unwrap().1, |i, _| 1e-4 * ((i % 7) as f64 - 3.0)),
        k: PinholeIntrinsics::new(790.0, 812.0, 390.0, 280.0),
        radial: [-0.1, 0.05],
    };
    let lin = problem.linearise(&state, 0.5, true).unwrap();
    let leds = lin.leds.as_ref().expect("a LED model");
    let (ls, len) = layout.led.unwrap();
    let h = lin.h_full(&problem.basis, layout.led);
    // the damping's diagonal: the other columns', and the LED blocks' taken to the basis
    let mut diag_p = DVector::<f64>::zeros(problem.basis.nrows());
    for (j, d) in leds.blocks.iter().enumerate() {
        for i in 0..3 {
            diag_p[3 * j + i] = d[(i, i)];
        }
    }
    let led_damping = problem.basis.transpose() * DMatrix::from_diagonal(&diag_p) * &problem.basis;
    for lambda in [0.0, 1e-3, 10.0] {
        let mut a = h.clone();
        for &c in &leds.outside {
            a[(c, c)] += lambda * h[(c, c)].max(1e-12);
        }
        let mut block = a.view_mut((ls, ls), (len, len));
        block += &led_damping * lambda;
        let dense = a.cholesky().unwrap().solve(&lin.g);
        let (quadratic, delta) =
            led_solve(&lin.h, leds, &problem.gauge, &problem.basis, (ls, len), lambda, &lin.g).unwrap();
        let gap = (&dense - &delta).amax();
        assert!(gap < 1e-8 * dense.amax(), "λ {lambda}: {gap} against {}", dense.amax());
        let dense_quadratic = delta.dot(&(&h * &delta));
        assert!(
            (quadratic - dense_quadratic).abs() < 1e-9 * dense_quadratic,
            "{quadratic} {dense_quadratic}"
        );
    }
}

/// A 30-LED target: noise-free, the LEDs (in the frame they define against the nominal model),
/// the hand-eye and τ come back exactly.
#[test]
fn a_many_led_target_gives_its_models_back() {
    let (truth, target) = with_many_leds(injected(7, 0.0), 30, 7);
    let truth = Truth { k: PinholeIntrinsics::default(), radial: [0.0; 2], ..truth };
    let (obs, twists) = simulate(&truth, 120, 0.0, 7);
    let options = CalibrationOptions { pixel_std_px: Some(1e-4), ..CalibrationOptions::default() };
    let c = calibrate(
        &[Log { observations: &obs, twists: &twists }],
        PinholeIntrinsics::default(),
        &target,
        &options,
    )
    .unwrap();
    assert!(c.reprojection_rms_px < 1e-5, "{}", c.reprojection_rms_px);
    let he = Twist::log(&(c.hand_eye * truth.e.inverse())).to_vector();
    assert!(he.amax() < 1e-7, "hand-eye error {he}");
    assert!((c.time_offset_s - truth.tau).abs() < 1e-7, "τ {} against {}", c.time_offset_s, truth.tau);
    let fit = pbvs_core::rigid_fit(&truth.leds, target.points_in_object()).unwrap();
    for (estimated, true_led) in c.leds.iter().zip(&truth.leds) {
        let gap = (estimated - fit * true_led).norm();
        assert!(gap < 1e-8, "LED {estimated} against {} ({gap} m)", fit * true_led);
    }
}

/// A kept model's finding predicts what a change of it does: the principal point kept 5 px off
/// moves the hand-eye's estimates as `depends_on_kept` said, to within a tenth (the prediction is
/// linear, the re-calibration is not).
#[test]
fn depends_on_kept_predicts_the_shift_a_kept_principal_point_makes() {
    let truth = Truth { k: PinholeIntrinsics::default(), radial: [0.0; 2], ..injected(4, 1e-3) };
    let (obs, twists) = simulate(&truth, 200, 0.2, 4);
    let options = CalibrationOptions::default();
    let k0 = PinholeIntrinsics::default();
    let at = |k: PinholeIntrinsics| {
        calibrate(&[Log { observations: &obs, twists: &twists }], k, &LedTarget::default(), &options).unwrap()
    };
    let c0 = at(k0);
    let predicted: Vec<(String, f64)> = c0
        .findings
        .iter()
        .filter_map(|f| match f {
            Finding::DependsOnKept { parameter, kept, shift, .. } if kept == "principal point cx" => {
                Some((parameter.clone(), *shift))
            }
            _ => None,
        })
        .collect();
    assert!(!predicted.is_empty(), "no finding for the kept cx: {:?}", c0.findings);
    let c1 = at(PinholeIntrinsics::new(k0.fx, k0.fy, k0.cx + KEPT_PRINCIPAL_POINT_CHANGE_PX, k0.cy));
    let moved = Twist::log(&(c1.hand_eye * c0.hand_eye.inverse())).to_vector();
    let axes = ["hand_eye.ρx", "hand_eye.ρy", "hand_eye.ρz", "hand_eye.φx", "hand_eye.φy", "hand_eye.φz"];
    for (parameter, shift) in predicted {
        let axis = axes.iter().position(|a| *a == parameter).expect("a hand-eye row");
        assert!(
            (moved[axis] - shift).abs() < 0.1 * shift.abs(),
            "{parameter}: predicted {shift:e}, moved {:e}",
            moved[axis]
        );
    }
}
