//! # pbvs_lab — the application: scenarios, the factory of parts, runs, evaluation, experiments
//!
//! The lower crates are libraries of parts (`pbvs_core`'s traits and geometry, the estimators,
//! controllers, plants, logs and the smoother), each usable on its own. What turns them into
//! the experiments a visual-servoing user runs lives here, in one library between them and the
//! `pbvs` binary, so that the CLI is only argument parsing and printing, and every other program
//! (a test, a notebook-style example, a future servo node) can call the same functions:
//!
//! * [`Scenario`]: every parameter of a run, the paper's two experiments built in, TOML files
//!   validated against the models' range with the offending key named;
//! * [`parts`]: the one factory that turns a kind and its configuration into an estimator,
//!   filter, controller or simulated plant, used by every command;
//! * [`run`]: one closed-loop run with its outputs (table, per-step CSV, MCAP recording,
//!   figures), streamed in constant memory, interruptible, files replaced only when complete;
//! * [`evaluate`]: recorded logs replayed through estimator × filter combinations, scored
//!   against the ground truth or the batch smoother;
//! * [`experiments`]: the forward-motion study and the robustness sweep;
//! * [`report`], [`figures`], [`plot`]: tables, CSV, and PNG/SVG figures;
//! * [`generate`], [`import`], [`record`]: the shipped datasets, LED tracks from other trackers,
//!   and recording (pbvs JSON or a ROS 2 bag);
//! * [`logs`]: reading pbvs logs and ROS 2 bags with a topic map, and converting between them;
//! * [`output`]: checking output paths before work starts and writing them atomically.
//!
//! Frames: `w` world, `c` camera, `cd` desired camera, `o` object (the LED target).
//!
//! ```
//! let scenario = pbvs_lab::Scenario::experiment_1();
//! let episode = scenario.build()?.run(scenario.stop_rule());
//! let summary = pbvs_control::EpisodeSummary::of(&episode);
//! assert!(summary.final_translation_error_m.unwrap() < 1e-5);
//! # Ok::<(), pbvs_lab::ScenarioError>(())
//! ```

pub mod calibrate;
pub mod detect;
pub mod evaluate;
pub mod experiments;
pub mod figures;
pub mod generate;
pub mod imaging;
pub mod import;
mod kinds;
pub mod logs;
pub mod output;
pub mod parts;
pub mod plot;
pub mod record;
pub mod report;
pub mod run;
mod scenario;
pub mod serve;
pub mod stats;

pub use kinds::{ControllerKind, EstimatorKind, FilterKind, Kind, UnknownKind};
pub use scenario::{
    CalibrationConfig, CameraConfig, ControllerConfig, ESTIMATOR_TOLERANCE_RANGE, EstimatorConfig,
    FilterConfig, IDEAL_SENSOR_ASSUMED_NOISE_PX, LatencyCompensation, LatencyConfig,
    MAX_ESTIMATOR_ITERATIONS, MAX_ITERATIONS, PaperRow, RobotConfig, Scenario, ScenarioError, SensorConfig,
    SensorKind, ServoLoopDyn, SingularityConfig, StopConfig, TargetConfig, assumed_pixel_noise,
};
