//! The paper's table and the per-iteration CSV.

use std::fmt::Write as _;
use std::io::{self, Write};

use pbvs_control::{EpisodeSummary, StepRecord, StopReason};
use pbvs_core::{Situation, nalgebra::Vector3};

use crate::{Kind, PaperRow, Scenario};

fn triple(v: &Vector3<f64>) -> String {
    format!("({:.3}, {:.3}, {:.3})", v.x, v.y, v.z)
}

fn iterations(n: Option<usize>, dt_secs: f64, truth: bool) -> String {
    match n {
        _ if !truth => "no ground truth".to_owned(),
        None => "not reached".to_owned(),
        Some(0) => "0 (already there at the start)".to_owned(),
        Some(k) => format!("{k} ({:.2} s)", k as f64 * dt_secs),
    }
}

fn situation(s: &Situation) -> String {
    let fmt = |v: f64| {
        let r = format!("{v:.3}");
        let r = r.trim_end_matches('0').trim_end_matches('.');
        if r == "-0" { "0".to_owned() } else { r.to_owned() }
    };
    format!(
        "({}, {}, {} m, {}, {}, {}°)",
        fmt(s.x_m),
        fmt(s.y_m),
        fmt(s.z_m),
        fmt(s.roll_deg),
        fmt(s.pitch_deg),
        fmt(s.yaw_deg)
    )
}

/// The table `pbvs run` prints: the scenario, then the paper's figures of merit beside the
/// paper's values when the scenario is one of its experiments, then how the run ended.
#[must_use]
pub fn table(scenario: &Scenario, s: &EpisodeSummary, stop: &StopReason) -> String {
    let paper: Option<PaperRow> = scenario.paper_row();
    let c = &scenario.controller;
    let dt_secs = scenario.dt_secs;
    let truth = s.x0_true.is_some();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "pbvs run · {}: c_from_o {} → cd_from_o {}",
        scenario.name,
        situation(&scenario.initial),
        situation(&scenario.desired)
    );
    let image = scenario.sensor.model == crate::SensorKind::Image;
    let sensor = if image {
        let e = &scenario.image.render;
        format!(
            "sensor image ({}-bit, exposure {} ms, PSF {} px; seed {})",
            e.sensor.bit_depth,
            e.exposure.duration_s * 1e3,
            e.optics.psf_sigma_px,
            scenario.sensor.seed
        )
    } else {
        format!("noise {} px (seed {})", scenario.sensor.noise_px, scenario.sensor.seed)
    };
    let _ = writeln!(
        out,
        "estimator {}{} · filter {} · controller {} (gain {}) · T = {} ms · {sensor} · {} iterations",
        scenario.estimator.kind.name(),
        if image {
            " (detected LEDs, matched)"
        } else if scenario.sensor.unlabeled {
            " (unlabeled LEDs, matched)"
        } else {
            ""
        },
        scenario.filter.kind.name(),
        c.kind.name(),
        c.gain,
        dt_secs * 1e3,
        s.iterations
    );
    let _ = writeln!(out);
    let row = |out: &mut String, label: &str, value: String, reference: &str| {
        let line = format!("{label:<34}{value:<34}{reference}");
        let _ = writeln!(out, "{}", line.trim_end());
    };
    row(&mut out, "", "this run".into(), if paper.is_some() { "paper" } else { "" });
    let measured_x = s.x0_measured.map_or_else(|| "no estimate".into(), |x| triple(&x));
    let measured_y = s.y0_measured.map_or_else(|| "no estimate".into(), |y| triple(&y));
    let px = paper.map(|p| triple(&Vector3::from(p.x0))).unwrap_or_default();
    let py = paper.map(|p| triple(&Vector3::from(p.y0))).unwrap_or_default();
    let no_truth = || "no ground truth".to_owned();
    row(&mut out, "x(0) measured [m]", measured_x, &px);
    row(&mut out, "y(0) measured", measured_y, &py);
    row(&mut out, "x(0) true [m]", s.x0_true.map_or_else(no_truth, |x| triple(&x)), "");
    row(&mut out, "y(0) true", s.y0_true.map_or_else(no_truth, |y| triple(&y)), "");
    row(&mut out, "iterations to 10 %", iterations(s.iterations_to_10_percent, dt_secs, truth), "");
    row(
        &mut out,
        "iterations to 1 %",
        iterations(s.iterations_to_1_percent, dt_secs, truth),
        if paper.is_some() { "convergence at around 100" } else { "" },
    );
    row(&mut out, "iterations to 1 mm", iterations(s.iterations_to_1_mm, dt_secs, truth), "");
    let final_error = match (s.final_translation_error_m, s.final_rotation_error_rad) {
        (Some(t), Some(r)) => format!("{t:.3e} m, {:.3e}°", r.to_degrees()),
        _ => no_truth(),
    };
    row(&mut out, "final error", final_error, "");
    row(
        &mut out,
        "max deviation from straight line",
        s.max_path_deviation_m.map_or_else(no_truth, |d| format!("{:.2} mm", d * 1e3)),
        if paper.is_some() { "approximates a straight line" } else { "" },
    );
    row(&mut out, "estimator failures", s.estimator_failures.to_string(), "");
    row(&mut out, "stopped by", stop_text(stop), "");
    out
}

