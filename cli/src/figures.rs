//! `pbvs run --plot DIR`: the paper's figures for one run, as PNG and SVG.
//!
//! * `trajectory.{png,svg}` (Figs 4, 7): the camera's path in the desired camera frame, `x` of
//!   the true state, seen from above (x–z) and from the side (y–z), with the straight chord from
//!   the start to the goal;
//! * `state.{png,svg}` (Figs 5, 8): the components of `x` (m) and `y` against iterations, as the
//!   sensor measured them (the estimated state; the paper's curves);
//! * `control.{png,svg}` (Figs 6, 9): the control vector `U = (V, Ω)` against iterations.

use std::path::{Path, PathBuf};

use pbvs_control::Episode;

use crate::plot::{Panel, PlotError, Series, draw};

fn series(label: &str, points: impl Iterator<Item = (f64, f64)>) -> Series {
    Series { label: label.to_owned(), points: points.collect() }
}

/// The three figures' panels: `[(file stem, title, panels)]`.
#[must_use]
pub fn run_panels(episode: &Episode, name: &str) -> Vec<(&'static str, String, Vec<Panel>)> {
    let truth: Vec<_> = episode.true_states().map(|s| s.x).collect();
    let first = truth[0];
    let goal = pbvs_core::nalgebra::Vector3::zeros();
    let path = |a: usize, b: usize, label: &str| {
        vec![
            series(label, truth.iter().map(|x| (x[a], x[b]))),
            series("straight line to the goal", [(first[a], first[b]), (goal[a], goal[b])].into_iter()),
        ]
    };
    let trajectory = vec![
        Panel {
            title: "seen from above".into(),
            x_label: "x (m), desired camera frame".into(),
            y_label: "z (m)".into(),
            series: path(0, 2, "camera path"),
            equal_axes: true,
        },
        Panel {
            title: "seen from the side".into(),
            x_label: "y (m), desired camera frame".into(),
            y_label: "z (m)".into(),
            series: path(1, 2, "camera path"),
            equal_axes: true,
        },
    ];
    let k = |i: usize| i as f64;
    let measured = |f: fn(&pbvs_core::PbvsState) -> f64| {
        episode
            .steps
            .iter()
            .enumerate()
            .map(move |(i, s)| (k(i), s.estimated_state.as_ref().map_or(f64::NAN, f)))
    };
    let state = vec![
        Panel {
            title: "x: the camera position in the desired frame (measured)".into(),
            x_label: "iteration".into(),
            y_label: "x (m)".into(),
            series: vec![
                series("x₁", measured(|s| s.x.x)),
                series("x₂", measured(|s| s.x.y)),
                series("x₃", measured(|s| s.x.z)),
            ],
            equal_axes: false,
        },
        Panel {
            title: "y = sin θ · u: the orientation (measured)".into(),
            x_label: "iteration".into(),
            y_label: "y".into(),
            series: vec![
                series("y₁", measured(|s| s.y.x)),
                series("y₂", measured(|s| s.y.y)),
                series("y₃", measured(|s| s.y.z)),
            ],
            equal_axes: false,
        },
    ];
    let twist = |f: fn(&pbvs_core::Twist) -> f64| {
        episode.steps.iter().enumerate().map(move |(i, s)| (k(i), f(&s.twist)))
    };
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

/// Writes the run's figures into `dir` (created if needed), each as PNG and SVG.
///
/// # Errors
/// The directory or a file cannot be written, or the run has no step to draw.
pub fn write_run_figures(episode: &Episode, name: &str, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| PlotError::Backend { path: dir.display().to_string(), message: e.to_string() })?;
    if episode.steps.is_empty() {
        return Err(PlotError::Empty("the run has no steps".into()));
    }
    let mut written = Vec::new();
    for (stem, title, panels) in run_panels(episode, name) {
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{stem}.{ext}"));
            draw(&path, &title, &panels)?;
            written.push(path);
        }
    }
    Ok(written)
}
