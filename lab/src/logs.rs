//! Reading a log the way `inspect`, `evaluate` and `dataset convert` do: a pbvs log or a ROS 2
//! bag, its topics mapped to roles ([`TopicMap`]: flags and a `[topics]` TOML table), and a
//! camera and target model for logs that carry none. Converting a log to the other format.

use std::path::{Path, PathBuf};

use pbvs_core::{LedTarget, PinholeIntrinsics};
use pbvs_datasets::{DatasetError, Episode, EpisodeWriter};
pub use pbvs_datasets::{LogFormat, TopicMap};

use crate::import::TargetSource;
use crate::output::AtomicFile;

/// How to read a log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogInput {
    /// Which topics feed what.
    pub topics: TopicMap,
    /// The camera to use when the log has no calibration.
    pub camera: Option<PinholeIntrinsics>,
    /// The target model to use when the log has none.
    pub target: Option<TargetSource>,
}

/// The keys of a `[topics]` table ([`TopicMap`]'s fields).
pub const TOPIC_MAP_KEYS: [&str; 11] = [
    "leds",
    "calibration",
    "target",
    "twist",
    "truth",
    "estimate",
    "tf",
    "camera_frame",
    "object_frame",
    "image",
    "points_rectified",
];

/// The `[topics]` table of a TOML file (other tables are ignored — a scenario file may carry
/// it —; an unknown key in `[topics]` is an error naming it).
///
/// # Errors
/// The text is not TOML; it has no `[topics]` table (a `[topic]` typo, or keys of `[topics]` at
/// the top level, said so); `[topics]` has a key [`TopicMap`] does not know or a value of the
/// wrong type.
pub fn topics_from_toml(text: &str) -> Result<TopicMap, String> {
    #[derive(serde::Deserialize)]
    struct File {
        topics: Option<TopicMap>,
    }
    let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string().trim_end().to_owned())?;
    // Keys of the topic map at the top level, or a table named like it, were silently ignored.
    let keys = TOPIC_MAP_KEYS;
    // (A scenario's `[target]` table is a table, not a topic.)
    if let Some(k) = table.iter().find(|(k, v)| keys.contains(&k.as_str()) && !v.is_table()).map(|(k, _)| k) {
        return Err(format!("`{k}` is a key of the [topics] table: put it under [topics]"));
    }
    if let Some(k) = table.keys().find(|k| k.as_str() != "topics" && k.to_lowercase().starts_with("topic")) {
        return Err(format!("a [{k}] table: the topic map is the [topics] table"));
    }
    let file: File = toml::from_str(text).map_err(|e| e.to_string().trim_end().to_owned())?;
    file.topics.ok_or_else(|| "no [topics] table: nothing to map".to_owned())
}

/// Every setting of `over` that is set replaces the one of `base` (flags over a TOML file).
#[must_use]
pub fn merge_topics(base: TopicMap, over: TopicMap) -> TopicMap {
    TopicMap {
        leds: over.leds.or(base.leds),
        calibration: over.calibration.or(base.calibration),
        target: over.target.or(base.target),
        twist: over.twist.or(base.twist),
        truth: over.truth.or(base.truth),
        tf: over.tf.or(base.tf),
        estimate: over.estimate.or(base.estimate),
        camera_frame: over.camera_frame.or(base.camera_frame),
        object_frame: over.object_frame.or(base.object_frame),
        points_rectified: over.points_rectified || base.points_rectified,
        image: over.image.or(base.image),
    }
}

/// A log read, with what was filled in from [`LogInput`].
#[derive(Clone, Debug)]
pub struct ReadLog {
    /// Its size (bytes).
    pub size_bytes: usize,
    /// What it holds.
    pub episode: Episode,
    /// What came from the options rather than the log (`camera from --fx …`).
    pub filled_in: Vec<String>,
}

impl LogInput {
    /// The fallback target, loaded.
    ///
    /// # Errors
    /// The target file cannot be read or parsed, or the edge is not positive.
    pub fn target_model(&self) -> Result<Option<LedTarget>, String> {
        self.target.as_ref().map(|t| t.load().map_err(|e| e.to_string())).transpose()
    }

    /// Reads a log: its messages, its roles, and the camera and target it lacks from the options.
    ///
    /// # Errors
    /// The file cannot be read, is not a log, or a mapped topic cannot feed its role (the
    /// reader's error, with the path).
    pub fn read(&self, path: &Path) -> Result<ReadLog, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
        let mut episode =
            pbvs_datasets::read_episode_with(&bytes, &self.topics).map_err(|e| e.to_string())?;
        let mut filled_in = Vec::new();
        if episode.calibration.is_none()
            && let Some(k) = self.camera
        {
            episode.intrinsics = Some(k);
            filled_in.push(format!(
                "camera from the options (fx {}, fy {}, cx {}, cy {})",
                k.fx, k.fy, k.cx, k.cy
            ));
        }
        if episode.target.is_none()
            && let Some(t) = self.target_model()?
        {
            filled_in.push(format!("target model from the options ({} LEDs)", t.len()));
            episode.target = Some(t);
        }
        Ok(ReadLog { size_bytes: bytes.len(), episode, filled_in })
    }
}

