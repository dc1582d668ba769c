//! A fast path for the one message replay is made of: `pbvs.LedObservation` exactly as pbvs
//! writes it (`{"timestamp":{"sec":…,"nsec":…},"frame_id":"…","points":[{"id":…,"u":…,"v":…},…]}`,
//! no whitespace, this key order, ASCII). Anything else — whitespace, another key order, an absent
//! `id`, an escaped string, a number outside JSON's grammar — returns `None` and the caller decodes
//! with serde_json, which then accepts or reports exactly as it always does. Where the fast path
//! accepts, it gives serde_json's result: integers are checked against `u32`, numbers against
//! JSON's grammar, and floats are parsed with correct rounding (`str::parse`, like serde_json's
//! `float_roundtrip`). A property test checks that equivalence on valid and mutated messages.

use pbvs_core::{LedPoint, nalgebra::Point2};

struct Cursor<'a> {
    /// The message, checked as UTF-8 once: numbers are sliced from it without checking again.
    s: &'a str,
    b: &'a [u8],
    i: usize,
}

impl<'a> Cursor<'a> {
    fn lit(&mut self, s: &[u8]) -> Option<()> {
        let end = self.i.checked_add(s.len())?;
        (self.b.get(self.i..end)? == s).then(|| self.i = end)
    }

    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn digits(&mut self) -> usize {
        let start = self.i;
        while self.peek().is_some_and(|c| c.is_ascii_digit()) {
            self.i += 1;
        }
        self.i - start
    }

    /// A non-negative JSON integer that fits `u32` (no sign, no leading zero, no fraction).
    fn u32(&mut self) -> Option<u32> {
        let start = self.i;
        let n = self.digits();
        if n == 0 || n > 10 || (n > 1 && self.b[start] == b'0') {
            return None;
        }
        if matches!(self.peek(), Some(b'.' | b'e' | b'E')) {
            return None;
        }
        // At most 10 ASCII digits: exact in a u64, then checked against u32.
        let value = self.b[start..self.i].iter().fold(0u64, |acc, d| acc * 10 + u64::from(d - b'0'));
        u32::try_from(value).ok()
    }

    /// A JSON number: `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`, correctly rounded.
    fn f64(&mut self) -> Option<f64> {
        let start = self.i;
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        let int_start = self.i;
        let n = self.digits();
        if n == 0 || (n > 1 && self.b[int_start] == b'0') {
            return None;
        }
        if self.peek() == Some(b'.') {
            self.i += 1;
            if self.digits() == 0 {
                return None;
            }
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if self.digits() == 0 {
                return None;
            }
        }
        let x: f64 = self.s.get(start..self.i)?.parse().ok()?;
        // serde_json refuses numbers that overflow to infinity.
        x.is_finite().then_some(x)
    }

    /// A string of printable ASCII without escapes (the fast path's only strings).
    fn plain_string(&mut self) -> Option<()> {
        self.lit(b"\"")?;
        loop {
            match self.peek()? {
                b'"' => {
                    self.i += 1;
                    return Some(());
                }
                b'\\' | 0..0x20 | 0x80.. => return None,
                _ => self.i += 1,
            }
        }
    }
}

/// The timestamp and points of a `pbvs.LedObservation` in pbvs's own canonical form, or `None`
/// to defer to serde_json.
pub(crate) fn led_observation(bytes: &[u8]) -> Option<(crate::schema::Time, Vec<LedPoint>)> {
    let text = std::str::from_utf8(bytes).ok()?;
    let mut c = Cursor { s: text, b: bytes, i: 0 };
    c.lit(b"{\"timestamp\":{\"sec\":")?;
    let sec = c.u32()?;
    c.lit(b",\"nsec\":")?;
    let nsec = c.u32()?;
    c.lit(b"},\"frame_id\":")?;
    c.plain_string()?;
    c.lit(b",\"points\":[")?;
    let mut points = Vec::with_capacity(4);
    if c.peek() == Some(b']') {
        c.i += 1;
    } else {
        loop {
            c.lit(b"{\"id\":")?;
            let id = if c.peek() == Some(b'n') {
                c.lit(b"null")?;
                None
            } else {
                Some(c.u32()?)
            };
            c.lit(b",\"u\":")?;
            let u = c.f64()?;
            c.lit(b",\"v\":")?;
            let v = c.f64()?;
            c.lit(b"}")?;
            points.push(LedPoint { id, uv: Point2::new(u, v) });
            match c.peek()? {
                b',' => c.i += 1,
                b']' => {
                    c.i += 1;
                    break;
                }
                _ => return None,
            }
        }
    }
    c.lit(b"}")?;
    (c.i == bytes.len()).then_some((crate::schema::Time { sec, nsec }, points))
}

