//! `pbvs dataset import-csv`: LED pixel tracks from another tracker (CSV, documented in
//! `docs/log-format.md`) into a log that `pbvs evaluate` replays. The log has no ground truth
//! and no twists: `pbvs evaluate` scores it against the batch smoother.

use std::collections::BTreeMap;
use std::path::Path;

use pbvs_core::{LedTarget, PinholeIntrinsics, Timestamp, nalgebra::Point3};
use pbvs_datasets::{DatasetError, EpisodeWriter, parse_led_tracks};

use crate::output::AtomicFile;

/// Reads a target model CSV: a header `x_m,y_m,z_m`, then one LED per row (id = row index).
///
/// # Errors
/// [`DatasetError::Csv`] with the line: a missing column, a field that does not parse or is not
/// finite, fewer than 4 LEDs, two LEDs at the same place, or LEDs that are collinear or
/// coplanar (no estimator could give a pose: every frame would fail).
pub fn parse_target_points(text: &str) -> Result<LedTarget, DatasetError> {
    let bad = |line: usize, message: String| DatasetError::Csv { line, message };
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (hl, header) = rows.next().ok_or_else(|| bad(1, "empty target file".into()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |want: &str| {
        names.iter().position(|n| *n == want).ok_or_else(|| bad(hl, format!("the header lacks `{want}`")))
    };
    let (cx, cy, cz) = (col("x_m")?, col("y_m")?, col("z_m")?);
    let mut points = Vec::new();
    for (line, row) in rows {
        let f: Vec<&str> = row.split(',').map(str::trim).collect();
        let num = |c: usize| -> Result<f64, DatasetError> {
            let s = f.get(c).copied().unwrap_or("");
            match s.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(bad(line, format!("`{s}` is not a finite number (metres)"))),
            }
        };
        points.push(Point3::new(num(cx)?, num(cy)?, num(cz)?));
    }
    let target = LedTarget::from_points(points);
    target.validate().map_err(|e| bad(hl, format!("the target's LEDs: {e}")))?;
    Ok(target)
}

/// Converts a tracks CSV into a log at `out` (metadata, calibration, target, one
/// `/camera/leds` message per image). Returns the number of images.
///
/// # Errors
/// The CSV's errors ([`parse_led_tracks`]), or the file cannot be written.
pub fn import_csv(
    csv: &str,
    source: &str,
    intrinsics: &PinholeIntrinsics,
    target: &LedTarget,
    out: &Path,
) -> Result<usize, DatasetError> {
    let frames = parse_led_tracks(csv, Some(target))?;
    let mut file = AtomicFile::create(out)?;
    let handle = file.take_file().ok_or_else(|| DatasetError::Io(std::io::Error::other("no file")))?;
    let mut w = EpisodeWriter::options().create(handle)?;
    let mut meta = BTreeMap::new();
    meta.insert("pbvs_version".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
    meta.insert("generator".to_owned(), "pbvs dataset import-csv".to_owned());
    meta.insert("source".to_owned(), source.to_owned());
    w.write_metadata("pbvs", meta)?;
    let t0 = frames.first().map_or(Timestamp(0), |f| f.stamp);
    w.write_calibration(intrinsics, t0)?;
    w.write_target(target, t0)?;
    for f in &frames {
        w.write_observation(f)?;
    }
    w.finish()?;
    file.commit()?;
    Ok(frames.len())
}

/// The LED model of an import.
#[derive(Clone, Debug, PartialEq)]
pub enum TargetSource {
    /// A regular tetrahedron of this edge (m), centred, ids as pbvs numbers them.
    Tetrahedron {
        /// Edge (m).
        edge_m: f64,
    },
    /// LEDs from a CSV file (`x_m,y_m,z_m`, id = row index).
    Points(std::path::PathBuf),
}

impl TargetSource {
    /// The model.
    ///
    /// # Errors
    /// The file cannot be read or is not a valid target, or the edge is not positive.
    pub fn load(&self) -> Result<LedTarget, ImportError> {
        match self {
            Self::Points(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ImportError::Read {
                    path: p.display().to_string(),
                    message: e.to_string(),
                })?;
                parse_target_points(&text)
                    .map_err(|error| ImportError::Data { path: p.display().to_string(), error })
            }
            Self::Tetrahedron { edge_m } if *edge_m > 0.0 && edge_m.is_finite() => {
                let target = LedTarget::tetrahedron(*edge_m);
                target
                    .validate()
                    .map_err(|e| ImportError::Setting(format!("--target-edge-m {edge_m:e}: {e}")))?;
                Ok(target)
            }
            Self::Tetrahedron { edge_m } => {
                Err(ImportError::Setting(format!("--target-edge-m must be positive, got {edge_m}")))
            }
        }
    }
}

/// A camera from flags: `fy` defaults to `fx`, the principal point to the image centre.
///
/// # Errors
/// [`ImportError::Setting`] for focal lengths not positive, a principal point not finite, an
/// empty image.
pub fn camera(
    fx: f64,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    size: (u32, u32),
) -> Result<PinholeIntrinsics, ImportError> {
    let (w, h) = size;
    let k = PinholeIntrinsics::new(
        fx,
        fy.unwrap_or(fx),
        cx.unwrap_or(f64::from(w) / 2.0),
        cy.unwrap_or(f64::from(h) / 2.0),
    )
    .with_image_size(w, h);
    if !k.is_valid() {
        return Err(ImportError::Setting(format!(
            "invalid camera: focal lengths must be positive, the principal point finite, the image size \
             positive (fx {}, fy {}, cx {}, cy {}, {w} × {h})",
            k.fx, k.fy, k.cx, k.cy
        )));
    }
    Ok(k)
}

/// What `pbvs dataset import-csv` is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportOptions {
    /// The tracks (`stamp_ns,led_id,u_px,v_px`).
    pub csv: std::path::PathBuf,
    /// The log to write.
    pub out: std::path::PathBuf,
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px); `None`: `fx`.
    pub fy: Option<f64>,
    /// Principal point u (px); `None`: the image centre.
    pub cx: Option<f64>,
    /// Principal point v (px); `None`: the image centre.
    pub cy: Option<f64>,
    /// Image size (px).
    pub size: (u32, u32),
    /// The LED model.
    pub target: TargetSource,
}

