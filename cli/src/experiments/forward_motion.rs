//! `pbvs experiment forward-motion`: is the 3-D sensor noisier when the camera moves towards the
//! target (the paper's experiment 2) than away from it (experiment 1), and which mechanism makes
//! it so?
//!
//! Both experiments run under the same sensor model over many seeds. For each run the residual of
//! the estimate against the truth at the control instant, `r_k = ẑ_k − z_k` (the target's depth
//! `Z` and each component of the orientation feature `y`), is detrended by a centred 9-sample
//! moving average, which removes slow errors (the lag of a latency, a filter's bias), and its RMS
//! over the fast first part of the motion (iterations 4–28, t ≈ 0.3–2.3 s) is that run's noise.
//! Per experiment: the mean over seeds with a 95 % interval; the ratio exp 2 / exp 1 with its
//! interval (delta method on the log). Pixel noise alone already gives a ratio above 1, because
//! experiment 2 starts far (depth noise ∝ Z², orientation ∝ Z); a mechanism reproduces the
//! *dynamic* effect the paper describes when it raises the ratio above that geometric one: the
//! excess `ratio / ratio(pixel noise alone)`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use pbvs_control::{Episode, StopRule};
use pbvs_core::{PbvsState, Pose};

use crate::{EstimatorKind, FilterKind, Scenario, SensorConfig};

use super::{mean_ci95, parallel_map};

/// First and last (exclusive) iteration of the window the noise is measured over.
pub const EARLY_WINDOW: (usize, usize) = (4, 29);
/// Half-width of the detrending moving average (samples).
pub const DETREND_HALF_WIDTH: usize = 4;
/// The quantities, in report order.
pub const QUANTITIES: [&str; 4] = ["Z", "y1", "y2", "y3"];

/// One configuration of the study.
#[derive(Clone, Debug)]
pub struct Mechanism {
    /// What is switched on.
    pub name: &'static str,
    /// The sensor.
    pub sensor: SensorConfig,
    /// The estimator.
    pub estimator: EstimatorKind,
    /// The filter.
    pub filter: FilterKind,
}

/// The pixel-noise floor every configuration shares (px).
pub const FLOOR_PX: f64 = 0.2;

/// The configurations: pixel noise alone, then each mechanism on top of it, then each
/// estimator and filter, then everything together.
#[must_use]
pub fn mechanisms() -> Vec<Mechanism> {
    let floor = SensorConfig { noise_px: FLOOR_PX, ..SensorConfig::default() };
    let m = |name, sensor, estimator, filter| Mechanism { name, sensor, estimator, filter };
    let posit = (EstimatorKind::Posit, FilterKind::None);
    vec![
        m("pixel noise 0.2 px (alone)", floor, posit.0, posit.1),
        m("+ latency 40 ms", SensorConfig { latency_ms: 40.0, ..floor }, posit.0, posit.1),
        m("+ jitter 0–20 ms", SensorConfig { jitter_ms: 20.0, ..floor }, posit.0, posit.1),
        m("+ exposure 40 ms (plain smear)", SensorConfig { exposure_ms: 40.0, ..floor }, posit.0, posit.1),
        m(
            "+ smear noise κ = 0.1, 40 ms",
            SensorConfig { exposure_ms: 40.0, smear_noise_per_px: 0.1, ..floor },
            posit.0,
            posit.1,
        ),
        m(
            "+ interlaced fields, 20 ms",
            SensorConfig { exposure_ms: 20.0, interlaced: true, ..floor },
            posit.0,
            posit.1,
        ),
        m(
            "+ threshold clipping 30 %, 40 ms",
            SensorConfig { exposure_ms: 40.0, threshold_clip: 0.3, ..floor },
            posit.0,
            posit.1,
        ),
        m("estimator lm", floor, EstimatorKind::Lm, FilterKind::None),
        m("estimator ekf", floor, EstimatorKind::Ekf, FilterKind::None),
        m("posit + cv-kalman", floor, EstimatorKind::Posit, FilterKind::CvKalman),
        m(
            "all: latency, jitter, smear noise, interlace, clipping",
            SensorConfig {
                latency_ms: 40.0,
                jitter_ms: 10.0,
                exposure_ms: 40.0,
                smear_noise_per_px: 0.1,
                interlaced: true,
                threshold_clip: 0.2,
                ..floor
            },
            posit.0,
            posit.1,
        ),
    ]
}

