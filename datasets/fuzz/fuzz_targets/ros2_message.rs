//! Any payload for every ROS 2 type pbvs reads (the first byte picks the type, with the schema
//! rosbag2 would embed): a description or a typed error, never a panic, and the reduced decode
//! every message after the first gets reads the same fields as the full one.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

use pbvs_datasets::ros2::types;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, payload)) = data.split_first() else { return };
    static READERS: OnceLock<Vec<types::MessageReader>> = OnceLock::new();
    let readers = READERS.get_or_init(|| {
        types::READ.iter().map(|n| types::MessageReader::new(n, &types::schema_text(n)).unwrap()).collect()
    });
    let mut reader = readers[pick as usize % readers.len()].clone();
    let first = reader.read(payload, true);
    let later = reader.read(payload, false);
    match (first, later) {
        (Ok((a, _)), Ok((b, _))) => assert_eq!(a, b, "the reduced decode reads the same fields"),
        // The first message also checks its frame name; a later one skips it (LED topics).
        (Err(_), _) => {}
        (Ok(_), Err(e)) => panic!("the reduced decode refuses what the full one reads: {e}"),
    }
});
