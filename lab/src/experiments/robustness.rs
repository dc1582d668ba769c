//! `pbvs experiment robustness`: Monte Carlo sweeps over pixel noise, LED model error, hand-eye
//! error and latency, for every estimator × filter × controller.
//!
//! The sweep is one axis at a time around a nominal sensor (0.2 px, nothing else), each level ×
//! every combination × `seeds` runs (even runs: experiment 1, odd: experiment 2), 200 iterations.
//! Per run: success (not aborted, final error < 1 cm and < 1°), iterations until ‖x‖ and ‖y‖
//! are both below 1 % of their start, the final error, the path's largest distance from the
//! straight line, and the peak commanded twist. Every run's seed is derived from the base seed and
//! its draw (axis, level and run number, the same for every combination: common random numbers,
//! so combinations are compared on the same noise and model errors), so results do not depend on
//! the thread count, and `--shard i/n` runs every
//! n-th run from the i-th: shards' CSVs merged with `--merge` give exactly the unsharded table.
//!
//! Final errors are scored twice. In the simulator's object frame, the one the nominal LED model
//! is written in; and in the frame the LEDs themselves define (their rigid best fit to the
//! nominal model, [`pbvs_core::rigid_fit`]), which differs from it only on the LED-model axis, by
//! the rigid part of the drawn error. That part is a target pose, not a shape: no image sequence
//! can tell it apart, so a calibration from images finds the LEDs in exactly that frame (its
//! gauge), and a goal taught through the camera is in it too.
//!
//! With [`Options::calibrated`], every run on the LED-model and hand-eye axes first records a
//! calibration-motion run of its own world (the same LED error draw and hand-eye error, POSIT,
//! 300 iterations through [`Scenario::calibration_goals`]), calibrates the LED model, the
//! hand-eye error and the images' time offset from it ([`pbvs_calibrate`]), and then servos with
//! the calibrated models. Calibrations go by the draw, so the combinations of a cell share one.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use pbvs_control::StopReason;

use crate::plot::{Panel, PlotError, Series, draw};
use crate::stats::median;
use crate::{ControllerKind, EstimatorKind, FilterKind, Kind, Scenario, SensorConfig};

use super::forward_motion::mix;
use super::parallel_map;

/// A swept parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Axis {
    /// Pixel noise σ (px).
    PixelNoise,
    /// LED model error σ (mm).
    LedModel,
    /// Hand-eye rotation error (°, about an oblique axis; with as many mm of offset).
    HandEye,
    /// Latency (ms), compensated: the loop measures each image's age from its stamp.
    Latency,
    /// Latency (ms), not compensated: the loop acts on every pose as if it were current.
    UncompensatedLatency,
}

impl Axis {
    /// Every axis, in report order.
    pub const ALL: [Axis; 5] =
        [Axis::PixelNoise, Axis::LedModel, Axis::HandEye, Axis::Latency, Axis::UncompensatedLatency];

    /// Its name in files and tables.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Axis::PixelNoise => "pixel_noise_px",
            Axis::LedModel => "led_model_error_mm",
            Axis::HandEye => "hand_eye_error_deg",
            Axis::Latency => "latency_ms",
            Axis::UncompensatedLatency => "uncompensated_latency_ms",
        }
    }

    /// The levels swept.
    #[must_use]
    pub fn levels(self) -> &'static [f64] {
        match self {
            Axis::PixelNoise => &[0.2, 0.5, 1.0, 2.0],
            Axis::LedModel => &[0.0, 0.5, 1.0, 2.0],
            Axis::HandEye => &[0.0, 1.0, 2.0, 5.0],
            Axis::Latency | Axis::UncompensatedLatency => &[0.0, 40.0, 80.0, 120.0, 160.0],
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == s)
    }

    /// A model error `pbvs calibrate` estimates (what [`Options::calibrated`] calibrates).
    #[must_use]
    pub fn is_calibrated_model(self) -> bool {
        matches!(self, Axis::LedModel | Axis::HandEye)
    }
}

/// One run of the sweep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Job {
    /// Its index in the whole sweep (what seeds and shards go by).
    pub index: usize,
    /// The swept axis and its level.
    pub axis: Axis,
    /// The level.
    pub level: f64,
    /// Estimator.
    pub estimator: EstimatorKind,
    /// Filter.
    pub filter: FilterKind,
    /// Controller.
    pub controller: ControllerKind,
    /// Run number within its cell.
    pub run: usize,
    /// Its random draw, what its seed goes by: the same for every combination at its axis, level
    /// and run number, so that combinations are compared on the same pixel noise, LED errors and
    /// delays (common random numbers) and their differences are theirs, not the draws'.
    pub draw: usize,
}

/// The models a run's loop used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Models {
    /// The nominal ones (the scenario's).
    Nominal,
    /// Calibrated from a calibration-motion run of the same world.
    Calibrated,
    /// The calibration failed; the run did not servo and counts as a failure.
    CalibrationFailed,
}

impl Models {
    fn name(self) -> &'static str {
        match self {
            Models::Nominal => "nominal",
            Models::Calibrated => "calibrated",
            Models::CalibrationFailed => "calibration-failed",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Models::Nominal, Models::Calibrated, Models::CalibrationFailed].into_iter().find(|m| m.name() == s)
    }
}