/// The study's settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Runs per experiment and configuration.
    pub seeds: usize,
    /// Base seed: run `i` of configuration `c` and experiment `e` uses a seed derived from it.
    pub base_seed: u64,
    /// Iterations per run.
    pub iterations: usize,
    /// Worker threads.
    pub threads: usize,
}

impl Default for Options {
    fn default() -> Self {
        Self { seeds: 200, base_seed: 1, iterations: 60, threads: super::available_threads() }
    }
}

/// Mean noise of one quantity in one experiment, with the half-width of its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Mean over seeds.
    pub mean: f64,
    /// 95 % half-width.
    pub ci: f64,
}

/// One configuration × quantity.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The configuration.
    pub mechanism: String,
    /// `Z` (m) or `y1`–`y3`.
    pub quantity: &'static str,
    /// Experiment 1 (moving away).
    pub exp1: Noise,
    /// Experiment 2 (moving towards).
    pub exp2: Noise,
    /// exp 2 / exp 1 and its 95 % interval.
    pub ratio: (f64, f64, f64),
}

/// The study's result.
#[derive(Clone, Debug)]
pub struct Study {
    /// Every configuration × quantity.
    pub rows: Vec<Row>,
    /// The verdict, written from the numbers.
    pub verdict: String,
    /// Settings used.
    pub options: Options,
    /// Wall-clock time (s).
    pub seconds: f64,
    /// One run of each experiment under the all-mechanisms sensor, for the overlay figure:
    /// `(experiment, Z residual per iteration, y residual norm per iteration)`.
    pub example: Vec<(u8, Vec<f64>, Vec<f64>)>,
}

/// SplitMix64's finaliser: a bijection of `u64` that scatters neighbouring inputs.
#[must_use]
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of run `run` of configuration `config`, experiment `experiment`: independent streams
/// for different base seeds (the base is mixed on its own first), the same whatever the thread
/// count.
#[must_use]
pub fn seed_of(base: u64, config: usize, experiment: u8, run: usize) -> u64 {
    mix(mix(base) ^ ((config as u64) << 40 | u64::from(experiment) << 32 | run as u64))
}

fn c_from_o_of(state: &PbvsState, cd_from_o: &Pose) -> Pose {
    let cd_from_c =
        Pose::from_parts(state.x.into(), pbvs_core::nalgebra::UnitQuaternion::from_matrix(&state.rotation));
    cd_from_c.inverse() * cd_from_o
}

/// Residuals `[Z, y1, y2, y3]` per iteration (NaN where the estimate failed).
fn residuals(episode: &Episode, cd_from_o: &Pose) -> Vec<[f64; 4]> {
    episode
        .steps
        .iter()
        .map(|s| match (&s.estimate, &s.estimated_state) {
            (Some(e), Some(x)) => {
                let truth = c_from_o_of(&s.true_state, cd_from_o);
                [
                    e.c_from_o.translation.z - truth.translation.z,
                    x.y.x - s.true_state.y.x,
                    x.y.y - s.true_state.y.y,
                    x.y.z - s.true_state.y.z,
                ]
            }
            _ => [f64::NAN; 4],
        })
        .collect()
}

/// RMS of the detrended residual over [`EARLY_WINDOW`], per quantity.
#[must_use]
pub fn window_noise(r: &[[f64; 4]]) -> [f64; 4] {
    let mut out = [f64::NAN; 4];
    let (a, b) = EARLY_WINDOW;
    for (q, slot) in out.iter_mut().enumerate() {
        let (mut sum, mut n) = (0.0, 0.0);
        for k in a..b.min(r.len().saturating_sub(DETREND_HALF_WIDTH)) {
            let window = &r[k - DETREND_HALF_WIDTH..=k + DETREND_HALF_WIDTH];
            let trend = window.iter().map(|v| v[q]).sum::<f64>() / window.len() as f64;
            let d = r[k][q] - trend;
            if d.is_finite() {
                sum += d * d;
                n += 1.0;
            }
        }
        if n > 0.0 {
            *slot = (sum / n).sqrt();
        }
    }
    out
}

fn scenario(experiment: u8, mechanism: &Mechanism, seed: u64, iterations: usize) -> Scenario {
    let mut s = Scenario::experiment(experiment).expect("1 or 2");
    s.sensor = SensorConfig { seed, ..mechanism.sensor };
    s.estimator.kind = mechanism.estimator;
    s.filter.kind = mechanism.filter;
    s.iterations = iterations;
    s
}

