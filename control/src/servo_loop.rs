//! The common loop: plant → sensor → estimator → filter → controller → plant.
//!
//! Each iteration `k` (period `T`):
//!
//! ```text
//! t_k           = plant.now()                      (the command instant)
//! observation_k = plant.observe()                  (image exposed at s_k ≤ t_k)
//! measured_k    = filter.update(estimator.estimate(observation_k))     (a pose at s_k)
//! estimate_k    = history.propagate(measured_k, t_k)                  (moved to t_k)
//! U_k           = controller.command(estimate_k, T)
//! U_k'          = plant.step(U_k, T)               (held for T; U_k' what the robot was given)
//! history, estimator, filter ← (t_k, U_k')         (the control input of tracking models)
//! ```
//!
//! **Latency.** An image is old when the command leaves: exposure, transfer and processing take
//! tens of milliseconds. With [`Latency::FromStamps`] (the default) the image's stamp is its
//! exposure instant on the plant's clock; the estimators and filters fuse it at that stamp
//! (their motion models integrate the twists commanded since, from a [`TwistHistory`]), and
//! the loop moves the pose from the stamp to the command instant along the same twists before
//! the controller sees it, so the command is computed for the pose it will act on. For a static
//! target this is exact up to the robot's execution error. [`Latency::Assumed`] takes the age
//! of every image from configuration instead (a camera that stamps on arrival, or a plant
//! without a clock); `Assumed { latency_s: 0.0 }` is the uncompensated loop, which acts on every
//! pose as if it were current.
//!
//! **When the estimator fails** on a frame, the loop asks the filter for a prediction
//! ([`PoseFilter::predict`]); if there is none (the passthrough filter has none) the robot is sent
//! the zero twist for that period. The failure is recorded in the step. After
//! `max_consecutive_failures` failed frames in a row the episode stops with
//! [`LoopError::TooManyFailures`]. A `NotConverged` estimate counts as a failure: the loop never
//! acts on a pose the estimator itself did not accept. Plant, filter and controller errors stop the
//! episode at once. Nothing recorded is lost: the [`Episode`] keeps every step up to the stop.
//!
//! **Ground truth** is recorded when the plant has it (a simulator, [`Plant::ground_truth`]); a
//! real robot's steps carry `true_state: None`.
//!
//! **Memory.** [`ServoLoop::run`] keeps every step; [`ServoLoop::run_streaming`] hands each
//! step to the caller and keeps none, so a run of any length needs constant memory, and the
//! caller can end it early (an interrupt) with [`ControlFlow::Break`].

use std::borrow::Cow;
use std::ops::ControlFlow;

use pbvs_core::{
    ControlOutput, Controller, EstimateError, Observation, PbvsState, Plant, PoseEstimate, PoseEstimator,
    PoseFilter, Timestamp, Twist, TwistHistory,
};

use crate::LoopError;

/// When an episode ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopRule {
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop once the estimated `‖x‖` is below this (m) — and the rotation test holds, if set.
    pub translation_tol_m: Option<f64>,
    /// Stop once the estimated θ is below this (rad) — and the translation test holds, if set.
    pub rotation_tol_rad: Option<f64>,
}

impl StopRule {
    /// Run exactly `max_iterations` iterations.
    #[must_use]
    pub fn iterations(max_iterations: usize) -> Self {
        Self { max_iterations, translation_tol_m: None, rotation_tol_rad: None }
    }

    /// Also stop when the estimated error is within both tolerances (a `None` test is skipped;
    /// with both `None` the rule never converges early).
    #[must_use]
    pub fn until_converged(mut self, translation_tol_m: Option<f64>, rotation_tol_rad: Option<f64>) -> Self {
        self.translation_tol_m = translation_tol_m;
        self.rotation_tol_rad = rotation_tol_rad;
        self
    }

    fn converged(&self, control: &ControlOutput) -> bool {
        if self.translation_tol_m.is_none() && self.rotation_tol_rad.is_none() {
            return false;
        }
        self.translation_tol_m.is_none_or(|tol| control.translation_error_m < tol)
            && self.rotation_tol_rad.is_none_or(|tol| control.rotation_error_rad < tol)
    }
}

/// How the loop places images and commands in time (see the module's documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Latency {
    /// Every image's stamp is its exposure instant on the plant's clock ([`Plant::now`]); the
    /// latency is measured, image by image, as `now − stamp`. A plant without a clock is refused
    /// ([`LoopError::NoClock`]).
    #[default]
    FromStamps,
    /// Every image is `latency_s` old at the command instant, whatever its stamp says: it is
    /// fused at `now − latency_s` (for a plant without a clock, the command instant is the
    /// stamp + `latency_s`). `0` is the uncompensated loop.
    Assumed {
        /// The images' age at the command instant (s).
        latency_s: f64,
    },
}

/// Why an episode ended.
#[derive(Clone, Debug)]
pub enum StopReason {
    /// The iteration cap was reached.
    MaxIterations,
    /// The stop rule's tolerances were met at the recorded iteration.
    Converged,
    /// The caller stopped the run (e.g. on SIGINT) after the last recorded step.
    Interrupted,
    /// An error stopped the loop.
    Aborted(LoopError),
}