/// One run's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Not aborted, final error < 1 cm and < 1° in the object frame.
    pub success: bool,
    /// Not aborted, final error < 1 cm and < 1° in the LEDs' own frame (module docs).
    pub success_in_led_frame: bool,
    /// Iterations to 1 % of ‖x(0)‖ and ‖y(0)‖.
    pub iterations_to_1_percent: Option<usize>,
    /// Final translation error (m), object frame.
    pub final_translation_m: f64,
    /// Final rotation error (°), object frame.
    pub final_rotation_deg: f64,
    /// Final translation error (m) in the LEDs' frame.
    pub final_translation_led_frame_m: f64,
    /// Final rotation error (°) in the LEDs' frame.
    pub final_rotation_led_frame_deg: f64,
    /// Largest distance of the path from the straight line (m).
    pub path_deviation_m: f64,
    /// Peak |V| (m/s).
    pub peak_linear_m_per_s: f64,
    /// Peak |Ω| (°/s).
    pub peak_angular_deg_per_s: f64,
    /// The models the loop used.
    pub models: Models,
}

impl Outcome {
    /// A run that did not servo: no success, no figures.
    fn failed(models: Models) -> Self {
        Self {
            success: false,
            success_in_led_frame: false,
            iterations_to_1_percent: None,
            final_translation_m: f64::NAN,
            final_rotation_deg: f64::NAN,
            final_translation_led_frame_m: f64::NAN,
            final_rotation_led_frame_deg: f64::NAN,
            path_deviation_m: f64::NAN,
            peak_linear_m_per_s: f64::NAN,
            peak_angular_deg_per_s: f64::NAN,
            models,
        }
    }
}

/// The sweep's settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Runs per cell.
    pub seeds: usize,
    /// Base seed.
    pub base_seed: u64,
    /// Iterations per run.
    pub iterations: usize,
    /// Worker threads.
    pub threads: usize,
    /// `(i, n)`: run only the jobs with `index % n == i`.
    pub shard: (usize, usize),
    /// Servo the LED-model and hand-eye axes with models calibrated from a calibration-motion
    /// run of each draw's world (module docs).
    pub calibrated: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            seeds: 10,
            base_seed: 1,
            iterations: 200,
            threads: super::available_threads(),
            shard: (0, 1),
            calibrated: false,
        }
    }
}

const ESTIMATORS: [EstimatorKind; 5] =
    [EstimatorKind::Posit, EstimatorKind::Lm, EstimatorKind::Ekf, EstimatorKind::Iekf, EstimatorKind::Ukf];
const FILTERS: [FilterKind; 2] = [FilterKind::None, FilterKind::CvKalman];
const CONTROLLERS: [ControllerKind; 3] =
    [ControllerKind::Nonlinear, ControllerKind::ThetaU, ControllerKind::Pd];

/// Combinations of estimator × filter × controller.
const COMBINATIONS: usize = ESTIMATORS.len() * FILTERS.len() * CONTROLLERS.len();

/// Levels over all axes: 4 each for noise, LED model and hand-eye, 5 for each latency axis.
const LEVELS: usize = 4 + 4 + 4 + 5 + 5;

/// Cells of the sweep: every axis level × 5 estimators × 2 filters × 3 controllers.
pub const CELLS: usize = LEVELS * COMBINATIONS;

/// The most runs one process keeps (about 130 bytes each): beyond, shard the sweep.
pub const MAX_RUNS_PER_PROCESS: usize = 10_000_000;

/// The number of runs of a sweep with `seeds` runs per cell.
#[must_use]
pub fn total_jobs(seeds: usize) -> usize {
    CELLS.saturating_mul(seeds)
}

impl Job {
    /// The job of index `index` in a sweep of `seeds` runs per cell (computed, not looked up:
    /// a shard never builds the other shards' jobs), or `None` past the end.
    #[must_use]
    pub fn at(index: usize, seeds: usize) -> Option<Self> {
        if seeds == 0 || index >= total_jobs(seeds) {
            return None;
        }
        let run = index % seeds;
        let draw = index / (seeds * COMBINATIONS) * seeds + run;
        let mut cell = index / seeds;
        let controller = CONTROLLERS[cell % CONTROLLERS.len()];
        cell /= CONTROLLERS.len();
        let filter = FILTERS[cell % FILTERS.len()];
        cell /= FILTERS.len();
        let estimator = ESTIMATORS[cell % ESTIMATORS.len()];
        cell /= ESTIMATORS.len();
        // `cell` now counts axis levels, the axes one after the other.
        for axis in Axis::ALL {
            let levels = axis.levels();
            if let Some(&level) = levels.get(cell) {
                return Some(Self { index, axis, level, estimator, filter, controller, run, draw });
            }
            cell -= levels.len();
        }
        None
    }
}

/// Every job of the sweep, in index order.
#[must_use]
pub fn jobs(seeds: usize) -> Vec<Job> {
    (0..total_jobs(seeds)).filter_map(|i| Job::at(i, seeds)).collect()
}

/// The scenario of a job.
#[must_use]
pub fn scenario(job: &Job, base_seed: u64, iterations: usize) -> Scenario {
    let mut s = if job.run.is_multiple_of(2) { Scenario::experiment_1() } else { Scenario::experiment_2() };
    s.iterations = iterations;
    s.sensor = SensorConfig {
        noise_px: 0.2,
        seed: mix(mix(base_seed) ^ job.draw as u64),
        ..SensorConfig::default()
    };
    match job.axis {
        Axis::PixelNoise => s.sensor.noise_px = job.level,
        Axis::LedModel => s.sensor.led_model_error_mm = job.level,
        Axis::HandEye => {
            let d = job.level / 3f64.sqrt();
            s.robot.hand_eye_rotation_deg = [d, -d, d];
            s.robot.hand_eye_translation_mm = [job.level, -job.level, 0.0];
        }
        Axis::Latency => s.sensor.latency_ms = job.level,
        Axis::UncompensatedLatency => {
            s.sensor.latency_ms = job.level;
            s.latency = crate::LatencyConfig::uncompensated();
        }
    }
    s.estimator.kind = job.estimator;
    s.filter.kind = job.filter;
    s.controller.kind = job.controller;
    s
}

