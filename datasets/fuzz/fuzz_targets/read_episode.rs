//! Any bytes (a pbvs log or a ROS 2 bag): `read_episode` returns a log or a typed error, never
//! panics, never allocates without bound (libFuzzer's -rss_limit_mb catches a runaway
//! allocation).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(log) = pbvs_datasets::read_episode(data) {
        // Every LED message read became a frame, or a counted duplicate; frames in time order.
        let topic = log.topic_of(pbvs_datasets::Role::Leds);
        let leds = topic.and_then(|t| log.topics.get(t)).map_or(0, |t| t.count);
        assert!(log.observations.len() <= leds);
        assert!(log.observations.windows(2).all(|w| w[0].stamp < w[1].stamp));
        let _ = log.time_span();
    }
});
