//! `pbvs calibrate`: the LED model, the images' time offset, the hand-eye error and optionally the
//! intrinsics from servo logs (`pbvs_calibrate`), a report of every parameter with its
//! uncertainty and excitation, and the calibrated scenario.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use pbvs_calibrate::{Calibration, CalibrationOptions, Log};
use pbvs_core::{Pose, theta_u};

use crate::logs::LogInput;
use crate::output::{AtomicFile, check_file};
use crate::{CalibrationConfig, Scenario};

/// What to calibrate from and where the result goes.
#[derive(Clone, Debug)]
pub struct Options {
    /// The logs (calibrated jointly: a starting pose each, every model shared).
    pub logs: Vec<PathBuf>,
    /// How to read them.
    pub input: LogInput,
    /// What to estimate.
    pub calibration: CalibrationOptions,
    /// The calibrated scenario TOML to write.
    pub out: Option<PathBuf>,
}

/// The result of [`run`].
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The estimate.
    pub calibration: Calibration,
    /// The scenario with `[calibration]` set: the first log's recorded scenario, else the
    /// default one, with the models the estimate gives (composed with a calibration the logs
    /// were recorded under) and the calibration motion off.
    pub scenario: Scenario,
    /// The files written.
    pub written: Vec<PathBuf>,
    /// The logs' LED model.
    pub nominal_leds: Vec<pbvs_core::nalgebra::Point3<f64>>,
    /// The logs' camera model.
    pub nominal_intrinsics: pbvs_core::PinholeIntrinsics,
}

/// Why `pbvs calibrate` did not give a calibration: the input (logs, models, outputs; exit 2),
/// or the calibration itself (exit 1).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// A log cannot be read or used, the logs disagree, or an output cannot be written.
    #[error("{0}")]
    Input(String),
    /// The calibration failed, or its result is not a valid scenario.
    #[error("{0}")]
    Calibration(String),
    /// The calibration ran but its own numbers say not to use it ([`pbvs_calibrate::Finding`]):
    /// nothing is written; the report says why.
    #[error("the calibration is not written: {reason}")]
    Refused {
        /// The first refusing finding.
        reason: String,
        /// The outcome, for its report.
        report: Box<Outcome>,
    },
}

impl From<String> for RunError {
    fn from(m: String) -> Self {
        Self::Input(m)
    }
}

impl From<&str> for RunError {
    fn from(m: &str) -> Self {
        Self::Input(m.to_owned())
    }
}

/// Calibrates from the logs, and writes the calibrated scenario when asked.
///
/// # Errors
/// A log cannot be read or lacks a camera or target model (give `--fx …`, `--target-edge-m`), the
/// logs disagree on their models or recorded calibration, the calibration fails
/// ([`pbvs_calibrate::CalibrationError`]), or the output cannot be written (then it is unchanged).
pub fn run(options: &Options) -> Result<Outcome, RunError> {
    run_with_progress(options, &mut |_, _| {})
}