/// The iterations of the calibration-motion run a calibrated job is calibrated from.
pub const CALIBRATION_ITERATIONS: usize = 300;

/// What a calibration goes by: the job's world (axis, level, draw), not its combination.
type CalibrationKey = (Axis, u64, usize);

fn calibration_key(job: &Job) -> CalibrationKey {
    (job.axis, job.level.to_bits(), job.draw)
}

/// The models calibrated for `job`'s world: a calibration-motion run of it recorded (POSIT, the
/// non-linear law, [`CALIBRATION_ITERATIONS`]), then the LED model, the hand-eye error and the
/// images' time offset estimated from the log ([`pbvs_calibrate::calibrate`]).
///
/// # Errors
/// The recording run or the calibration failed (the message says which).
pub fn calibrated_models(job: &Job, base_seed: u64) -> Result<crate::CalibrationConfig, String> {
    let mut s = scenario(job, base_seed, CALIBRATION_ITERATIONS);
    s.estimator.kind = EstimatorKind::Posit;
    s.filter.kind = FilterKind::None;
    s.controller.kind = ControllerKind::Nonlinear;
    s.controller.calibration_motion = true;
    let mut servo = s.build().map_err(|e| format!("the calibration run: {e}"))?;
    let episode = servo.run(s.stop_rule());
    let observations: Vec<_> =
        episode.steps.iter().filter(|k| !k.repeated_image).map(|k| k.observation.clone()).collect();
    let twists: Vec<_> = episode.steps.iter().map(|k| (k.command_stamp, k.twist)).collect();
    let log = pbvs_calibrate::Log { observations: &observations, twists: &twists };
    let options = pbvs_calibrate::CalibrationOptions::default();
    let c = pbvs_calibrate::calibrate(&[log], s.intrinsics(), &s.target_model(), &options)
        .map_err(|e| format!("the calibration: {e}"))?;
    Ok(crate::calibrate::compose(&s.calibration, &c, &options))
}

/// `l_from_o`: the frame the simulated world's true LEDs define, their rigid best fit to the
/// nominal model; `None` when they are the nominal ones (the frames coincide).
fn led_frame(s: &Scenario) -> Option<pbvs_core::Pose> {
    let nominal = s.target_model();
    let truth = crate::parts::plant(s).ok()?.true_target().clone();
    (truth != nominal).then(|| pbvs_core::rigid_fit(truth.points_in_object(), nominal.points_in_object()))?
}

/// Runs one job, with the nominal models or with `calibration` (its result).
///
/// # Panics
/// A sweep scenario that does not validate: a bug, since every one is built from the paper's
/// experiments with in-range levels (and a calibration's models are validated by `build`).
#[must_use]
pub fn run_job(
    job: &Job,
    base_seed: u64,
    iterations: usize,
    calibration: Option<&Result<crate::CalibrationConfig, String>>,
) -> Outcome {
    let mut s = scenario(job, base_seed, iterations);
    let models = match calibration {
        None => Models::Nominal,
        Some(Err(_)) => return Outcome::failed(Models::CalibrationFailed),
        Some(Ok(c)) => {
            s.calibration = c.clone();
            Models::Calibrated
        }
    };
    let Ok(mut servo) = s.build() else {
        assert!(models == Models::Calibrated, "the sweep's scenarios are valid");
        return Outcome::failed(Models::CalibrationFailed);
    };
    let mut summary = pbvs_control::SummaryBuilder::new();
    let (mut peak_v, mut peak_w) = (0.0f64, 0.0f64);
    let end = servo.run_streaming(s.stop_rule(), |step| {
        summary.push(&step);
        peak_v = peak_v.max(step.twist.linear.norm());
        peak_w = peak_w.max(step.twist.angular.norm().to_degrees());
        std::ops::ControlFlow::Continue(())
    });
    let summary = summary.finish(end.final_true_state.as_ref());
    let aborted = matches!(end.stop, StopReason::Aborted(_));
    let final_translation_m = summary.final_translation_error_m.unwrap_or(f64::NAN);
    let final_rotation_deg = summary.final_rotation_error_rad.map_or(f64::NAN, f64::to_degrees);
    // In the LEDs' frame: cd_from_c′ = cd_from_o · l_from_o · cd_from_o⁻¹ · cd_from_c.
    let in_led_frame = |l_from_o: pbvs_core::Pose| {
        end.final_true_state.as_ref().map_or((f64::NAN, f64::NAN), |x| {
            use pbvs_core::nalgebra::{Rotation3, UnitQuaternion};
            let rotation =
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(x.rotation));
            let cd_from_c = pbvs_core::Pose::from_parts(x.x.into(), rotation);
            let cd_from_o = s.desired.to_pose();
            let e = cd_from_o * l_from_o * cd_from_o.inverse() * cd_from_c;
            (e.translation.vector.norm(), e.rotation.angle().to_degrees())
        })
    };
    let (led_translation_m, led_rotation_deg) =
        led_frame(&s).map_or((final_translation_m, final_rotation_deg), in_led_frame);
    let succeeded = |t: f64, r: f64| !aborted && t < 0.01 && r < 1.0;
    Outcome {
        success: succeeded(final_translation_m, final_rotation_deg),
        success_in_led_frame: succeeded(led_translation_m, led_rotation_deg),
        iterations_to_1_percent: summary.iterations_to_1_percent,
        final_translation_m,
        final_rotation_deg,
        final_translation_led_frame_m: led_translation_m,
        final_rotation_led_frame_deg: led_rotation_deg,
        path_deviation_m: summary.max_path_deviation_m.unwrap_or(f64::NAN),
        peak_linear_m_per_s: peak_v,
        peak_angular_deg_per_s: peak_w,
        models,
    }
}