/// How a run ended, in words.
#[must_use]
pub fn stop_text(stop: &StopReason) -> String {
    match stop {
        StopReason::MaxIterations => "iteration cap".to_owned(),
        StopReason::Converged => "converged (stop rule)".to_owned(),
        StopReason::Interrupted => "interrupted (signal)".to_owned(),
        StopReason::Aborted(e) => format!("aborted: {e}"),
    }
}

/// The header of the per-iteration CSV.
pub const CSV_HEADER: &str = "k,t_secs,x_true_m_0,x_true_m_1,x_true_m_2,y_true_0,y_true_1,y_true_2,\
     x_est_m_0,x_est_m_1,x_est_m_2,y_est_0,y_est_1,y_est_2,\
     v_m_per_s_0,v_m_per_s_1,v_m_per_s_2,w_rad_per_s_0,w_rad_per_s_1,w_rad_per_s_2,\
     visible_points,reprojection_rms_px,estimator_iterations,predicted,saturation_scale,estimator_error";

/// Writes one CSV row for a step: time, true and estimated X, the twist and the estimator's
/// diagnostics. Units: m, m/s, rad/s; `y` is dimensionless; true values empty without ground
/// truth; the error as its kind (`too_few_points`, …).
///
/// # Errors
/// Any I/O error of `w`.
pub fn write_csv_row(s: &StepRecord, w: &mut impl Write) -> io::Result<()> {
    write!(w, "{},{:.6}", s.k, s.stamp.as_secs())?;
    match &s.true_state {
        Some(t) => {
            for v in t.x.iter().chain(t.y.iter()) {
                write!(w, ",{v:.12e}")?;
            }
        }
        None => write!(w, ",,,,,,")?,
    }
    match &s.estimated_state {
        Some(e) => {
            for v in e.x.iter().chain(e.y.iter()) {
                write!(w, ",{v:.12e}")?;
            }
        }
        None => write!(w, ",,,,,,")?,
    }
    for v in s.twist.linear.iter().chain(s.twist.angular.iter()) {
        write!(w, ",{v:.12e}")?;
    }
    let (rms, iters) = s.estimate.as_ref().map_or((String::new(), String::new()), |e| {
        (format!("{:.6e}", e.reprojection_rms_px), e.iterations.to_string())
    });
    let scale = s.control.map_or(String::new(), |c| format!("{}", c.saturation_scale));
    let error = s.estimator_error.as_ref().map_or("", |e| e.kind());
    writeln!(w, ",{},{rms},{iters},{},{scale},{error}", s.visible_points, s.predicted)
}

