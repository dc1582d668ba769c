//! Any text: `parse_led_tracks` returns images or a line-numbered error, never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pbvs_core::LedTarget;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        match pbvs_datasets::parse_led_tracks(text, Some(&LedTarget::default())) {
            Ok(frames) => {
                assert!(!frames.is_empty());
                assert!(frames.windows(2).all(|w| w[0].stamp < w[1].stamp));
                assert!(frames.iter().flat_map(|f| &f.points).all(|p| p.uv.x.is_finite() && p.uv.y.is_finite()));
            }
            Err(pbvs_datasets::DatasetError::Csv { line, .. }) => assert!(line >= 1),
            Err(e) => panic!("not a CSV error: {e}"),
        }
    }
});