/// Writes the log at `input_path` again at `out` in `format` (`pbvs dataset convert`): the same
/// metadata, calibration, target, frames, estimates, twists and states, in time order. Returns
/// the episode read.
///
/// # Errors
/// The input cannot be read, its calibration cannot be used, or the output cannot be written
/// (then `out` is unchanged).
pub fn convert(
    input: &LogInput,
    input_path: &Path,
    out: &Path,
    format: LogFormat,
) -> Result<ReadLog, String> {
    rewrite(input, input_path, out, format, |_| Ok(()))
}

/// Turns the image log at `input_path` into a points log at `out` (`pbvs detect`): every image's
/// LEDs detected ([`crate::detect::detect_log`]) into its frame's points, everything else
/// written again as [`convert`] writes it. The points are written as the pinhole points the
/// calibration made of them, with the calibration's pinhole intrinsics.
///
/// # Errors
/// As [`convert`]; a log without images.
pub fn detect(
    input: &LogInput,
    input_path: &Path,
    out: &Path,
    format: LogFormat,
    settings: &crate::detect::DetectSettings,
) -> Result<(ReadLog, crate::detect::DetectReport), String> {
    let mut report = None;
    let log = rewrite(input, input_path, out, format, |episode| {
        report = Some(crate::detect::detect_log(episode, settings)?);
        Ok(())
    })?;
    Ok((log, report.expect("set when the rewrite succeeds")))
}

fn rewrite(
    input: &LogInput,
    input_path: &Path,
    out: &Path,
    format: LogFormat,
    change: impl FnOnce(&mut Episode) -> Result<(), String>,
) -> Result<ReadLog, String> {
    crate::output::check_file(out, &["mcap"]).map_err(|e| e.to_string())?;
    crate::output::check_not_input(&[out], &[input_path]).map_err(|e| e.to_string())?;
    let mut log = input.read(input_path)?;
    change(&mut log.episode).map_err(|e| format!("{}: {e}", input_path.display()))?;
    let write = || -> Result<(), DatasetError> {
        let mut file = AtomicFile::create(out)?;
        let handle = file.take_file().ok_or_else(|| DatasetError::Io(std::io::Error::other("no file")))?;
        let mut w = EpisodeWriter::options().format(format).create(handle)?;
        let mut episode = log.episode.clone();
        if let (None, Some(k)) = (&episode.calibration, episode.intrinsics) {
            // A camera given on the command line is written into the converted log.
            w.write_calibration(
                &k,
                episode.observations.first().map_or(pbvs_core::Timestamp(0), |o| o.stamp),
            )?;
            episode.intrinsics = None;
        }
        w.write_episode(&episode)?;
        w.finish()?;
        file.commit()?;
        Ok(())
    };
    write().map_err(|e| format!("{} → {}: {e}", input_path.display(), out.display()))?;
    Ok(log)
}

/// The path of a converted log next to its input when no output is named (`run.mcap` →
/// `run.ros2.mcap`).
#[must_use]
pub fn converted_name(input: &Path, format: LogFormat) -> PathBuf {
    let stem = input.file_stem().map_or_else(|| "log".into(), |s| s.to_string_lossy().into_owned());
    input.with_file_name(format!("{stem}.{}.mcap", format.name()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_come_from_the_topics_table_and_flags_win() {
        let text = "[topics]\nleds = \"/detections\"\ntf = [\"/tf\", \"/mocap/tf\"]\nobject_frame = \"target\"\n\n[other]\nx = 1\n";
        let file = topics_from_toml(text).unwrap();
        assert_eq!(file.leds.as_deref(), Some("/detections"));
        assert_eq!(file.tf, Some(vec!["/tf".to_owned(), "/mocap/tf".to_owned()]));
        let flags = TopicMap { leds: Some("/leds".into()), ..TopicMap::default() };
        let merged = merge_topics(file, flags);
        assert_eq!((merged.leds.as_deref(), merged.object_frame.as_deref()), (Some("/leds"), Some("target")));
        let e = topics_from_toml("[topics]\nled = \"/x\"\n").unwrap_err();
        assert!(e.contains("unknown field `led`"), "{e}");
        // A typo of the table, its keys at the top level, or no table at all: said, not ignored.
        for (text, needle) in [
            ("[topic]\nleds = \"/x\"\n", "[topic] table"),
            ("leds = \"/x\"\n", "put it under [topics]"),
            ("iterations = 3\n[other]\nx = 1\n", "no [topics] table"),
        ] {
            let e = topics_from_toml(text).unwrap_err();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }
}