fn one_run(experiment: u8, mechanism: &Mechanism, seed: u64, iterations: usize) -> Vec<[f64; 4]> {
    let s = scenario(experiment, mechanism, seed, iterations);
    let episode = s.build().run(StopRule::iterations(iterations));
    residuals(&episode, &s.desired.situation().to_pose())
}

/// Runs the study.
///
/// # Panics
/// `options.iterations` shorter than the noise window plus the detrending half-width.
#[must_use]
pub fn run(options: &Options, progress: impl Fn(usize, usize) + Sync) -> Study {
    assert!(options.iterations >= EARLY_WINDOW.1 + DETREND_HALF_WIDTH, "too few iterations for the window");
    let start = std::time::Instant::now();
    let configs = mechanisms();
    let jobs: Vec<(usize, u8, usize)> = (0..configs.len())
        .flat_map(|c| [1u8, 2].into_iter().flat_map(move |e| (0..options.seeds).map(move |i| (c, e, i))))
        .collect();
    let total = jobs.len();
    let noises = parallel_map(
        &jobs,
        options.threads,
        |&(c, e, i)| {
            window_noise(&one_run(e, &configs[c], seed_of(options.base_seed, c, e, i), options.iterations))
        },
        |done| progress(done, total),
    );
    let mut rows = Vec::new();
    for (c, config) in configs.iter().enumerate() {
        for (q, quantity) in QUANTITIES.iter().enumerate() {
            let pick = |e: u8| -> Vec<f64> {
                jobs.iter()
                    .zip(&noises)
                    .filter(|((jc, je, _), n)| *jc == c && *je == e && n[q].is_finite())
                    .map(|(_, n)| n[q])
                    .collect()
            };
            let (m1, h1) = mean_ci95(&pick(1));
            let (m2, h2) = mean_ci95(&pick(2));
            let ratio = m2 / m1;
            let se = ((h1 / 1.96 / m1).powi(2) + (h2 / 1.96 / m2).powi(2)).sqrt();
            rows.push(Row {
                mechanism: config.name.to_owned(),
                quantity,
                exp1: Noise { mean: m1, ci: h1 },
                exp2: Noise { mean: m2, ci: h2 },
                ratio: (ratio, ratio * (-1.96 * se).exp(), ratio * (1.96 * se).exp()),
            });
        }
    }
    let all = configs.len() - 1;
    let example = [1u8, 2]
        .into_iter()
        .map(|e| {
            let r = one_run(e, &configs[all], seed_of(options.base_seed, all, e, 0), options.iterations);
            (
                e,
                r.iter().map(|v| v[0]).collect(),
                r.iter().map(|v| (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt()).collect(),
            )
        })
        .collect();
    let verdict = verdict(&rows);
    Study { rows, verdict, options: options.clone(), seconds: start.elapsed().as_secs_f64(), example }
}

/// Geometric mean of the y components' ratios (the orientation as one number).
fn y_ratio(rows: &[Row], mechanism: &str) -> (f64, f64, f64) {
    let ys: Vec<&Row> =
        rows.iter().filter(|r| r.mechanism == mechanism && r.quantity.starts_with('y')).collect();
    let g = |f: fn(&Row) -> f64| (ys.iter().map(|r| f(r).ln()).sum::<f64>() / ys.len() as f64).exp();
    (g(|r| r.ratio.0), g(|r| r.ratio.1), g(|r| r.ratio.2))
}

fn z_ratio(rows: &[Row], mechanism: &str) -> (f64, f64, f64) {
    rows.iter()
        .find(|r| r.mechanism == mechanism && r.quantity == "Z")
        .map_or((f64::NAN, f64::NAN, f64::NAN), |r| r.ratio)
}

/// An estimate with its 95 % interval: `(value, low, high)`.
type Interval = (f64, f64, f64);
/// A configuration above geometry: `(rank key, name, excess in Z, excess in y)`.
type Finding<'a> = (f64, &'a str, Interval, Interval);

