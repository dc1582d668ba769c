//! `pbvs run --plot DIR`: the paper's figures for one run, as PNG and SVG.
//!
//! * `trajectory.{png,svg}` (Figs 4, 7): the camera's path in the desired camera frame, `x` of
//!   the true state, seen from above (x–z) and from the side (y–z), with the straight chord from
//!   the start to the goal;
//! * `state.{png,svg}` (Figs 5, 8): the components of `x` (m) and `y` against iterations, as the
//!   sensor measured them (the estimated state; the paper's curves);
//! * `control.{png,svg}` (Figs 6, 9): the control vector `U = (V, Ω)` against iterations.

use std::path::{Path, PathBuf};

use pbvs_control::{Episode, StepRecord};
use pbvs_core::{PbvsState, Twist, nalgebra::Vector3};

use crate::plot::{Panel, PlotError, Series, draw};

/// What the run figures draw, kept step by step: 15 numbers a step, not the whole records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// The true `x` of every state (`X_0 … X_N`), when the plant has ground truth.
    pub true_x: Vec<Vector3<f64>>,
    /// The estimated `(x, y)` of every step (`None` where there was no estimate).
    pub estimated: Vec<Option<(Vector3<f64>, Vector3<f64>)>>,
    /// The commanded twist of every step.
    pub twists: Vec<Twist>,
}

impl Trace {
    /// Adds a step.
    pub fn push(&mut self, step: &StepRecord) {
        if let Some(t) = &step.true_state {
            self.true_x.push(t.x);
        }
        self.estimated.push(step.estimated_state.map(|e| (e.x, e.y)));
        self.twists.push(step.twist);
    }

    /// Adds the state after the last step.
    pub fn finish(&mut self, final_true_state: Option<&PbvsState>) {
        if let Some(t) = final_true_state {
            self.true_x.push(t.x);
        }
    }

    /// The trace of a whole episode.
    #[must_use]
    pub fn of(episode: &Episode) -> Self {
        let mut t = Self::default();
        for s in &episode.steps {
            t.push(s);
        }
        t.finish(episode.final_true_state.as_ref());
        t
    }
}

fn series(label: &str, points: impl Iterator<Item = (f64, f64)>) -> Series {
    Series { label: label.to_owned(), points: points.collect() }
}

/// The three figures' panels: `[(file stem, title, panels)]`.
#[must_use]
pub fn run_panels(trace: &Trace, name: &str) -> Vec<(&'static str, String, Vec<Panel>)> {
    // The true path when the plant knows it, else the measured one.
    let (path_points, label): (Vec<Vector3<f64>>, &str) = if trace.true_x.is_empty() {
        (trace.estimated.iter().flatten().map(|e| e.0).collect(), "camera path (measured)")
    } else {
        (trace.true_x.clone(), "camera path")
    };
    let first = path_points.first().copied().unwrap_or_else(Vector3::zeros);
    let goal = Vector3::zeros();
    let path = |a: usize, b: usize, label: &str| {
        vec![
            series(label, path_points.iter().map(|x| (x[a], x[b]))),
            series("straight line to the goal", [(first[a], first[b]), (goal[a], goal[b])].into_iter()),
        ]
    };
    let trajectory = vec![
        Panel {
            title: "seen from above".into(),
            x_label: "x (m), desired camera frame".into(),
            y_label: "z (m)".into(),
            series: path(0, 2, label),
            equal_axes: true,
        },
        Panel {
            title: "seen from the side".into(),
            x_label: "y (m), desired camera frame".into(),
            y_label: "z (m)".into(),
            series: path(1, 2, label),
            equal_axes: true,
        },
    ];
    let k = |i: usize| i as f64;
    let measured = |f: fn(&(Vector3<f64>, Vector3<f64>)) -> f64| {
        trace.estimated.iter().enumerate().map(move |(i, s)| (k(i), s.as_ref().map_or(f64::NAN, f)))
    };
    let state = vec![
        Panel {
            title: "x: the camera position in the desired frame (measured)".into(),
            x_label: "iteration".into(),
            y_label: "x (m)".into(),
            series: vec![
                series("x₁", measured(|s| s.0.x)),
                series("x₂", measured(|s| s.0.y)),
                series("x₃", measured(|s| s.0.z)),
            ],
            equal_axes: false,
        },
        Panel {
            title: "y = sin θ · u: the orientation (measured)".into(),
            x_label: "iteration".into(),
            y_label: "y".into(),
            series: vec![
                series("y₁", measured(|s| s.1.x)),
                series("y₂", measured(|s| s.1.y)),
                series("y₃", measured(|s| s.1.z)),
            ],
            equal_axes: false,
        },
    ];
    let twist = |f: fn(&Twist) -> f64| trace.twists.iter().enumerate().map(move |(i, u)| (k(i), f(u)));
    let control = vec![
        Panel {
            title: "V: linear velocity of the camera (camera frame)".into(),
            x_label: "iteration".into(),
            y_label: "V (m/s)".into(),
            series: vec![
                series("Vx", twist(|u| u.linear.x)),
                series("Vy", twist(|u| u.linear.y)),
                series("Vz", twist(|u| u.linear.z)),
            ],
            equal_axes: false,
        },
        Panel {
            title: "Ω: angular velocity of the camera (camera frame)".into(),
            x_label: "iteration".into(),
            y_label: "Ω (°/s)".into(),
            series: vec![
                series("Ωx", twist(|u| u.angular.x.to_degrees())),
                series("Ωy", twist(|u| u.angular.y.to_degrees())),
                series("Ωz", twist(|u| u.angular.z.to_degrees())),
            ],
            equal_axes: false,
        },
    ];
    vec![
        ("trajectory", format!("{name}: camera trajectory (Figs 4, 7)"), trajectory),
        ("state", format!("{name}: the state X = (x, y) (Figs 5, 8)"), state),
        ("control", format!("{name}: the control vector U (Figs 6, 9)"), control),
    ]
}

/// The figures [`write_run_figures`] writes into a directory, as `(stem, extension)`.
pub const RUN_FIGURES: [&str; 3] = ["trajectory", "state", "control"];

/// Writes the run's figures into `dir` (created if needed), each as PNG and SVG; each file
/// appears only once drawn whole.
///
/// # Errors
/// The directory or a file cannot be written, or the run has no step to draw.
pub fn write_run_figures(trace: &Trace, name: &str, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if trace.twists.is_empty() {
        return Err(PlotError::Empty("the run has no steps".into()));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| PlotError::Backend { path: dir.display().to_string(), message: e.to_string() })?;
    let mut written = Vec::new();
    for (stem, title, panels) in run_panels(trace, name) {
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{stem}.{ext}"));
            draw(&path, &title, &panels)?;
            written.push(path);
        }
    }
    Ok(written)
}