/// Why an import failed (nothing is written then).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// A setting out of its domain.
    #[error("{0}")]
    Setting(String),
    /// The output path.
    #[error("{0}")]
    Output(crate::output::OutputError),
    /// A file could not be read.
    #[error("reading {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// A file's contents or the write.
    #[error("{path}: {error}")]
    Data {
        /// The file.
        path: String,
        /// The error.
        error: DatasetError,
    },
}

/// Checks the options, reads the target and the tracks, and writes the log; returns the number
/// of images.
///
/// # Errors
/// An [`ImportError`]; the output path is checked before anything is read.
pub fn import(options: &ImportOptions) -> Result<usize, ImportError> {
    crate::output::check_file(&options.out, &[]).map_err(ImportError::Output)?;
    crate::output::check_not_input(&[&options.out], &[&options.csv]).map_err(ImportError::Output)?;
    let k = camera(options.fx, options.fy, options.cx, options.cy, options.size)?;
    let target = options.target.load()?;
    let read = |p: &Path| {
        std::fs::read_to_string(p)
            .map_err(|e| ImportError::Read { path: p.display().to_string(), message: e.to_string() })
    };
    let csv = read(&options.csv)?;
    let source = options.csv.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    import_csv(&csv, &source, &k, &target, &options.out).map_err(|error| ImportError::Data {
        path: format!("{} → {}", options.csv.display(), options.out.display()),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_io_error_is_named_once_in_the_chain() {
        let csv = "stamp_ns,led_id,u_px,v_px\n0,0,1,2\n";
        let out = Path::new("/nonexistent-pbvs-dir/x.mcap");
        let e =
            import_csv(csv, "t.csv", &PinholeIntrinsics::default(), &LedTarget::default(), out).unwrap_err();
        // What a `{:#}` printer shows: the message, then every source.
        let mut chain = e.to_string();
        let mut source = std::error::Error::source(&e);
        while let Some(s) = source {
            chain += &format!(": {s}");
            source = s.source();
        }
        assert_eq!(chain.matches("os error 2").count(), 1, "{chain}");
    }
}
