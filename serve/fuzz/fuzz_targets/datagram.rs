//! Any bytes as a datagram: a typed refusal, or a message whose values are finite and which
//! encodes back to a datagram that decodes to the same message; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pbvs_serve::{Message, wire};

fuzz_target!(|data: &[u8]| {
    let Ok(d) = wire::decode_datagram(data) else { return };
    match &d.message {
        Message::Leds(o) => assert!(o.points.iter().all(|p| p.uv.x.is_finite() && p.uv.y.is_finite())),
        Message::Twist { twist, .. } => assert!(twist.is_finite()),
    }
    assert_eq!(wire::decode_datagram(&wire::encode_datagram(&d)).unwrap(), d);
});