/// As [`run`], calling `progress(done, expected)` as the calibration's solves finish
/// ([`pbvs_calibrate::calibrate_with_progress`]).
///
/// # Errors
/// As [`run`].
pub fn run_with_progress(
    options: &Options,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Outcome, RunError> {
    if let Some(out) = &options.out {
        check_file(out, &["toml"]).map_err(|e| e.to_string())?;
        let inputs: Vec<&std::path::Path> = options.logs.iter().map(PathBuf::as_path).collect();
        crate::output::check_not_input(&[out], &inputs).map_err(|e| e.to_string())?;
    }
    let mut episodes = Vec::new();
    for path in &options.logs {
        let log = options.input.read(path).map_err(|m| format!("{}: {m}", path.display()))?;
        episodes.push((path, log.episode));
    }
    let (first_path, first) = episodes.first().ok_or("no log given")?;
    let intrinsics = first.intrinsics.ok_or_else(|| {
        format!("{}: no camera calibration; give it with --fx --fy --cx --cy", first_path.display())
    })?;
    let target = first.target.clone().ok_or_else(|| {
        format!("{}: no target model; give it with --target-edge-m or --target-points", first_path.display())
    })?;
    let recorded = crate::record::recorded_scenario;
    let base = recorded(first);
    for (path, e) in &episodes[1..] {
        if e.intrinsics != Some(intrinsics) || e.target.as_ref() != Some(&target) {
            return Err(RunError::Input(format!(
                "{}: its camera or target model differs from {}'s; calibrate logs of one setup together",
                path.display(),
                first_path.display()
            )));
        }
        if recorded(e).map(|s| s.calibration) != base.as_ref().map(|s| s.calibration.clone()) {
            return Err(RunError::Input(format!(
                "{}: recorded under another [calibration] than {}",
                path.display(),
                first_path.display()
            )));
        }
    }
    if options.calibration.distortion
        && base.as_ref().is_some_and(|s| s.calibration.radial_distortion != [0.0; 2])
    {
        // Two radial polynomials do not compose into one: the distortion must be estimated from
        // the points as the camera gave them.
        return Err(RunError::Input(format!(
            "{}: recorded with a radial distortion already taken out ([calibration] radial_distortion); \
             calibrate the distortion from a log recorded without it, or calibrate without --distortion",
            first_path.display()
        )));
    }
    let logs: Vec<Log<'_>> =
        episodes.iter().map(|(_, e)| Log { observations: &e.observations, twists: &e.twists }).collect();
    let calibration =
        pbvs_calibrate::calibrate_with_progress(&logs, intrinsics, &target, &options.calibration, progress)
            .map_err(|e| RunError::Calibration(e.to_string()))?;

    let mut scenario = base.clone().unwrap_or_default();
    scenario.calibration = compose(&scenario.calibration, &calibration, &options.calibration);
    // The motion was for the calibration; the calibrated scenario servos.
    scenario.controller.calibration_motion = false;
    scenario
        .validate()
        .map_err(|e| RunError::Calibration(format!("the calibrated scenario is not valid: {e}")))?;
    let mut written = Vec::new();
    if let Some(reason) = calibration.findings.iter().find(|f| f.refuses()).map(ToString::to_string) {
        let report = Outcome {
            calibration,
            scenario,
            written: Vec::new(),
            nominal_leds: target.points_in_object().to_vec(),
            nominal_intrinsics: intrinsics,
        };
        return Err(RunError::Refused { reason, report: Box::new(report) });
    }
    if let Some(out) = &options.out {
        let text = scenario.to_toml().map_err(|e| RunError::Calibration(e.to_string()))?;
        let header = format!(
            "# Written by pbvs calibrate from {} (see the [calibration] table).\n",
            options.logs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        );
        let write = || -> std::io::Result<()> {
            let mut file = AtomicFile::create(out)?;
            let f = file.file().expect("created files are open");
            f.write_all(header.as_bytes())?;
            f.write_all(text.as_bytes())?;
            file.commit()
        };
        write().map_err(|e| format!("writing {}: {e}", out.display()))?;
        written.push(out.clone());
    }
    Ok(Outcome {
        calibration,
        scenario,
        written,
        nominal_leds: target.points_in_object().to_vec(),
        nominal_intrinsics: intrinsics,
    })
}

/// The loop's calibration after this one: the logs' twists and stamps were already in the
/// recorded calibration's terms, so the hand-eye errors compose (`E = E_new·E_old`) and the time
/// offsets add; LEDs, intrinsics and the distortion are absolute (the distortion is only
/// estimated from logs recorded without one taken out, see [`run`]).
pub(crate) fn compose(
    old: &CalibrationConfig,
    new: &Calibration,
    options: &CalibrationOptions,
) -> CalibrationConfig {
    let intrinsics = options.intrinsics;
    let e = new.hand_eye * old.hand_eye();
    let (roll, pitch, yaw) = e.rotation.euler_angles();
    let t = e.translation.vector * 1e3;
    let k = &new.intrinsics;
    CalibrationConfig {
        leds_m: Some(new.leds.iter().map(|p| [p.x, p.y, p.z]).collect()),
        fx_px: if intrinsics { Some(k.fx) } else { old.fx_px },
        fy_px: if intrinsics { Some(k.fy) } else { old.fy_px },
        cx_px: if intrinsics { Some(k.cx) } else { old.cx_px },
        cy_px: if intrinsics { Some(k.cy) } else { old.cy_px },
        hand_eye_translation_mm: [t.x, t.y, t.z],
        hand_eye_rotation_deg: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
        stamp_offset_ms: old.stamp_offset_ms + new.time_offset_s * 1e3,
        radial_distortion: if options.distortion { new.radial_distortion } else { old.radial_distortion },
    }
}

fn triple(v: [f64; 3], digits: usize) -> String {
    format!("({:.d$}, {:.d$}, {:.d$})", v[0], v[1], v[2], d = digits)
}

/// The report: every parameter with its σ, the fit before and after, and the parameters the
/// recorded motion did not excite.
#[must_use]
pub fn report(outcome: &Outcome, logs: &[PathBuf]) -> String {
    let c = &outcome.calibration;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "pbvs calibrate · {} log{} · {} frames, {} points ({} left out) · pixel noise {:.3} px ({}; each \
         frame's own pose leaves {:.3} px)",
        logs.len(),
        if logs.len() == 1 { "" } else { "s" },
        c.frames,
        c.points,
        c.skipped_points,
        c.pixel_std_px,
        if c.pixel_std_estimated { "estimated from the residual" } else { "given" },
        c.per_frame_pixel_std_px
    );
    let _ = writeln!(
        s,
        "reprojection RMS: {:.3} px with the nominal models, {:.3} px calibrated ({} iterations)\n",
        c.nominal_rms_px, c.reprojection_rms_px, c.iterations
    );
    let _ = writeln!(s, "{:<44}{:<34}{:<30}from nominal", "parameter", "estimate", "σ");
    // the largest |estimate − nominal|/σ of a row: below ~2 the log does not contradict the
    // nominal model there
    let z = |d: &[f64], sd: &[f64]| {
        let m = d.iter().zip(sd).map(|(d, s)| if *s > 0.0 { (d / s).abs() } else { 0.0 }).fold(0.0, f64::max);
        format!("{m:.1} σ")
    };
    // a model the options kept as it is has no σ: say so rather than print zeros
    let estimated = |prefix: &str| c.parameter_names.iter().any(|n| n.starts_with(prefix));
    let row = |s: &mut String, name: &str, value: String, sigma: String, z: String, on: bool| {
        if on {
            let _ = writeln!(s, "{name:<44}{value:<34}{sigma:<30}{z}");
        } else {
            let _ = writeln!(s, "{name:<44}{value:<34}kept (not estimated)");
        }
    };
    row(
        &mut s,
        "time offset τ [ms] (exposure = stamp − τ)",
        format!("{:.2}", c.time_offset_s * 1e3),
        format!("{:.2}", c.time_offset_std_s * 1e3),
        z(&[c.time_offset_s], &[c.time_offset_std_s]),
        estimated("time_offset"),
    );
    let e: &Pose = &c.hand_eye;
    let t = e.translation.vector * 1e3;
    let phi = theta_u(&e.rotation).map(f64::to_degrees);
    let sd = c.hand_eye_std;
    row(
        &mut s,
        "hand-eye E = c_from_c′: t [mm]",
        triple([t.x, t.y, t.z], 2),
        triple([sd[0] * 1e3, sd[1] * 1e3, sd[2] * 1e3], 2),
        z(&[t.x, t.y, t.z], &[sd[0] * 1e3, sd[1] * 1e3, sd[2] * 1e3]),
        estimated("hand_eye"),
    );
    row(
        &mut s,
        "hand-eye rotation θu [°]",
        triple([phi.x, phi.y, phi.z], 3),
        triple([sd[3].to_degrees(), sd[4].to_degrees(), sd[5].to_degrees()], 3),
        z(&[phi.x, phi.y, phi.z], &[sd[3].to_degrees(), sd[4].to_degrees(), sd[5].to_degrees()]),
        estimated("hand_eye"),
    );
    for (j, (p, sd)) in c.leds.iter().zip(&c.led_std_m).enumerate() {
        let d = p - outcome.nominal_leds[j];
        row(
            &mut s,
            &format!("LED {j} [mm]"),
            triple([p.x * 1e3, p.y * 1e3, p.z * 1e3], 3),
            triple([sd.x * 1e3, sd.y * 1e3, sd.z * 1e3], 3),
            z(d.as_slice(), sd.as_slice()),
            estimated("led_shape"),
        );
    }
    if let Some(sd) = c.intrinsics_std {
        let k = &c.intrinsics;
        row(
            &mut s,
            "fx, fy, cx, cy [px]",
            format!("({:.2}, {:.2}, {:.2}, {:.2})", k.fx, k.fy, k.cx, k.cy),
            format!("({:.2}, {:.2}, {:.2}, {:.2})", sd[0], sd[1], sd[2], sd[3]),
            z(
                &[
                    k.fx - outcome.nominal_intrinsics.fx,
                    k.fy - outcome.nominal_intrinsics.fy,
                    k.cx - outcome.nominal_intrinsics.cx,
                    k.cy - outcome.nominal_intrinsics.cy,
                ],
                &sd,
            ),
            true,
        );
    }
    if let Some(sd) = c.radial_distortion_std {
        let [k1, k2] = c.radial_distortion;
        row(
            &mut s,
            "radial distortion k1, k2",
            format!("({k1:.4}, {k2:.4})"),
            format!("({:.4}, {:.4})", sd[0], sd[1]),
            z(&[k1, k2], &sd),
            true,
        );
    }
    let _ = writeln!(
        s,
        "\n(from nominal: the largest |estimate − nominal|/σ of the row; below about 2 the log does not \
         contradict the nominal model there, and applying the estimate trades a model error for its σ)"
    );
    for f in &c.findings {
        let _ = writeln!(s, "\n{}: {f}", if f.refuses() { "error" } else { "warning" });
    }
    let confounded = c.findings.iter().any(|f| matches!(f, pbvs_calibrate::Finding::Confounded { .. }));
    if c.unexcited.is_empty() && !confounded {
        let _ = writeln!(s, "\nevery parameter is excited by the recorded motion, and each on its own");
    } else if c.unexcited.is_empty() {
        let _ = writeln!(s, "\nevery parameter is excited by the recorded motion (some only jointly: above)");
    } else {
        let names: Vec<&str> = c.unexcited.iter().map(|u| u.parameter.as_str()).collect();
        let _ = writeln!(
            s,
            "\nwarning: not excited by the recorded motion (posterior σ above half the prior's, so the \
             estimate stays near the nominal value): {}",
            names.join(", ")
        );
        let _ = writeln!(
            s,
            "to excite them, record runs towards goals that rotate the camera about different axes \
             (and change its depth) and calibrate them together"
        );
    }
    s
}