/// What happened in one iteration.
#[derive(Clone, Debug)]
pub struct StepRecord {
    /// Iteration index.
    pub k: usize,
    /// Time of the image (its exposure instant, as the plant stamped it).
    pub stamp: Timestamp,
    /// The command instant: when the twist took effect, and the time of [`StepRecord::estimate`].
    pub command_stamp: Timestamp,
    /// Whether the plant gave the previous step's image again (same stamp): its estimate was
    /// moved to this command instant, not estimated again (a recorder writes the image once).
    pub repeated_image: bool,
    /// True state `X` before the command, when the plant knows it.
    pub true_state: Option<PbvsState>,
    /// Number of LEDs in the image.
    pub visible_points: usize,
    /// The image's LED points as the estimator saw them (with the plant's ground truth).
    pub observation: Observation,
    /// The (filtered) pose the controller acted on, if any: moved from the image's stamp to the
    /// command instant along the commanded twists (its `stamp` is the command instant).
    pub estimate: Option<PoseEstimate>,
    /// `X` of that estimate.
    pub estimated_state: Option<PbvsState>,
    /// Whether the estimate is a filter prediction standing in for a failed frame.
    pub predicted: bool,
    /// The estimator's error on this frame, if it failed.
    pub estimator_error: Option<EstimateError>,
    /// The controller's output (None when the robot was stopped for lack of a pose).
    pub control: Option<ControlOutput>,
    /// The twist the robot was given (the command, unless the plant's safety layer changed it).
    pub twist: Twist,
}

/// A whole run: every step, the state after the last one, and why it stopped.
#[derive(Clone, Debug)]
pub struct Episode {
    /// One record per iteration.
    pub steps: Vec<StepRecord>,
    /// True state after the last executed command, when the plant knows it.
    pub final_true_state: Option<PbvsState>,
    /// Why the run ended.
    pub stop: StopReason,
    /// Sampling period (s).
    pub dt_secs: f64,
}

impl Episode {
    /// The true states `X_0 … X_N` (the last is [`Episode::final_true_state`]); empty when the
    /// plant has no ground truth.
    pub fn true_states(&self) -> impl Iterator<Item = &PbvsState> {
        self.steps.iter().filter_map(|s| s.true_state.as_ref()).chain(self.final_true_state.as_ref())
    }
}

/// How a streamed run ([`ServoLoop::run_streaming`]) ended; its steps went to the caller.
#[derive(Clone, Debug)]
pub struct RunEnd {
    /// Steps run (and handed over).
    pub steps: usize,
    /// True state after the last executed command, when the plant knows it.
    pub final_true_state: Option<PbvsState>,
    /// Why the run ended.
    pub stop: StopReason,
    /// Sampling period (s).
    pub dt_secs: f64,
}

/// The servo loop over any plant, estimator, filter and controller (also `Box<dyn …>`).
#[derive(Debug)]
pub struct ServoLoop<P, E, F, C> {
    /// The robot and camera.
    pub plant: P,
    /// The pose estimator.
    pub estimator: E,
    /// The pose filter.
    pub filter: F,
    /// The controller.
    pub controller: C,
    dt_secs: f64,
    max_consecutive_failures: usize,
    latency: Latency,
    history: TwistHistory,
    last_fused: Option<(Timestamp, PoseEstimate)>,
}

impl<P: Plant, E: PoseEstimator, F: PoseFilter, C: Controller> ServoLoop<P, E, F, C> {
    /// Wires the four parts with the paper's 80 ms period.
    #[must_use]
    pub fn new(plant: P, estimator: E, filter: F, controller: C) -> Self {
        Self {
            plant,
            estimator,
            filter,
            controller,
            dt_secs: 0.08,
            max_consecutive_failures: 10,
            latency: Latency::default(),
            history: TwistHistory::default(),
            last_fused: None,
        }
    }

    /// How images and commands are placed in time. Default: [`Latency::FromStamps`].
    #[must_use]
    pub fn latency(mut self, latency: Latency) -> Self {
        self.latency = latency;
        self
    }

    /// Sampling period (s). Default: 0.08, the paper's (twice the 40 ms image time).
    #[must_use]
    pub fn dt_secs(mut self, dt_secs: f64) -> Self {
        self.dt_secs = dt_secs;
        self
    }

    /// Failed frames in a row before the episode is aborted. Default: 10 (0.8 s at 80 ms).
    #[must_use]
    pub fn max_consecutive_failures(mut self, n: usize) -> Self {
        self.max_consecutive_failures = n.max(1);
        self
    }

    fn true_state(&self) -> Option<PbvsState> {
        self.plant.ground_truth().map(|g| PbvsState::from_poses(self.controller.cd_from_o(), &g.c_from_o()))
    }