/// Why a sweep was refused before it started.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A setting out of its domain.
    #[error("{setting}: {message}")]
    Setting {
        /// The option.
        setting: &'static str,
        /// What is wrong.
        message: String,
    },
}

impl Options {
    /// The runs of this shard.
    #[must_use]
    pub fn shard_jobs(&self) -> usize {
        let (i, n) = self.shard;
        total_jobs(self.seeds).saturating_sub(i).div_ceil(n.max(1))
    }

    /// This shard's jobs, in index order.
    fn my_jobs(&self) -> Vec<Job> {
        let (i, n) = self.shard;
        (i..total_jobs(self.seeds)).step_by(n.max(1)).filter_map(|index| Job::at(index, self.seeds)).collect()
    }

    /// The calibrations this shard's jobs need (none unless [`Options::calibrated`]), each with
    /// its first job.
    fn my_calibrations(&self, jobs: &[Job]) -> Vec<(CalibrationKey, Job)> {
        let mut keys: BTreeMap<CalibrationKey, Job> = BTreeMap::new();
        if self.calibrated {
            for j in jobs.iter().filter(|j| j.axis.is_calibrated_model()) {
                keys.entry(calibration_key(j)).or_insert(*j);
            }
        }
        keys.into_iter().collect()
    }

    /// The work of this shard, what progress counts: its calibrations, then its runs.
    #[must_use]
    pub fn work_units(&self) -> usize {
        if self.calibrated {
            self.my_calibrations(&self.my_jobs()).len() + self.shard_jobs()
        } else {
            self.shard_jobs()
        }
    }

    /// Checks the settings, and that this shard's runs fit in one process, before any work.
    ///
    /// # Errors
    /// [`SweepError::Setting`] naming the option.
    pub fn check(&self) -> Result<(), SweepError> {
        let bad = |setting, message: String| Err(SweepError::Setting { setting, message });
        if self.seeds == 0 {
            return bad("--seeds", "must be ≥ 1".into());
        }
        if self.iterations == 0 || self.iterations > crate::MAX_ITERATIONS {
            return bad("--iterations", format!("must be in 1..={}", crate::MAX_ITERATIONS));
        }
        let total = total_jobs(self.seeds);
        let (i, n) = self.shard;
        if n == 0 || i >= n {
            return bad("--shard", format!("{i}/{n}: expected i/n with 0 ≤ i < n"));
        }
        if n > total {
            return bad("--shard", format!("{n} shards for {total} runs: at most one shard per run"));
        }
        let mine = self.shard_jobs();
        if mine > MAX_RUNS_PER_PROCESS {
            return bad(
                "--shard",
                format!(
                    "{mine} runs in one process (at most {MAX_RUNS_PER_PROCESS}): split the sweep with \
                     --shard i/n, n ≥ {}",
                    total.div_ceil(MAX_RUNS_PER_PROCESS)
                ),
            );
        }
        Ok(())
    }
}

/// Runs this shard's jobs. Returns `(job, outcome)` in index order.
///
/// # Errors
/// The settings do not pass [`Options::check`]; nothing has run then.
pub fn run(
    options: &Options,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<(Job, Outcome)>, SweepError> {
    options.check()?;
    let mine = options.my_jobs();
    let keys = options.my_calibrations(&mine);
    let total = keys.len() + mine.len();
    let calibrations: BTreeMap<CalibrationKey, Result<crate::CalibrationConfig, String>> = keys
        .iter()
        .map(|(key, _)| *key)
        .zip(parallel_map(
            &keys,
            options.threads,
            |(_, job)| calibrated_models(job, options.base_seed),
            |d| {
                progress(d, total);
            },
        ))
        .collect();
    let outcomes = parallel_map(
        &mine,
        options.threads,
        |j| run_job(j, options.base_seed, options.iterations, calibrations.get(&calibration_key(j))),
        |d| progress(keys.len() + d, total),
    );
    Ok(mine.into_iter().zip(outcomes).collect())
}

/// The per-run CSV header (what shards write and `--merge` reads).
pub const RUNS_HEADER: &str = "index,axis,level,estimator,filter,controller,run,models,success,success_led_frame,iterations_to_1pc,final_translation_m,final_rotation_deg,final_translation_led_frame_m,final_rotation_led_frame_deg,path_deviation_m,peak_linear_m_per_s,peak_angular_deg_per_s";

/// The fields of a runs line.
const RUNS_FIELDS: usize = 18;

/// What a runs file was made from: its first line, so that shards of different sweeps are not
/// merged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Provenance {
    /// Runs per cell.
    pub seeds: usize,
    /// Base seed.
    pub base_seed: u64,
    /// Iterations per run.
    pub iterations: usize,
    /// `(i, n)`.
    pub shard: (usize, usize),
    /// Calibrated models on the model axes.
    pub calibrated: bool,
}

impl Provenance {
    /// The provenance of a sweep's options.
    #[must_use]
    pub fn of(options: &Options) -> Self {
        Self {
            seeds: options.seeds,
            base_seed: options.base_seed,
            iterations: options.iterations,
            shard: options.shard,
            calibrated: options.calibrated,
        }
    }