#[cfg(test)]
fn led_points(bytes: &[u8]) -> Option<Vec<LedPoint>> {
    led_observation(bytes).map(|(_, p)| p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema;
    use proptest::prelude::*;

    /// serde_json's reading of the same bytes, as the reader's fallback does it.
    fn serde(bytes: &[u8]) -> Option<Vec<(Option<u32>, u64, u64)>> {
        let m: schema::LedObservation = serde_json::from_slice(bytes).ok()?;
        Some(m.points.iter().map(|p| (p.id, p.u.to_bits(), p.v.to_bits())).collect())
    }

    fn fast(bytes: &[u8]) -> Option<Vec<(Option<u32>, u64, u64)>> {
        led_points(bytes).map(|ps| ps.iter().map(|p| (p.id, p.uv.x.to_bits(), p.uv.y.to_bits())).collect())
    }

    fn message(points: Vec<(Option<u32>, f64, f64)>, sec: u32, nsec: u32) -> Vec<u8> {
        let m = schema::LedObservation {
            timestamp: schema::Time { sec, nsec },
            frame_id: "camera".into(),
            points: points.into_iter().map(|(id, u, v)| schema::LedPoint { id, u, v }).collect(),
        };
        serde_json::to_vec(&m).unwrap()
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1e4..1e4f64,
            any::<f64>().prop_filter("finite", |x| x.is_finite()),
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
            Just(5e-324),
            Just(f64::MAX),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]

        /// Every message pbvs writes takes the fast path and reads back bit for bit.
        #[test]
        fn pbvs_messages_take_the_fast_path(
            points in proptest::collection::vec((proptest::option::of(any::<u32>()), any_f64(), any_f64()), 0..6),
            sec in any::<u32>(),
            nsec in any::<u32>(),
        ) {
            let bytes = message(points.clone(), sec, nsec);
            let expected: Vec<_> = points.iter().map(|(id, u, v)| (*id, u.to_bits(), v.to_bits())).collect();
            prop_assert_eq!(fast(&bytes), Some(expected.clone()));
            prop_assert_eq!(serde(&bytes), Some(expected));
            prop_assert_eq!(led_observation(&bytes).map(|(t, _)| t), Some(schema::Time { sec, nsec }));
        }

        /// Whatever a mutation does, the fast path either defers or agrees with serde_json.
        #[test]
        fn the_fast_path_never_disagrees_with_serde(
            points in proptest::collection::vec((proptest::option::of(0u32..8), any_f64(), any_f64()), 1..5),
            edits in proptest::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<u8>()), 1..4),
        ) {
            let mut bytes = message(points, 12, 345);
            for (at, kind, byte) in edits {
                let i = at.index(bytes.len() + 1);
                let byte = b"0123456789-+.eE,:{}[]\"nul aAz\\"[usize::from(byte) % 30];
                match kind {
                    0 if i < bytes.len() => bytes[i] = byte,
                    1 => bytes.insert(i.min(bytes.len()), byte),
                    _ if i < bytes.len() => { bytes.remove(i); }
                    _ => {}
                }
            }
            if let Some(f) = fast(&bytes) {
                prop_assert_eq!(Some(f), serde(&bytes), "{}", String::from_utf8_lossy(&bytes));
            }
        }
    }

    #[test]
    fn numbers_outside_the_canonical_form_defer_to_serde() {
        let with = |u: &str| {
            format!(
                r#"{{"timestamp":{{"sec":1,"nsec":2}},"frame_id":"camera","points":[{{"id":0,"u":{u},"v":1.5}}]}}"#
            )
        };
        for u in ["01", "1.", ".5", "+1", "-", "nan", "inf", "1e", "1e+", "0x10", "1e400", "--1"] {
            let bytes = with(u).into_bytes();
            assert_eq!(led_points(&bytes), None, "{u}");
        }
        for u in ["-0", "0", "1E+2", "2.5e-3", "-12.75", "123456789012345678901234567890"] {
            let bytes = with(u).into_bytes();
            assert_eq!(fast(&bytes), serde(&bytes), "{u}");
            assert!(fast(&bytes).is_some(), "{u}");
        }
        let escaped = br#"{"timestamp":{"sec":1,"nsec":2},"frame_id":"cam\"era","points":[]}"#;
        assert_eq!(led_points(escaped), None);
        let spaced = br#"{"timestamp": {"sec":1,"nsec":2},"frame_id":"camera","points":[]}"#;
        assert_eq!(led_points(spaced), None);
        let big = br#"{"timestamp":{"sec":4294967296,"nsec":2},"frame_id":"camera","points":[]}"#;
        assert_eq!(led_points(big), None);
    }
}
