//! Any type name (the first line), `ros2msg` schema text and CDR payload (after the first 0xFF
//! byte): the parser gives definitions or a typed error; the decoder gives a value tree or a
//! typed error, never a panic, never a hang (types are visited once each), never an allocation
//! a length field claims before it is checked; every value of a decoded tree can be read.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pbvs_datasets::ros2::{CdrError, Decoder, Definitions, Value, value::Interest};

fn walk(v: Value<'_>, depth: usize) -> usize {
    let mut n = 1;
    let _ = (v.as_f64(), v.as_i64(), v.as_str(), v.count());
    n += v.floats().count();
    if let Some(def) = v.message_def() {
        for k in 0..def.fields.len() {
            if let Some(f) = v.field_at(k) {
                n += walk(f, depth + 1);
            }
        }
    }
    for e in v.elements() {
        n += walk(e, depth + 1);
    }
    assert!(depth <= 64);
    n
}

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0xFF).unwrap_or(data.len());
    let (text, payload) = (&data[..split], data.get(split + 1..).unwrap_or(&[]));
    let Ok(text) = std::str::from_utf8(text) else { return };
    let (root, text) = text.split_once('\n').unwrap_or(("fuzz/msg/Root", text));
    let Ok(defs) = Definitions::parse(root, text) else { return };
    let mut decoder = Decoder::new();
    if let Ok(v) = decoder.decode(&defs, payload) {
        walk(v, 0);
    }
    // A few fields only: the same bytes accepted or refused alike.
    let names: Vec<String> = defs.root().fields.iter().map(|f| f.name.clone()).collect();
    let paths: Vec<&str> = names.iter().map(String::as_str).step_by(2).collect();
    let full = Decoder::new().decode(&defs, payload).map(|_| ());
    let some_ok = decoder.decode_with(&defs, payload, &Interest::of(&defs, &paths)).is_ok();
    // Skipping checks every length as decoding does; it only spares the strings it skips
    // their UTF-8 check.
    match full {
        Ok(()) => assert!(some_ok, "what decodes whole also decodes in part"),
        Err(e) if some_ok => assert!(matches!(e, CdrError::BadString { .. }), "{e}"),
        Err(_) => {}
    }
});