    fn line(&self) -> String {
        format!(
            "# pbvs robustness runs v2: pbvs {} seeds={} base_seed={} iterations={} calibrated={} shard={}/{}",
            env!("CARGO_PKG_VERSION"),
            self.seeds,
            self.base_seed,
            self.iterations,
            u8::from(self.calibrated),
            self.shard.0,
            self.shard.1
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let rest = line.strip_prefix("# pbvs robustness runs v2: pbvs ")?;
        let (version, rest) = rest.split_once(' ')?;
        if version != env!("CARGO_PKG_VERSION") {
            return None;
        }
        let mut fields = rest.split(' ');
        let mut next = |key: &str| fields.next()?.strip_prefix(key)?.strip_prefix('=').map(str::to_owned);
        let seeds = next("seeds")?.parse().ok()?;
        let base_seed = next("base_seed")?.parse().ok()?;
        let iterations = next("iterations")?.parse().ok()?;
        let calibrated = match next("calibrated")?.as_str() {
            "0" => false,
            "1" => true,
            _ => return None,
        };
        let shard = next("shard")?;
        let (i, n) = shard.split_once('/')?;
        Some(Self { seeds, base_seed, iterations, shard: (i.parse().ok()?, n.parse().ok()?), calibrated })
    }
}

/// One line per run, in index order, after the provenance line and the header.
#[must_use]
pub fn runs_csv(provenance: &Provenance, results: &[(Job, Outcome)]) -> String {
    let mut out = format!("{}\n{RUNS_HEADER}\n", provenance.line());
    for (j, o) in results {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
            j.index,
            j.axis.name(),
            j.level,
            j.estimator.name(),
            j.filter.name(),
            j.controller.name(),
            j.run,
            o.models.name(),
            u8::from(o.success),
            u8::from(o.success_in_led_frame),
            o.iterations_to_1_percent.map_or(String::new(), |n| n.to_string()),
            o.final_translation_m,
            o.final_rotation_deg,
            o.final_translation_led_frame_m,
            o.final_rotation_led_frame_deg,
            o.path_deviation_m,
            o.peak_linear_m_per_s,
            o.peak_angular_deg_per_s
        );
    }
    out
}

fn parse_optional(s: &str) -> Result<Option<usize>, ()> {
    if s.is_empty() { Ok(None) } else { s.parse().map(Some).map_err(|_| ()) }
}

/// Reads shards' per-run CSVs back, checking that together they are one whole sweep: the same
/// provenance (version, seeds, base seed, iterations, shard count), every shard once, every row
/// the job its index names, `success` 0 or 1, every run once. Returns the runs in index order
/// and the merged provenance (shard 0/1).
///
/// # Errors
/// The first inconsistency, naming the file and line.
pub fn merge(texts: &[(String, String)]) -> Result<(Provenance, Vec<(Job, Outcome)>), String> {
    let mut all: BTreeMap<usize, (Job, Outcome)> = BTreeMap::new();
    let mut common: Option<Provenance> = None;
    let mut shards_seen = std::collections::BTreeSet::new();
    for (name, text) in texts {
        let mut lines = text.lines();
        let provenance = lines.next().and_then(Provenance::parse).ok_or_else(|| {
            format!("{name}: not a robustness runs file of this pbvs version (its first line differs)")
        })?;
        if lines.next() != Some(RUNS_HEADER) {
            return Err(format!("{name}: not a robustness runs file (its header differs)"));
        }
        match common {
            None => common = Some(provenance),
            Some(c)
                if (c.seeds, c.base_seed, c.iterations, c.calibrated, c.shard.1)
                    != (
                        provenance.seeds,
                        provenance.base_seed,
                        provenance.iterations,
                        provenance.calibrated,
                        provenance.shard.1,
                    ) =>
            {
                let models = |c: bool| if c { "calibrated" } else { "nominal" };
                return Err(format!(
                    "{name} is from another sweep (seeds {}, base seed {}, {} iterations, {} models, {} \
                     shards) than the first file (seeds {}, base seed {}, {} iterations, {} models, {} shards)",
                    provenance.seeds,
                    provenance.base_seed,
                    provenance.iterations,
                    models(provenance.calibrated),
                    provenance.shard.1,
                    c.seeds,
                    c.base_seed,
                    c.iterations,
                    models(c.calibrated),
                    c.shard.1
                ));
            }
            Some(_) => {}
        }
        if !shards_seen.insert(provenance.shard.0) {
            return Err(format!("{name}: shard {}/{} appears twice", provenance.shard.0, provenance.shard.1));
        }
        for (n, line) in lines.enumerate() {
            let bad = || format!("{name}, line {}: cannot read `{line}`", n + 3);
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != RUNS_FIELDS {
                return Err(bad());
            }
            let num = |i: usize| f[i].parse::<f64>().map_err(|_| bad());
            let index: usize = f[0].parse().map_err(|_| bad())?;
            let job = Job::at(index, provenance.seeds)
                .ok_or_else(|| format!("{name}: run {index} is not in this sweep"))?;
            if index % provenance.shard.1 != provenance.shard.0 {
                return Err(format!(
                    "{name}: run {index} does not belong to shard {}/{}",
                    provenance.shard.0, provenance.shard.1
                ));
            }
            let fields_match = Axis::parse(f[1]) == Some(job.axis)
                && num(2)?.to_bits() == job.level.to_bits()
                && EstimatorKind::from_name(f[3]) == Some(job.estimator)
                && FilterKind::from_name(f[4]) == Some(job.filter)
                && ControllerKind::from_name(f[5]) == Some(job.controller)
                && f[6].parse::<usize>().ok() == Some(job.run);
            if !fields_match {
                return Err(format!(
                    "{name}, line {}: run {index} does not describe the job of that index",
                    n + 3
                ));
            }
            let flag = |i: usize| match f[i] {
                "0" => Ok(false),
                "1" => Ok(true),
                other => Err(format!("{name}, line {}: success must be 0 or 1, got `{other}`", n + 3)),
            };
            let models = Models::parse(f[7]).ok_or_else(bad)?;
            let expected = if provenance.calibrated && job.axis.is_calibrated_model() {
                models != Models::Nominal
            } else {
                models == Models::Nominal
            };
            if !expected {
                return Err(format!(
                    "{name}, line {}: models `{}` in a sweep with {} models on the model axes",
                    n + 3,
                    f[7],
                    if provenance.calibrated { "calibrated" } else { "nominal" }
                ));
            }
            // A figure is a non-negative number, or NaN for a run that did not servo (no
            // figures); never infinite. A success is what its figures say it is.
            let (success, success_in_led_frame) = (flag(8)?, flag(9)?);
            let figure = |i: usize| {
                let v = num(i)?;
                if v.is_infinite() || v < 0.0 || (v.is_nan() && success) {
                    return Err(format!(
                        "{name}, line {}: `{}` is not a figure of {} run",
                        n + 3,
                        f[i],
                        if success { "a successful" } else { "a" }
                    ));
                }
                Ok(v)
            };
            let outcome = Outcome {
                success,
                success_in_led_frame,
                iterations_to_1_percent: parse_optional(f[10]).map_err(|()| bad())?,
                final_translation_m: figure(11)?,
                final_rotation_deg: figure(12)?,
                final_translation_led_frame_m: figure(13)?,
                final_rotation_led_frame_deg: figure(14)?,
                path_deviation_m: figure(15)?,
                peak_linear_m_per_s: figure(16)?,
                peak_angular_deg_per_s: figure(17)?,
                models,
            };
            let within = |t: f64, r: f64| t < 0.01 && r < 1.0;
            if (success && !within(outcome.final_translation_m, outcome.final_rotation_deg))
                || (success_in_led_frame
                    && !within(outcome.final_translation_led_frame_m, outcome.final_rotation_led_frame_deg))
            {
                return Err(format!(
                    "{name}, line {}: a success whose final error is not within 10 mm and 1°",
                    n + 3
                ));
            }
            if all.insert(index, (job, outcome)).is_some() {
                return Err(format!("{name}: run {index} appears twice"));
            }
        }
    }
    let provenance = common.ok_or("no runs file to merge")?;
    if let Some(missing) = (0..provenance.shard.1).find(|i| !shards_seen.contains(i)) {
        return Err(format!("shard {missing}/{} is missing: merge every shard", provenance.shard.1));
    }
    let total = total_jobs(provenance.seeds);
    if let Some(missing) = (0..total).find(|i| !all.contains_key(i)) {
        return Err(format!("run {missing} is missing: merge every shard"));
    }
    Ok((Provenance { shard: (0, 1), ..provenance }, all.into_values().collect()))
}

