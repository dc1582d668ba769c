//! CDR, the encoding of ROS 2 messages: a 4-byte encapsulation header, then the body.
//!
//! ```text
//! header   00 00 xx xx   big-endian plain CDR (XCDR1)       00 01 xx xx   little-endian (XCDR1)
//!          00 06 xx xx   big-endian XCDR2 (final types)     00 07 xx xx   little-endian XCDR2
//! body     primitives aligned to their size (XCDR2: to at most 4) from the first body byte;
//!          string: u32 length including the NUL, the bytes, the NUL;
//!          sequence: u32 count, then the elements; fixed array: the elements only
//! ```
//!
//! The reader is input from strangers: every length is checked against the bytes that remain
//! before anything is allocated for it.

/// Why a CDR payload cannot be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    /// Fewer than 4 bytes, or an encapsulation this reader does not know.
    #[error("CDR encapsulation {0:02x?} is not plain CDR or XCDR2 (big or little endian)")]
    Encapsulation(Vec<u8>),
    /// The payload ends before a value.
    #[error("CDR payload ends at byte {at}: {need} more bytes needed")]
    Truncated {
        /// Body offset.
        at: usize,
        /// Bytes needed.
        need: usize,
    },
    /// A string or sequence length larger than what remains.
    #[error("{}", length_message(*at, *claimed, *element_bytes, *available))]
    Length {
        /// Body offset of the length.
        at: usize,
        /// The declared length (elements for a sequence, bytes for a string).
        claimed: u64,
        /// The fewest bytes one element takes (1 for a string's bytes).
        element_bytes: usize,
        /// Bytes left.
        available: usize,
    },
    /// A string that is not UTF-8 or lacks its terminating NUL.
    #[error("CDR string at byte {at} is not a NUL-terminated UTF-8 string")]
    BadString {
        /// Body offset.
        at: usize,
    },
    /// A payload larger than 4 GiB (offsets are 32-bit).
    #[error("CDR payload of {0} bytes is larger than 4 GiB")]
    TooLarge(usize),
    /// A type the decoder does not read (wide strings).
    #[error("CDR type {0} is not supported")]
    Unsupported(&'static str),
    /// A message holding more values than the decoder keeps for one message.
    #[error("CDR message holds more than {limit} values")]
    TooManyValues {
        /// The bound.
        limit: usize,
    },
}

fn length_message(at: usize, claimed: u64, element_bytes: usize, available: usize) -> String {
    if element_bytes == 1 {
        format!("CDR length of {claimed} bytes at byte {at} exceeds the {available} bytes left")
    } else {
        format!(
            "CDR sequence of {claimed} elements at byte {at} needs at least {} bytes ({element_bytes} each); \
             {available} left",
            claimed.saturating_mul(element_bytes as u64)
        )
    }
}

/// A cursor over one CDR payload.
#[derive(Clone, Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

macro_rules! read_prim {
    ($name:ident, $ty:ty, $n:expr) => {
        /// Reads one value, aligned.
        ///
        /// # Errors
        /// [`CdrError::Truncated`] when the payload ends.
        pub fn $name(&mut self) -> Result<$ty, CdrError> {
            let b = self.take_aligned($n)?;
            let a: [u8; $n] = b.try_into().expect("length checked");
            Ok(if self.little { <$ty>::from_le_bytes(a) } else { <$ty>::from_be_bytes(a) })
        }
    };
}

