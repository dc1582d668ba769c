//! # pbvs_cli — scenarios, reports and the `pbvs` binary
//!
//! A [`Scenario`] holds every parameter of a run: the initial and desired situations, the camera,
//! the target, the sensor noise and seed, the estimator, the controller and the stop rule. The
//! paper's two experiments are built in ([`Scenario::experiment`]); any scenario can be read from
//! TOML ([`Scenario::from_toml`]), where unknown keys and bad values are errors naming the key.
//!
//! ```
//! let scenario = pbvs_cli::Scenario::experiment(1).unwrap();
//! let episode = scenario.build().run(scenario.stop_rule());
//! let summary = pbvs_control::EpisodeSummary::of(&episode);
//! assert!(summary.final_translation_error_m < 1e-5);
//! ```

pub mod evaluate;
pub mod experiments;
pub mod figures;
pub mod generate;
pub mod import;
pub mod plot;
pub mod record;
pub mod report;
mod scenario;

pub use scenario::{
    CameraConfig, ControllerConfig, ControllerKind, EstimatorConfig, EstimatorKind, FilterConfig, FilterKind,
    PaperRow, RobotConfig, Scenario, ScenarioError, SensorConfig, ServoLoopDyn, SingularityConfig,
    SituationConfig, StopConfig, TargetConfig, TwistHoldConfig,
};