/// One cell: axis × level × estimator × filter × controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Axis.
    pub axis: Axis,
    /// Level.
    pub level: f64,
    /// `estimator + filter + controller`.
    pub combination: (EstimatorKind, FilterKind, ControllerKind),
    /// Runs.
    pub runs: usize,
    /// Fraction of successful runs (object frame).
    pub success_rate: f64,
    /// Fraction of successful runs in the LEDs' frame.
    pub success_rate_led_frame: f64,
    /// Runs whose calibration failed (counted as failures).
    pub calibration_failures: usize,
    /// Median iterations to 1 % over the runs that got there.
    pub median_iterations_to_1_percent: Option<f64>,
    /// Median final translation error (m), object frame.
    pub median_final_translation_m: f64,
    /// Median final translation error (m) in the LEDs' frame.
    pub median_final_translation_led_frame_m: f64,
    /// Median path deviation (m).
    pub median_path_deviation_m: f64,
    /// Median peak |V| (m/s).
    pub median_peak_linear_m_per_s: f64,
    /// Median peak |Ω| (°/s).
    pub median_peak_angular_deg_per_s: f64,
}

/// The cells of a whole sweep.
#[must_use]
pub fn cells(results: &[(Job, Outcome)]) -> Vec<Cell> {
    type Key = (Axis, u64, EstimatorKind, FilterKind, ControllerKind);
    let mut groups: Vec<(Key, Vec<Outcome>)> = Vec::new();
    for (j, o) in results {
        let key = (j.axis, j.level.to_bits(), j.estimator, j.filter, j.controller);
        match groups.last_mut() {
            Some((k, v)) if *k == key => v.push(*o),
            _ => groups.push((key, vec![*o])),
        }
    }
    groups
        .into_iter()
        .map(|((axis, level, e, f, c), v)| Cell {
            axis,
            level: f64::from_bits(level),
            combination: (e, f, c),
            runs: v.len(),
            success_rate: v.iter().filter(|o| o.success).count() as f64 / v.len() as f64,
            success_rate_led_frame: v.iter().filter(|o| o.success_in_led_frame).count() as f64
                / v.len() as f64,
            calibration_failures: v.iter().filter(|o| o.models == Models::CalibrationFailed).count(),
            median_iterations_to_1_percent: median(
                v.iter().filter_map(|o| o.iterations_to_1_percent.map(|n| n as f64)).collect(),
            ),
            median_final_translation_m: median(v.iter().map(|o| o.final_translation_m).collect())
                .unwrap_or(f64::NAN),
            median_final_translation_led_frame_m: median(
                v.iter().map(|o| o.final_translation_led_frame_m).collect(),
            )
            .unwrap_or(f64::NAN),
            median_path_deviation_m: median(v.iter().map(|o| o.path_deviation_m).collect())
                .unwrap_or(f64::NAN),
            median_peak_linear_m_per_s: median(v.iter().map(|o| o.peak_linear_m_per_s).collect())
                .unwrap_or(f64::NAN),
            median_peak_angular_deg_per_s: median(v.iter().map(|o| o.peak_angular_deg_per_s).collect())
                .unwrap_or(f64::NAN),
        })
        .collect()
}