impl<'a> CdrReader<'a> {
    /// A reader over a whole payload, header included.
    ///
    /// # Errors
    /// [`CdrError::Encapsulation`] for a header that is not plain CDR or XCDR2.
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        let header = payload.get(..4).ok_or_else(|| CdrError::Encapsulation(payload.to_vec()))?;
        let (little, max_align) = match (header[0], header[1]) {
            (0, 0) => (false, 8),
            (0, 1) => (true, 8),
            (0, 6) => (false, 4),
            (0, 7) => (true, 4),
            _ => return Err(CdrError::Encapsulation(header.to_vec())),
        };
        Ok(Self { body: &payload[4..], pos: 0, little, max_align })
    }

    /// Whether the body is little-endian.
    #[must_use]
    pub fn little_endian(&self) -> bool {
        self.little
    }

    /// The whole body (after the 4-byte header).
    #[must_use]
    pub fn body(&self) -> &'a [u8] {
        self.body
    }

    /// Body bytes not yet read.
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    /// The current body offset.
    #[must_use]
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Skips to the next multiple of `n` (capped at the encoding's largest alignment).
    ///
    /// # Errors
    /// [`CdrError::Truncated`] when the padding runs past the end.
    pub fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let n = n.min(self.max_align);
        let pad = (n - self.pos % n) % n;
        if pad > self.remaining() {
            return Err(CdrError::Truncated { at: self.pos, need: pad });
        }
        self.pos += pad;
        Ok(())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        if n > self.remaining() {
            return Err(CdrError::Truncated { at: self.pos, need: n - self.remaining() });
        }
        let b = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(b)
    }

    fn take_aligned(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        self.align(n)?;
        self.take(n)
    }

    read_prim!(u16, u16, 2);
    read_prim!(i16, i16, 2);
    read_prim!(u32, u32, 4);
    read_prim!(i32, i32, 4);
    read_prim!(u64, u64, 8);
    read_prim!(i64, i64, 8);
    read_prim!(f32, f32, 4);
    read_prim!(f64, f64, 8);

    /// One byte.
    ///
    /// # Errors
    /// [`CdrError::Truncated`] when the payload ends.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }

    /// A sequence's element count, checked: `count × min_element_size` must fit in what remains.
    ///
    /// # Errors
    /// [`CdrError::Length`] for a count the payload cannot hold.
    pub fn sequence_len(&mut self, min_element_size: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.u32()?;
        let need = u64::from(n).saturating_mul(min_element_size as u64);
        if need > self.remaining() as u64 {
            return Err(CdrError::Length {
                at,
                claimed: u64::from(n),
                element_bytes: min_element_size,
                available: self.remaining(),
            });
        }
        Ok(n as usize)
    }

    /// A string (its bytes, without the NUL), borrowed from the payload.
    ///
    /// # Errors
    /// [`CdrError::Length`] or [`CdrError::BadString`].
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        if n > self.remaining() {
            return Err(CdrError::Length {
                at,
                claimed: n as u64,
                element_bytes: 1,
                available: self.remaining(),
            });
        }
        if n == 0 {
            return Ok(""); // some writers give an empty string no terminator
        }
        let b = self.take(n)?;
        let (text, nul) = b.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::BadString { at });
        }
        std::str::from_utf8(text).map_err(|_| CdrError::BadString { at })
    }

    /// Skips a string (its length checked against what remains; its bytes are not validated:
    /// nothing reads them).
    ///
    /// # Errors
    /// [`CdrError::Length`] for a length the payload cannot hold.
    pub fn skip_string(&mut self) -> Result<(), CdrError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        if n > self.remaining() {
            return Err(CdrError::Length {
                at,
                claimed: n as u64,
                element_bytes: 1,
                available: self.remaining(),
            });
        }
        self.pos += n;
        Ok(())
    }

    /// Skips `n` primitives of `size` bytes each (aligned once: they are contiguous).
    ///
    /// # Errors
    /// [`CdrError::Truncated`] when the payload ends.
    pub fn skip_primitives(&mut self, size: usize, n: usize) -> Result<(), CdrError> {
        if n == 0 {
            return Ok(());
        }
        self.align(size)?;
        let bytes = size.checked_mul(n).ok_or(CdrError::Length {
            at: self.pos,
            claimed: n as u64,
            element_bytes: size,
            available: self.remaining(),
        })?;
        self.take(bytes).map(|_| ())
    }
}

/// Writes plain CDR: little-endian (`00 01 00 00`, what rosbag2 records on every common
/// machine) or big-endian (`00 00 00 00`).
#[derive(Clone, Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
    big: bool,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