/// What `pbvs inspect` prints for one log: what it holds, which topic feeds what, the camera
/// and the target pbvs will use, and everything the reader did about an untidy log.
#[must_use]
pub fn inspection(path: &str, read: &crate::logs::ReadLog) -> String {
    let log = &read.episode;
    let mut out = String::new();
    let ros2 = log.topics.values().any(|t| t.message_encoding == "cdr");
    let _ =
        writeln!(out, "{path} ({} bytes, {})", read.size_bytes, if ros2 { "ROS 2 bag" } else { "pbvs log" });
    if let Some(t) = &log.truncated {
        let _ = writeln!(out, "  warning: truncated at byte {}: {}", t.offset, t.reason);
    }
    for w in &log.warnings {
        let _ = writeln!(out, "  warning: {w}");
    }
    for note in &read.filled_in {
        let _ = writeln!(out, "  note: {note}");
    }
    match log.time_span() {
        Some((a, b)) => {
            let _ =
                writeln!(out, "  frames {} over {:.3} s", log.observations.len(), (b.0 - a.0) as f64 * 1e-9);
        }
        None => {
            let _ = writeln!(out, "  frames 0");
        }
    }
    match (&log.frames.truth_source, log.has_ground_truth()) {
        (Some(source), true) => {
            let _ = writeln!(out, "  ground truth: yes, from {source}");
        }
        _ => {
            let _ = writeln!(
                out,
                "  ground truth: no (looked for {} → {} in the transforms and a truth topic)",
                log.frames.camera, log.frames.object
            );
        }
    }
    let source = |role| log.topic_of(role).map_or_else(String::new, |t| format!(" from {t}"));
    match (&log.calibration, log.intrinsics) {
        (Some(c), _) => match &c.model {
            Ok(m) => {
                let k = m.intrinsics;
                let size = k
                    .image_size
                    .map_or("size unknown".to_owned(), |s| format!("{} × {} px", s.width, s.height));
                let _ = writeln!(
                    out,
                    "  camera{}: fx {} fy {} cx {} cy {} px, {size}; {}",
                    source(pbvs_datasets::Role::Calibration),
                    k.fx,
                    k.fy,
                    k.cx,
                    k.cy,
                    m.describe()
                );
            }
            Err(e) => {
                let _ = writeln!(
                    out,
                    "  camera{}: cannot be used: {e}",
                    source(pbvs_datasets::Role::Calibration)
                );
            }
        },
        (None, Some(k)) => {
            let _ = writeln!(
                out,
                "  camera (from the options): fx {} fy {} cx {} cy {} px",
                k.fx, k.fy, k.cx, k.cy
            );
        }
        (None, None) => {
            let _ = writeln!(out, "  camera: none (give --fx … to evaluate)");
        }
    }
    match &log.target {
        Some(t) => {
            let _ = writeln!(
                out,
                "  target model{}: {} LEDs, in the object frame (mm):",
                source(pbvs_datasets::Role::Target),
                t.len()
            );
            for (i, p) in t.points_in_object().iter().enumerate().take(16) {
                let _ = writeln!(out, "    LED {i}: ({:.3}, {:.3}, {:.3})", p.x * 1e3, p.y * 1e3, p.z * 1e3);
            }
            if t.len() > 16 {
                let _ = writeln!(out, "    … {} more", t.len() - 16);
            }
        }
        None => {
            let _ =
                writeln!(out, "  target model: none (give --target-edge-m or --target-points to evaluate)");
        }
    }
    let _ = writeln!(out, "  twists: {} (camera frame)", log.twists.len());
    let _ = writeln!(out, "  topics:");
    let width = log.topics.keys().map(|t| t.chars().count()).max().unwrap_or(0).max(22);
    for (topic, info) in &log.topics {
        let feeds = match (info.role, &info.note) {
            (Some(role), _) => format!("→ {role}"),
            (None, Some(note)) => format!("({note})"),
            (None, None) => String::new(),
        };
        let _ = writeln!(
            out,
            "    {topic:<width$} {:<34} {:<4} {:>7} messages  {feeds}",
            info.schema, info.message_encoding, info.count
        );
    }
    for (name, entries) in &log.metadata {
        let _ = writeln!(out, "  metadata {name}:");
        for (k, v) in entries {
            if v.contains('\n') {
                let _ = writeln!(out, "    {k}: ({} lines)", v.lines().count());
            } else {
                let _ = writeln!(out, "    {k}: {v}");
            }
        }
    }
    out
}