    /// Runs one iteration and returns its record.
    ///
    /// # Errors
    /// Any [`LoopError`] except `TooManyFailures` (counted by [`ServoLoop::run`]).
    pub fn step(&mut self, k: usize) -> Result<StepRecord, LoopError> {
        let true_state = self.true_state();
        let observation = self.plant.observe()?;
        let clock = self.plant.now();
        let (now, fused) = match self.latency {
            Latency::FromStamps => (clock.ok_or(LoopError::NoClock)?, Cow::Borrowed(&observation)),
            Latency::Assumed { latency_s } => {
                let age = Timestamp::from_secs(latency_s).0;
                let now = clock.unwrap_or(Timestamp(observation.stamp.0.saturating_add(age)));
                let stamp = Timestamp(now.0.saturating_sub(age));
                if stamp == observation.stamp {
                    (now, Cow::Borrowed(&observation))
                } else {
                    (now, Cow::Owned(Observation { stamp, ..observation.clone() }))
                }
            }
        };
        // The same image again (a camera slower than the loop, or out of phase with it): the
        // estimate it gave is moved on, not estimated and fused a second time.
        let repeated =
            self.last_fused.as_ref().filter(|(stamp, _)| *stamp == observation.stamp).map(|(_, e)| e.clone());
        let repeated_image = repeated.is_some();
        let (measured, predicted, estimator_error) = match repeated {
            Some(e) => (Some(e), false, None),
            None => match self.estimator.estimate(&fused) {
                Ok(raw) => {
                    let filtered = self.filter.update(&raw)?;
                    self.last_fused = Some((observation.stamp, filtered.clone()));
                    (Some(filtered), false, None)
                }
                Err(error) => {
                    let prediction = self.filter.predict(fused.stamp);
                    let predicted = prediction.is_some();
                    (prediction, predicted, Some(error))
                }
            },
        };
        let estimate = measured.map(|m| self.history.propagate(&m, now));
        let cd_from_o = *self.controller.cd_from_o();
        let (control, twist) = match &estimate {
            Some(e) => {
                let out = self.controller.command(e, self.dt_secs)?;
                (Some(out), out.twist)
            }
            None => (None, Twist::zero()),
        };
        // What the robot was given (a plant's safety layer may hold or limit the command) is what
        // the motion models integrate.
        let twist = self.plant.step(&twist, self.dt_secs)?;
        self.history.push(now, twist);
        self.estimator.apply_camera_motion(&twist, now, self.dt_secs);
        self.filter.apply_camera_motion(&twist, now, self.dt_secs);
        Ok(StepRecord {
            k,
            stamp: observation.stamp,
            command_stamp: now,
            repeated_image,
            true_state,
            visible_points: observation.points.len(),
            observation,
            estimated_state: estimate.as_ref().map(|e| PbvsState::from_poses(&cd_from_o, &e.c_from_o)),
            estimate,
            predicted,
            estimator_error,
            control,
            twist,
        })
    }

    /// Runs until the stop rule, or an error; never panics, and keeps every step.
    pub fn run(&mut self, rule: StopRule) -> Episode {
        self.run_with(rule, |_| {})
    }

    /// As [`ServoLoop::run`], calling `on_step` with each record as soon as it exists (a recorder
    /// streams it to disk, so a run killed half way leaves what it had done).
    pub fn run_with(&mut self, rule: StopRule, mut on_step: impl FnMut(&StepRecord)) -> Episode {
        // Grows with the steps actually run (an iteration cap is not a promise to reach it).
        let mut steps = Vec::with_capacity(rule.max_iterations.min(1024));
        let end = self.run_streaming(rule, |record| {
            on_step(&record);
            steps.push(record);
            ControlFlow::Continue(())
        });
        Episode { steps, final_true_state: end.final_true_state, stop: end.stop, dt_secs: end.dt_secs }
    }

    /// Runs until the stop rule, an error, or `on_step` returning [`ControlFlow::Break`]
    /// ([`StopReason::Interrupted`]), handing each step to `on_step` and keeping none: the
    /// memory does not grow with the run.
    pub fn run_streaming(
        &mut self,
        rule: StopRule,
        mut on_step: impl FnMut(StepRecord) -> ControlFlow<()>,
    ) -> RunEnd {
        let mut failures = 0;
        let mut stop = StopReason::MaxIterations;
        let mut steps = 0;
        for k in 0..rule.max_iterations {
            let record = match self.step(k) {
                Ok(record) => record,
                Err(error) => {
                    stop = StopReason::Aborted(error);
                    break;
                }
            };
            steps += 1;
            let converged = record.control.as_ref().is_some_and(|c| rule.converged(c));
            let too_many = match &record.estimator_error {
                Some(error) => {
                    failures += 1;
                    (failures >= self.max_consecutive_failures).then(|| error.clone())
                }
                None => {
                    failures = 0;
                    None
                }
            };
            let flow = on_step(record);
            if let Some(last) = too_many {
                stop = StopReason::Aborted(LoopError::TooManyFailures { consecutive: failures, last });
                break;
            }
            if converged {
                stop = StopReason::Converged;
                break;
            }
            if flow.is_break() {
                stop = StopReason::Interrupted;
                break;
            }
        }
        RunEnd { steps, final_true_state: self.true_state(), stop, dt_secs: self.dt_secs }
    }
}