macro_rules! write_prim {
    ($name:ident, $ty:ty) => {
        /// Writes one value, aligned.
        pub fn $name(&mut self, v: $ty) {
            self.align(std::mem::size_of::<$ty>());
            if self.big {
                self.buf.extend_from_slice(&v.to_be_bytes());
            } else {
                self.buf.extend_from_slice(&v.to_le_bytes());
            }
        }
    };
}

impl CdrWriter {
    /// A little-endian payload with its encapsulation header.
    #[must_use]
    pub fn new() -> Self {
        Self { buf: vec![0, 1, 0, 0], big: false }
    }

    /// A big-endian payload with its encapsulation header.
    #[must_use]
    pub fn big_endian() -> Self {
        Self { buf: vec![0, 0, 0, 0], big: true }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    write_prim!(u16, u16);
    write_prim!(i16, i16);
    write_prim!(u32, u32);
    write_prim!(i32, i32);
    write_prim!(u64, u64);
    write_prim!(i64, i64);
    write_prim!(f32, f32);
    write_prim!(f64, f64);

    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A boolean (one byte, 0 or 1).
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// A string: its length with the NUL, the bytes, the NUL.
    ///
    /// # Panics
    /// A string longer than `u32::MAX` bytes (never for pbvs's names).
    pub fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len() + 1).expect("a string shorter than 4 GB"));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence's count.
    ///
    /// # Panics
    /// More than `u32::MAX` elements.
    pub fn sequence_len(&mut self, n: usize) {
        self.u32(u32::try_from(n).expect("fewer than 4 G elements"));
    }

    /// The payload.
    #[must_use]
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_reads_back_with_alignment() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        w.string("camera");
        w.u32(3);
        w.i16(-2);
        w.f64(-0.25);
        let bytes = w.finish();
        // u8 at 0, pad to 8, f64 at 8..16, string length at 16, "camera\0" 20..27, pad to 28, …
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(bytes.len(), 4 + 48);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "camera");
        assert_eq!(r.u32().unwrap(), 3);
        assert_eq!(r.i16().unwrap(), -2);
        assert_eq!(r.f64().unwrap(), -0.25);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn big_endian_and_xcdr2_alignment() {
        // Big-endian: u32 1, then f64 2.0 at offset 8 (XCDR1) or 4 (XCDR2).
        let mut be = vec![0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0];
        be.extend_from_slice(&2.0f64.to_be_bytes());
        let mut r = CdrReader::new(&be).unwrap();
        assert_eq!((r.u32().unwrap(), r.f64().unwrap()), (1, 2.0));
        let mut x2 = vec![0, 7, 0, 0, 1, 0, 0, 0];
        x2.extend_from_slice(&2.0f64.to_le_bytes());
        let mut r = CdrReader::new(&x2).unwrap();
        assert_eq!((r.u32().unwrap(), r.f64().unwrap()), (1, 2.0));
    }

    #[test]
    fn lengths_are_checked_before_use() {
        let mut w = CdrWriter::new();
        w.u32(u32::MAX); // a string claiming 4 GB
        let bytes = w.finish();
        assert!(matches!(CdrReader::new(&bytes).unwrap().string(), Err(CdrError::Length { .. })));
        assert!(matches!(CdrReader::new(&bytes).unwrap().sequence_len(8), Err(CdrError::Length { .. })));
        assert!(matches!(CdrReader::new(&[0, 1]), Err(CdrError::Encapsulation(_))));
        assert!(matches!(CdrReader::new(&[9, 9, 0, 0]), Err(CdrError::Encapsulation(_))));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 1]).unwrap();
        assert!(matches!(r.f64(), Err(CdrError::Truncated { .. })));
        // A string without its NUL.
        let bad = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        assert!(matches!(CdrReader::new(&bad).unwrap().string(), Err(CdrError::BadString { .. })));
    }
}
