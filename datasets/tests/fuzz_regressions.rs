//! The fuzzers' seed corpora and every case they found (`datasets/fuzz/`), replayed on stable:
//! each gives a log or a typed error, never a panic.

use std::path::Path;

use pbvs_core::LedTarget;
use pbvs_datasets::{DatasetError, parse_led_tracks, read_episode, topics};

fn files(kind: &str) -> Vec<std::path::PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut out = Vec::new();
    for dir in [root.join("corpus").join(kind), root.join("regressions").join(kind)] {
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = entry.unwrap().path();
            if path.is_file() && path.file_name().is_some_and(|n| n != ".gitkeep") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_log_case_reads_or_fails_with_a_typed_error() {
    let cases = files("read_episode");
    assert!(cases.len() >= 4, "seed corpus missing: {cases:?}");
    for path in cases {
        let bytes = std::fs::read(&path).unwrap();
        match read_episode(&bytes) {
            Ok(log) => {
                let leds = log.topics.get(topics::LEDS).map_or(0, |t| t.count);
                assert_eq!(leds, log.observations.len(), "{}", path.display());
            }
            Err(e) => assert!(!e.to_string().is_empty(), "{}", path.display()),
        }
    }
}

#[test]
fn every_csv_case_parses_or_names_its_line() {
    let cases = files("tracks_csv");
    assert!(!cases.is_empty());
    for path in cases {
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        match parse_led_tracks(&text, Some(&LedTarget::default())) {
            Ok(frames) => assert!(frames.windows(2).all(|w| w[0].stamp < w[1].stamp), "{}", path.display()),
            Err(DatasetError::Csv { line, .. }) => assert!(line >= 1),
            Err(e) => panic!("{}: not a CSV error: {e}", path.display()),
        }
    }
}
