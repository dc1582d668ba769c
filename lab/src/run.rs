//! One closed-loop run of a scenario with its outputs: the summary table, a CSV row per step, an
//! MCAP recording and the paper's figures.
//!
//! * **Checked first.** Every output path is checked before the loop starts (directories exist,
//!   no two outputs are the same file, the figure directory is a directory).
//! * **Constant memory.** The loop streams each step into the summary, the CSV and the recorder
//!   and keeps none; only the figures keep a compact [`Trace`] (15 numbers a step), and only when
//!   they are asked for.
//! * **Nothing lost.** Each file is written under a temporary name and moved to its path once
//!   complete: a failed output leaves the old file in place, and the others are still written.
//! * **Interruptible.** When `cancel()` returns true (SIGINT, SIGTERM) the loop stops after the
//!   current step, and the outputs are finished as for any other end.

use std::io::Write as _;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use pbvs_control::{EpisodeSummary, StopReason, SummaryBuilder};

use crate::figures::{Trace, write_run_figures};
use crate::output::{self, AtomicFile, OutputError};
use crate::record::Recorder;
use crate::report;
use crate::{Scenario, ScenarioError};

/// Where a run writes, besides the table.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outputs {
    /// One CSV row per iteration.
    pub csv: Option<PathBuf>,
    /// The run as an MCAP log.
    pub record: Option<PathBuf>,
    /// The log's format: pbvs JSON or a ROS 2 bag.
    pub record_format: pbvs_datasets::LogFormat,
    /// A directory for the figures.
    pub plot: Option<PathBuf>,
}

impl Outputs {
    /// Checks every path before work starts.
    ///
    /// # Errors
    /// The first [`OutputError`].
    pub fn check(&self) -> Result<(), OutputError> {
        for path in self.csv.iter().chain(&self.record) {
            output::check_file(path, &[])?;
        }
        if let Some(dir) = &self.plot {
            output::check_dir(dir)?;
        }
        let files: Vec<&Path> = self.csv.iter().chain(&self.record).map(PathBuf::as_path).collect();
        output::check_distinct(&files)?;
        // Figures go into the directory as trajectory.png, …: not over the other outputs.
        if let Some(dir) = &self.plot {
            for stem in crate::figures::RUN_FIGURES {
                for ext in ["png", "svg"] {
                    let figure = dir.join(format!("{stem}.{ext}"));
                    let mut all = files.clone();
                    all.push(&figure);
                    output::check_distinct(&all)?;
                }
            }
        }
        Ok(())
    }
}

/// Why a run did not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The scenario is invalid.
    #[error("invalid scenario: {0}")]
    Scenario(ScenarioError),
    /// An output path is refused.
    #[error("{0}")]
    Output(OutputError),
    /// An output could not be created.
    #[error("creating {path}: {message}")]
    Create {
        /// The path.
        path: String,
        /// What failed.
        message: String,
    },
}

/// What a run did.
#[derive(Debug)]
pub struct RunOutcome {
    /// The paper's figures of merit.
    pub summary: EpisodeSummary,
    /// How it ended.
    pub stop: StopReason,
    /// The files written, each complete.
    pub written: Vec<PathBuf>,
    /// Outputs that failed after the run started (their paths keep their old contents).
    pub output_errors: Vec<String>,
    /// Things to tell the user that are not errors.
    pub warnings: Vec<String>,
}

impl RunOutcome {
    /// The table `pbvs run` prints.
    #[must_use]
    pub fn table(&self, scenario: &Scenario) -> String {
        report::table(scenario, &self.summary, &self.stop)
    }
}

/// Runs `scenario` to its stop rule (or until `cancel()` returns true), writing `outputs`.
///
/// # Errors
/// A [`RunError`] before the loop starts: the scenario is invalid, an output path is refused or
/// cannot be created. Errors after that are in [`RunOutcome::output_errors`].
pub fn run(
    scenario: &Scenario,
    outputs: &Outputs,
    cancel: &dyn Fn() -> bool,
) -> Result<RunOutcome, RunError> {
    scenario.validate().map_err(RunError::Scenario)?;
    outputs.check().map_err(RunError::Output)?;
    let create_error = |path: &Path, e: &dyn std::fmt::Display| RunError::Create {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let mut csv = match &outputs.csv {
        Some(path) => {
            let mut file = AtomicFile::create(path).map_err(|e| create_error(path, &e))?;
            let handle = file.take_file().ok_or_else(|| create_error(path, &"no file"))?;
            let mut w = std::io::BufWriter::new(handle);
            writeln!(w, "{}", report::CSV_HEADER).map_err(|e| create_error(path, &e))?;
            Some((file, w, None::<std::io::Error>))
        }
        None => None,
    };
    let mut recorder = match &outputs.record {
        Some(path) => Some(
            Recorder::create(path, scenario, outputs.record_format).map_err(|e| create_error(path, &e))?,
        ),
        None => None,
    };
    // An image sensor's images go into the recording beside the points detected in them.
    let sink = (recorder.is_some() && scenario.sensor.model == crate::SensorKind::Image)
        .then(crate::imaging::ImageSink::default);
    let mut servo = match &sink {
        Some(sink) => {
            let plant = crate::parts::image_plant(scenario)
                .map_err(RunError::Scenario)?
                .with_image_sink(sink.clone());
            scenario.build_with_plant(Box::new(plant))
        }
        None => scenario.build().map_err(RunError::Scenario)?,
    };
    let mut summary = SummaryBuilder::new();
    let mut trace = outputs.plot.as_ref().map(|_| Trace::default());
    let end = servo.run_streaming(scenario.stop_rule(), |step| {
        summary.push(&step);
        if let Some(t) = &mut trace {
            t.push(&step);
        }
        if let Some((_, w, error)) = &mut csv
            && error.is_none()
            && let Err(e) = report::write_csv_row(&step, w)
        {
            *error = Some(e);
        }
        if let Some(r) = &mut recorder {
            r.step(&step, sink.as_ref().and_then(crate::imaging::ImageSink::take));
        }
        if cancel() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    });
    let summary = summary.finish(end.final_true_state.as_ref());
    let mut outcome = RunOutcome {
        summary,
        stop: end.stop,
        written: Vec::new(),
        output_errors: Vec::new(),
        warnings: Vec::new(),
    };
    if let (Some(r), Some(path)) = (recorder, &outputs.record) {
        match r.finish() {
            Ok(()) => outcome.written.push(path.clone()),
            Err(e) => outcome.output_errors.push(format!("writing {}: {e}", path.display())),
        }
    }
    if let (Some((file, mut w, error)), Some(path)) = (csv, &outputs.csv) {
        let result = match error {
            Some(e) => Err(e),
            None => w.flush().and_then(|()| w.into_inner().map_err(|e| e.into_error())).map(drop),
        };
        match result.and_then(|()| file.commit()) {
            Ok(()) => outcome.written.push(path.clone()),
            Err(e) => outcome.output_errors.push(format!("writing {}: {e}", path.display())),
        }
    }
    if let (Some(mut t), Some(dir)) = (trace, &outputs.plot) {
        t.finish(end.final_true_state.as_ref());
        if t.twists.is_empty() {
            outcome.warnings.push(format!("no figures in {}: the run has no step to draw", dir.display()));
        } else {
            match write_run_figures(&t, &scenario.name, dir) {
                Ok(files) => outcome.written.extend(files),
                Err(e) => outcome.output_errors.push(format!("drawing into {}: {e}", dir.display())),
            }
        }
    }
    Ok(outcome)
}
