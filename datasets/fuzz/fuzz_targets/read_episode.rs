//! Any bytes: `read_episode` returns a log or a typed error, never panics, never allocates
//! without bound (libFuzzer's -rss_limit_mb catches a runaway allocation).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(log) = pbvs_datasets::read_episode(data) {
        // every /camera/leds message read became one observation
        let leds = log.topics.get(pbvs_datasets::topics::LEDS).map_or(0, |t| t.count);
        assert_eq!(leds, log.observations.len());
        let _ = log.time_span();
    }
});