/// The verdict: the geometric ratio of pixel noise alone, then each mechanism's excess over it
/// in Z and y, and which one reproduces the observation (both excesses significantly above 1).
#[must_use]
pub fn verdict(rows: &[Row]) -> String {
    let names: Vec<&str> = {
        let mut v: Vec<&str> = rows.iter().map(|r| r.mechanism.as_str()).collect();
        v.dedup();
        v
    };
    let floor = names[0];
    let (z0, y0) = (z_ratio(rows, floor), y_ratio(rows, floor));
    let mut text = String::new();
    let _ = writeln!(
        text,
        "With pixel noise alone, experiment 2's early noise is already {:.2}× experiment 1's in Z \
         (95 % CI {:.2}–{:.2}) and {:.2}× in y ({:.2}–{:.2}): geometry, since experiment 2 starts at \
         1.2 m and experiment 1 at 0.5 m (depth noise grows as Z², orientation noise as Z).",
        z0.0, z0.1, z0.2, y0.0, y0.1, y0.2
    );
    // The excess over the floor: runs are independent across configurations, so the log-ratios'
    // variances add.
    let excess = |r: (f64, f64, f64), f: (f64, f64, f64)| {
        let se = |x: (f64, f64, f64)| (x.2 / x.1).ln() / (2.0 * 1.96);
        let e = r.0 / f.0;
        let s = (se(r).powi(2) + se(f).powi(2)).sqrt();
        (e, e * (-1.96 * s).exp(), e * (1.96 * s).exp())
    };
    let mut reproducing: Vec<Finding<'_>> = Vec::new();
    let mut neutral: Vec<&str> = Vec::new();
    for &name in &names[1..] {
        let (ez, ey) = (excess(z_ratio(rows, name), z0), excess(y_ratio(rows, name), y0));
        if ez.1 > 1.0 && ey.1 > 1.0 {
            reproducing.push((ez.0.min(ey.0), name, ez, ey));
        } else if ez.1 <= 1.0 && ez.2 >= 1.0 && ey.1 <= 1.0 && ey.2 >= 1.0 {
            neutral.push(name);
        }
    }
    reproducing.sort_by(|a, b| b.0.total_cmp(&a.0));
    // Sensor mechanisms one at a time ("+ …"), then the combination, then estimators and filters.
    let single: Vec<_> = reproducing.iter().filter(|r| r.1.starts_with('+')).collect();
    let describe = |r: &Finding<'_>| {
        let (z, y) = (z_ratio(rows, r.1), y_ratio(rows, r.1));
        format!(
            "exp 2 / exp 1 = {:.2} in Z ({:.2}–{:.2}) and {:.2} in y ({:.2}–{:.2}), {:.2}× ({:.2}–{:.2}) and \
             {:.2}× ({:.2}–{:.2}) the geometric ratio",
            z.0, z.1, z.2, y.0, y.1, y.2, r.2.0, r.2.1, r.2.2, r.3.0, r.3.1, r.3.2
        )
    };
    match single.first() {
        None => {
            let _ = writeln!(
                text,
                "No single sensor mechanism raises the ratio significantly above that geometric one in \
                 both Z and y: in this simulation the paper's forward-motion disturbance is not \
                 reproduced beyond geometry by any one of them."
            );
        }
        Some(best) => {
            let _ = writeln!(
                text,
                "Of the sensor mechanisms switched on one at a time, **{}** reproduces the paper's \
                 observation: {}.",
                best.1,
                describe(best)
            );
            if ["smear", "interlace", "clipping"].iter().any(|w| best.1.contains(w)) {
                let _ = writeln!(
                    text,
                    "The camera turns fastest at the start of each run, and only in experiment 2 is that \
                     start far from the target, where a blurred, noisier centroid costs the most depth \
                     (∝ Z²) and orientation (∝ Z). A plain smear (the barycentre of the path, no extra \
                     noise) only delays the image by half an exposure and does not do it."
                );
            }
            if single.len() > 1 {
                let others: Vec<String> =
                    single[1..].iter().map(|r| format!("{} ({})", r.1, describe(r))).collect();
                let _ = writeln!(text, "Also significant alone: {}.", others.join("; "));
            }
        }
    }
    for r in reproducing.iter().filter(|r| !r.1.starts_with('+')) {
        let _ = writeln!(text, "Also above geometry in both Z and y: {}: {}.", r.1, describe(r));
    }
    if !neutral.is_empty() {
        let _ = writeln!(
            text,
            "Indistinguishable from pixel noise alone (the excess interval contains 1 in Z and y): {}.",
            neutral.join("; ")
        );
    }
    text
}