/// The distinct combinations of `cells`, in first-seen order.
fn combinations<'a>(
    cells: impl Iterator<Item = &'a Cell>,
) -> Vec<(EstimatorKind, FilterKind, ControllerKind)> {
    let mut out = Vec::new();
    for c in cells {
        if !out.contains(&c.combination) {
            out.push(c.combination);
        }
    }
    out
}

fn combination_name(c: &(EstimatorKind, FilterKind, ControllerKind)) -> String {
    format!("{}+{}+{}", c.0.name(), c.1.name(), c.2.name())
}

/// The cells as CSV.
#[must_use]
pub fn cells_csv(cells: &[Cell]) -> String {
    let mut out = String::from(
        "axis,level,combination,runs,success_rate,success_rate_led_frame,calibration_failures,median_iterations_to_1pc,median_final_translation_m,median_final_translation_led_frame_m,median_path_deviation_m,median_peak_linear_m_per_s,median_peak_angular_deg_per_s\n",
    );
    for c in cells {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{:e},{:e},{:e},{:e},{:e}",
            c.axis.name(),
            c.level,
            combination_name(&c.combination),
            c.runs,
            c.success_rate,
            c.success_rate_led_frame,
            c.calibration_failures,
            c.median_iterations_to_1_percent.map_or(String::new(), |v| v.to_string()),
            c.median_final_translation_m,
            c.median_final_translation_led_frame_m,
            c.median_path_deviation_m,
            c.median_peak_linear_m_per_s,
            c.median_peak_angular_deg_per_s
        );
    }
    out
}

/// A short table: success rate per axis level for each combination (and its median iterations to
/// 1 %); for the LED-model axis also the success rate in the LEDs' own frame, for the hand-eye
/// axis the median path deviation; calibration failures counted below their axis.
#[must_use]
pub fn table(cells: &[Cell]) -> String {
    let mut out = String::new();
    let block = |out: &mut String, axis: Axis, title: &str, text: &dyn Fn(&Cell) -> String| {
        let _ = writeln!(out, "{} — {title}", axis.name());
        let levels = axis.levels();
        let _ = write!(out, "{:<28}", "");
        for l in levels {
            let _ = write!(out, "{:>11}", format!("{l}"));
        }
        let _ = writeln!(out);
        for combo in combinations(cells.iter().filter(|c| c.axis == axis)) {
            let _ = write!(out, "{:<28}", combination_name(&combo));
            for &l in levels {
                let c = cells.iter().find(|c| c.axis == axis && c.combination == combo && c.level == l);
                let _ = write!(out, "{:>11}", c.map_or("-".to_owned(), text));
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(out);
    };
    for axis in Axis::ALL {
        block(&mut out, axis, "success rate % (median iterations to 1 %)", &|c| {
            format!(
                "{:.0} ({})",
                100.0 * c.success_rate,
                c.median_iterations_to_1_percent.map_or("-".to_owned(), |n| format!("{n:.0}"))
            )
        });
        match axis {
            Axis::LedModel => block(&mut out, axis, "success rate % in the LEDs' own frame", &|c| {
                format!("{:.0}", 100.0 * c.success_rate_led_frame)
            }),
            Axis::HandEye => block(&mut out, axis, "median path deviation (mm)", &|c| {
                format!("{:.1}", 1e3 * c.median_path_deviation_m)
            }),
            _ => {}
        }
        let failures: usize = cells.iter().filter(|c| c.axis == axis).map(|c| c.calibration_failures).sum();
        if failures > 0 {
            let _ = writeln!(
                out,
                "{}: {failures} runs whose calibration failed, counted as failures\n",
                axis.name()
            );
        }
    }
    out
}

/// Writes `cells.csv` and one figure per axis (success rate and final error against the level)
/// into `dir`, each file atomically.
///
/// # Errors
/// A file cannot be written.
pub fn write(cells: &[Cell], dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let io = |p: &Path, e: std::io::Error| PlotError::Backend {
        path: p.display().to_string(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let mut written = Vec::new();
    let path = dir.join("cells.csv");
    crate::output::write(&path, cells_csv(cells).as_bytes()).map_err(|e| io(&path, e))?;
    written.push(path);
    for axis in Axis::ALL {
        let mine: Vec<&Cell> = cells.iter().filter(|c| c.axis == axis).collect();
        let combos = combinations(mine.iter().copied());
        let line = |combo: &(EstimatorKind, FilterKind, ControllerKind), f: &dyn Fn(&Cell) -> f64| Series {
            label: combination_name(combo),
            points: mine.iter().filter(|c| c.combination == *combo).map(|c| (c.level, f(c))).collect(),
        };
        // The non-linear law with every estimator and filter; then every controller with POSIT.
        let estimators: Vec<_> = combos.iter().filter(|c| c.2 == ControllerKind::Nonlinear).collect();
        let controllers: Vec<_> =
            combos.iter().filter(|c| c.0 == EstimatorKind::Posit && c.1 == FilterKind::None).collect();
        let panels = vec![
            Panel {
                title: "success rate, non-linear law".into(),
                x_label: axis.name().into(),
                y_label: "success (%)".into(),
                series: estimators.iter().map(|c| line(c, &|c| 100.0 * c.success_rate)).collect(),
                equal_axes: false,
            },
            Panel {
                title: "median final error, non-linear law".into(),
                x_label: axis.name().into(),
                y_label: "final error (mm)".into(),
                series: estimators.iter().map(|c| line(c, &|c| 1e3 * c.median_final_translation_m)).collect(),
                equal_axes: false,
            },
            Panel {
                title: "median path deviation, posit, by controller".into(),
                x_label: axis.name().into(),
                y_label: "deviation (mm)".into(),
                series: controllers.iter().map(|c| line(c, &|c| 1e3 * c.median_path_deviation_m)).collect(),
                equal_axes: false,
            },
        ];
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{}.{ext}", axis.name()));
            draw(&path, &format!("robustness: {}", axis.name()), &panels)?;
            written.push(path);
        }
    }
    Ok(written)
}

/// What [`bench()`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchResult {
    /// Episodes run.
    pub episodes: usize,
    /// Steps in all.
    pub steps: usize,
    /// Wall-clock time (s).
    pub seconds: f64,
    /// Threads used.
    pub threads: usize,
}

/// Times 10,000 episodes of 200 steps (POSIT + the non-linear law, 0.5 px, experiments 1 and 2
/// alternately) on `threads` threads.
#[must_use]
pub fn bench(threads: usize, progress: impl Fn(usize) + Sync) -> BenchResult {
    let start = std::time::Instant::now();
    let episodes: Vec<u64> = (0..10_000).collect();
    let steps: Vec<usize> = super::parallel_map(
        &episodes,
        threads,
        |&i| {
            let mut s = if i % 2 == 0 { Scenario::experiment_1() } else { Scenario::experiment_2() };
            s.sensor.noise_px = 0.5;
            s.sensor.seed = i;
            s.iterations = 200;
            let mut servo = s.build().expect("the bench scenarios are valid");
            servo.run_streaming(s.stop_rule(), |_| std::ops::ControlFlow::Continue(())).steps
        },
        progress,
    );
    BenchResult {
        episodes: episodes.len(),
        steps: steps.iter().sum(),
        seconds: start.elapsed().as_secs_f64(),
        threads: threads.clamp(1, super::MAX_THREADS),
    }
}

/// What a sweep command wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepOutput {
    /// The runs (this shard's, or the whole sweep's).
    pub runs: usize,
    /// The success table (the whole sweep only; empty for a shard).
    pub table: String,
    /// Files written, each complete.
    pub written: Vec<PathBuf>,
    /// Wall-clock time of the runs (s; 0 for a merge).
    pub seconds: f64,
}

/// Why a sweep command failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepCommandError {
    /// The settings.
    #[error("{0}")]
    Sweep(SweepError),
    /// The output directory.
    #[error("{0}")]
    Output(crate::output::OutputError),
    /// The shards do not make one sweep.
    #[error("{0}")]
    Merge(String),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}

