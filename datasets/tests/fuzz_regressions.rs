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
                let topic = log.topic_of(pbvs_datasets::Role::Leds).unwrap_or(topics::LEDS);
                let leds = log.topics.get(topic).map_or(0, |t| t.count);
                assert!(log.observations.len() <= leds, "{}", path.display());
                assert!(log.observations.windows(2).all(|w| w[0].stamp < w[1].stamp), "{}", path.display());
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

#[test]
fn every_ros2_message_case_reads_alike_whole_and_reduced() {
    use pbvs_datasets::ros2::types;
    let cases = files("ros2_message");
    assert!(cases.len() >= types::READ.len(), "seed corpus missing: {cases:?}");
    for path in cases {
        let data = std::fs::read(&path).unwrap();
        let Some((&pick, payload)) = data.split_first() else { continue };
        let name = types::READ[pick as usize % types::READ.len()];
        let text = types::schema_text(name);
        match (
            types::read_message(name, &text, payload, true),
            types::read_message(name, &text, payload, false),
        ) {
            (Ok((a, _)), Ok((b, _))) => assert_eq!(a, b, "{}", path.display()),
            (Err(e), _) => assert!(!e.is_empty()),
            (Ok(_), Err(e)) => {
                panic!("{}: the reduced decode refuses what the full one reads: {e}", path.display())
            }
        }
    }
}

#[test]
fn every_schema_and_payload_case_parses_and_decodes_or_fails_typed() {
    use pbvs_datasets::ros2::{Decoder, Definitions, Interest};
    let cases = files("ros2msg_cdr");
    assert!(cases.len() >= 9, "seed corpus missing: {cases:?}");
    let mut decoded = 0;
    for path in cases {
        let data = std::fs::read(&path).unwrap();
        let split = data.iter().position(|&b| b == 0xFF).unwrap_or(data.len());
        let Ok(text) = std::str::from_utf8(&data[..split]) else { continue };
        let payload = data.get(split + 1..).unwrap_or(&[]);
        let (root, text) = text.split_once('\n').unwrap_or(("fuzz/msg/Root", text));
        let Ok(defs) = Definitions::parse(root, text) else { continue };
        let whole = Decoder::new().decode(&defs, payload).is_ok();
        let names: Vec<String> = defs.root().fields.iter().map(|f| f.name.clone()).collect();
        let paths: Vec<&str> = names.iter().map(String::as_str).step_by(2).collect();
        let part = Decoder::new().decode_with(&defs, payload, &Interest::of(&defs, &paths)).is_ok();
        assert!(!whole || part, "{}", path.display());
        decoded += usize::from(whole);
    }
    assert!(decoded >= 9, "the seeds are valid messages");
}

#[test]
fn every_image_case_decodes_to_its_size_or_fails_typed() {
    let cases = files("image_decode");
    assert!(cases.len() >= 4, "seed corpus missing: {cases:?}");
    let mut decoded = 0;
    for path in cases {
        let data = std::fs::read(&path).unwrap();
        let image = pbvs_datasets::image::fuzz_case(&data);
        match image.decode() {
            Ok(d) => {
                assert_eq!(
                    d.pixels.len() as u64,
                    u64::from(d.width) * u64::from(d.height),
                    "{}",
                    path.display()
                );
                decoded += 1;
            }
            Err(e) => assert!(!e.to_string().is_empty() && !e.kind().is_empty(), "{}", path.display()),
        }
    }
    assert!(decoded >= 2, "the seeds include valid images");
}