/// The table: one line per configuration × quantity.
#[must_use]
pub fn table(study: &Study) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<54} {:<3} {:>22} {:>22} {:>22}",
        "configuration", "", "exp 1 (away) ±95 %", "exp 2 (towards) ±95 %", "exp 2 / exp 1 (95 %)"
    );
    for r in &study.rows {
        let scale = 1e3; // mm for Z, 1e-3 for y
        let unit = if r.quantity == "Z" { "mm" } else { "e-3" };
        let _ = writeln!(
            out,
            "{:<54} {:<3} {:>14.3} ± {:<5.3} {:>14.3} ± {:<5.3} {:>8.2} ({:.2}–{:.2}) {unit}",
            r.mechanism,
            r.quantity,
            r.exp1.mean * scale,
            r.exp1.ci * scale,
            r.exp2.mean * scale,
            r.exp2.ci * scale,
            r.ratio.0,
            r.ratio.1,
            r.ratio.2
        );
    }
    out
}

/// Writes `forward-motion.md`, `forward-motion.csv` and the overlay figure into `dir`.
///
/// # Errors
/// A file cannot be written.
pub fn write(study: &Study, dir: &Path, command: &str) -> Result<Vec<PathBuf>, crate::plot::PlotError> {
    use crate::plot::{Panel, PlotError, Series, draw};
    let io = |path: &Path, e: std::io::Error| PlotError::Backend {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let mut written = Vec::new();
    let series = |e: u8, values: &[f64], scale: f64| Series {
        label: if e == 1 { "exp 1 (moving away)".into() } else { "exp 2 (moving towards)".into() },
        points: values.iter().enumerate().map(|(k, v)| (k as f64, v * scale)).collect(),
    };
    let panels = vec![
        Panel {
            title: "Z: estimated − true depth (all mechanisms on)".into(),
            x_label: "iteration".into(),
            y_label: "error (mm)".into(),
            series: study.example.iter().map(|(e, z, _)| series(*e, z, 1e3)).collect(),
            equal_axes: false,
        },
        Panel {
            title: "y: ‖estimated − true‖ (all mechanisms on)".into(),
            x_label: "iteration".into(),
            y_label: "error (×1e-3)".into(),
            series: study.example.iter().map(|(e, _, y)| series(*e, y, 1e3)).collect(),
            equal_axes: false,
        },
    ];
    for ext in ["png", "svg"] {
        let path = dir.join(format!("overlay.{ext}"));
        draw(&path, "forward-motion study: experiments 1 and 2 overlaid (Figs 5, 8)", &panels)?;
        written.push(path);
    }
    let mut csv = String::from(
        "configuration,quantity,exp1_mean,exp1_ci95,exp2_mean,exp2_ci95,ratio,ratio_lo,ratio_hi\n",
    );
    for r in &study.rows {
        let _ = writeln!(
            csv,
            "{},{},{:e},{:e},{:e},{:e},{},{},{}",
            r.mechanism.replace(',', ";"),
            r.quantity,
            r.exp1.mean,
            r.exp1.ci,
            r.exp2.mean,
            r.exp2.ci,
            r.ratio.0,
            r.ratio.1,
            r.ratio.2
        );
    }
    let path = dir.join("forward-motion.csv");
    std::fs::write(&path, csv).map_err(|e| io(&path, e))?;
    written.push(path);
    let o = &study.options;
    let md = format!(
        "# Forward-motion noise study\n\n`{command}` — {} runs per experiment and configuration, {} iterations, \
         base seed {}, {:.1} s on {} threads.\n\n\
         Noise: RMS over iterations {}–{} (t ≈ {:.2}–{:.2} s, the fast start of the motion) of the residual \
         against the truth at the control instant, detrended by a centred {}-sample moving average. Z in mm, \
         y in units of 1e-3. Intervals: 95 % (normal approximation over seeds; the ratio's by the delta \
         method on its logarithm).\n\n## Verdict\n\n{}\n## Table\n\n```text\n{}```\n\n\
         ![experiments 1 and 2 overlaid](overlay.png)\n\nThe numbers are also in `forward-motion.csv`.\n",
        o.seeds,
        o.iterations,
        o.base_seed,
        study.seconds,
        o.threads,
        EARLY_WINDOW.0,
        EARLY_WINDOW.1 - 1,
        EARLY_WINDOW.0 as f64 * 0.08,
        (EARLY_WINDOW.1 - 1) as f64 * 0.08,
        2 * DETREND_HALF_WIDTH + 1,
        study.verdict,
        table(study)
    );
    let path = dir.join("forward-motion.md");
    std::fs::write(&path, md).map_err(|e| io(&path, e))?;
    written.push(path);
    Ok(written)
}
