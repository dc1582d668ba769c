//! LED pixel tracks as CSV, for users with their own tracker: `pbvs dataset import-csv` and
//! `datasets/interop/csv_to_log.py` turn them into logs.
//!
//! ```text
//! # comments and blank lines are skipped
//! stamp_ns,led_id,u_px,v_px
//! 0,0,412.31,288.12          one row per LED per image; led_id = index in the target model
//! 0,,455.02,301.77           an empty led_id: an unlabeled LED (pbvs matches it)
//! 80000000,,,                an image in which no LED is visible: id, u and v all empty
//! ```
//! The header names the columns (any order; other columns are ignored). Rows of one image share
//! its `stamp_ns` (exposure time, integer nanoseconds) and are consecutive; stamps increase from
//! image to image. Pixels are undistorted and finite; an id appears at most once per image.

use pbvs_core::{LedPoint, LedTarget, Observation, Timestamp, nalgebra::Point2};

use crate::DatasetError;

/// The columns a tracks CSV must have.
pub const CSV_COLUMNS: [&str; 4] = ["stamp_ns", "led_id", "u_px", "v_px"];

fn bad(line: usize, message: impl Into<String>) -> DatasetError {
    DatasetError::Csv { line, message: message.into() }
}

/// Parses a tracks CSV into one observation per image (no ground truth). With `target`, ids are
/// checked against its LEDs.
///
/// # Errors
/// [`DatasetError::Csv`] with the 1-based line number: a missing header or column, a field that
/// does not parse, a NaN or infinite pixel, a stamp that goes back, an id twice in one image, an
/// id the target does not have, or no image at all.
pub fn parse_led_tracks(text: &str, target: Option<&LedTarget>) -> Result<Vec<Observation>, DatasetError> {
    // A UTF-8 byte-order mark (spreadsheet exports write one) is not part of the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (header_line, header) = lines.next().ok_or_else(|| bad(1, "empty file: no header"))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut column = [0usize; 4];
    for (slot, want) in column.iter_mut().zip(CSV_COLUMNS) {
        *slot = names.iter().position(|n| *n == want).ok_or_else(|| {
            bad(header_line, format!("the header lacks column `{want}` (needs {})", CSV_COLUMNS.join(",")))
        })?;
    }
    let mut out: Vec<Observation> = Vec::new();
    for (line, row) in lines {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() < names.len() {
            return Err(bad(line, format!("{} fields, the header has {}", fields.len(), names.len())));
        }
        let [stamp, id, u, v] = column.map(|c| fields[c]);
        let stamp: u64 =
            stamp.parse().map_err(|_| bad(line, format!("stamp_ns `{stamp}` is not an integer")))?;
        if stamp > crate::schema::Time::MAX_NANOS {
            return Err(bad(
                line,
                format!(
                    "stamp_ns {stamp} is beyond the log format's last time, {} ns (its seconds are a u32)",
                    crate::schema::Time::MAX_NANOS
                ),
            ));
        }
        let point = match (id, u, v) {
            ("", "", "") => None,
            (id, u, v) => {
                let id = if id.is_empty() {
                    None
                } else {
                    Some(
                        id.parse::<u32>()
                            .map_err(|_| bad(line, format!("led_id `{id}` is not an integer")))?,
                    )
                };
                let px = |name: &str, s: &str| -> Result<f64, DatasetError> {
                    let x: f64 = s.parse().map_err(|_| bad(line, format!("{name} `{s}` is not a number")))?;
                    if x.is_finite() {
                        Ok(x)
                    } else {
                        Err(bad(line, format!("{name} is {x}: pixels must be finite")))
                    }
                };
                let (u, v) = (px("u_px", u)?, px("v_px", v)?);
                if let (Some(id), Some(t)) = (id, target)
                    && t.point(id).is_none()
                {
                    return Err(bad(line, format!("led_id {id}: the target has {} LEDs", t.len())));
                }
                Some(LedPoint { id, uv: Point2::new(u, v) })
            }
        };
        let stamp = Timestamp(stamp);
        match out.last_mut() {
            Some(last) if last.stamp == stamp => {}
            Some(last) if last.stamp > stamp => {
                return Err(bad(
                    line,
                    format!("stamp_ns {} after {}: stamps must increase", stamp.0, last.stamp.0),
                ));
            }
            _ => out.push(Observation { stamp, points: Vec::new(), ground_truth_c_from_o: None }),
        }
        let frame = out.last_mut().expect("pushed above");
        if let Some(p) = point {
            if p.id.is_some() && frame.points.iter().any(|q| q.id == p.id) {
                return Err(bad(
                    line,
                    format!("led_id {} twice in the image at {} ns", p.id.unwrap_or(0), stamp.0),
                ));
            }
            frame.points.push(p);
        }
    }
    if out.is_empty() {
        return Err(bad(header_line, "no rows after the header"));
    }
    Ok(out)
}