fn io_error(path: &Path, e: &dyn std::fmt::Display) -> SweepCommandError {
    SweepCommandError::Io { path: path.display().to_string(), message: e.to_string() }
}

/// Runs the sweep (or this shard of it) and writes into `out`: `runs-i-of-n.csv` for a shard;
/// `runs.csv`, `cells.csv` and the figures for the whole sweep. Settings and the directory are
/// checked before any run.
///
/// # Errors
/// A [`SweepCommandError`]: settings, directory, or a file that cannot be written.
pub fn sweep(
    options: &Options,
    out: &Path,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<SweepOutput, SweepCommandError> {
    options.check().map_err(SweepCommandError::Sweep)?;
    crate::output::check_dir(out).map_err(SweepCommandError::Output)?;
    std::fs::create_dir_all(out).map_err(|e| io_error(out, &e))?;
    let start = std::time::Instant::now();
    let results = run(options, progress).map_err(SweepCommandError::Sweep)?;
    let seconds = start.elapsed().as_secs_f64();
    let provenance = Provenance::of(options);
    if options.shard.1 > 1 {
        let path = out.join(format!("runs-{}-of-{}.csv", options.shard.0, options.shard.1));
        crate::output::write(&path, runs_csv(&provenance, &results).as_bytes())
            .map_err(|e| io_error(&path, &e))?;
        return Ok(SweepOutput { runs: results.len(), table: String::new(), written: vec![path], seconds });
    }
    let mut output = finish(&provenance, &results, out)?;
    output.seconds = seconds;
    Ok(output)
}

/// Merges shards' runs files into `out` (`runs.csv`, `cells.csv`, the figures).
///
/// # Errors
/// A [`SweepCommandError`]: a file that cannot be read, shards that are not one sweep
/// ([`merge`]), or an output that cannot be written.
pub fn merge_files(paths: &[PathBuf], out: &Path) -> Result<SweepOutput, SweepCommandError> {
    crate::output::check_dir(out).map_err(SweepCommandError::Output)?;
    let mut texts = Vec::new();
    for p in paths {
        let text = std::fs::read_to_string(p).map_err(|e| io_error(p, &e))?;
        texts.push((p.display().to_string(), text));
    }
    let (provenance, results) = merge(&texts).map_err(SweepCommandError::Merge)?;
    std::fs::create_dir_all(out).map_err(|e| io_error(out, &e))?;
    finish(&provenance, &results, out)
}

fn finish(
    provenance: &Provenance,
    results: &[(Job, Outcome)],
    out: &Path,
) -> Result<SweepOutput, SweepCommandError> {
    let path = out.join("runs.csv");
    crate::output::write(&path, runs_csv(provenance, results).as_bytes()).map_err(|e| io_error(&path, &e))?;
    let cells = cells(results);
    let mut written = vec![path];
    written.extend(write(&cells, out).map_err(|e| io_error(out, &e))?);
    Ok(SweepOutput { runs: results.len(), table: table(&cells), written, seconds: 0.0 })
}
