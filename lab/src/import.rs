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
