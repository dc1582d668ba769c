//! Camera images in logs: `foxglove.CompressedImage` (PNG) and `foxglove.RawImage` in pbvs logs,
//! `sensor_msgs/msg/CompressedImage` (PNG) and `sensor_msgs/msg/Image` in ROS 2 bags.
//!
//! A log's images are kept as logged (compressed bytes stay compressed), so reading a log never
//! allocates more than a small multiple of the file; [`LoggedImage::decode`] decodes one image
//! when it is asked for, after checking its size against [`MAX_IMAGE_PIXELS`] (a PNG header is
//! read before any pixel is) and its data length against the size.

use pbvs_core::Timestamp;

/// The most pixels a logged image may have (8192 × 8192).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;

/// An image's data as logged.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ImageData {
    /// A PNG file (8 or 16-bit grey, or 8-bit RGB/RGBA, read as luma).
    Png(Vec<u8>),
    /// Another compression (`jpeg`, `webp`, …): kept, and named when decoded (pbvs decodes PNG
    /// only, so that a log's other topics stay readable).
    Compressed {
        /// The format as logged.
        format: String,
        /// The bytes.
        data: Vec<u8>,
    },
    /// Uncompressed pixels.
    Raw {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// `mono8`, `mono16`, `8UC1`, `16UC1`, `rgb8` or `bgr8`.
        encoding: String,
        /// Bytes per row.
        step: u32,
        /// 16-bit samples are big-endian.
        big_endian: bool,
        /// The rows.
        data: Vec<u8>,
    },
}

/// One camera image of a log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoggedImage {
    /// Exposure time.
    pub stamp: Timestamp,
    /// The camera's frame.
    pub frame_id: String,
    /// The image as logged.
    pub data: ImageData,
}

/// A decoded single-channel image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DecodedImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Significant bits per pixel, 1–16: a PNG's sample depth (8 or 16), or fewer when its
    /// `sBIT` chunk says so (a 12-bit sensor in a 16-bit PNG), which is what tells a detector the
    /// saturation level.
    pub bit_depth: u8,
    /// Row-major from the top-left, each value below `2^bit_depth`.
    pub pixels: Vec<u16>,
}

/// Why an image cannot be decoded.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ImageDecodeError {
    /// More than [`MAX_IMAGE_PIXELS`] pixels, or a zero size.
    #[error("an image of {width} × {height} pixels is refused (1 to {} pixels)", MAX_IMAGE_PIXELS)]
    Size {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// An encoding pbvs does not read.
    #[error("image encoding {0:?} is not supported (mono8, mono16, 8UC1, 16UC1, rgb8, bgr8, or PNG)")]
    Encoding(String),
    /// The data is shorter than the size says.
    #[error("the image data holds {actual} bytes where {expected} were expected")]
    DataLength {
        /// What the size and step need.
        expected: u64,
        /// What is there.
        actual: u64,
    },
    /// A PNG that cannot be decoded (truncated, corrupt, or of a colour type pbvs does not read).
    #[error("the PNG cannot be decoded: {0}")]
    Png(String),
}

impl ImageDecodeError {
    /// A stable `snake_case` name.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Size { .. } => "size",
            Self::Encoding(_) => "encoding",
            Self::DataLength { .. } => "data_length",
            Self::Png(_) => "png",
        }
    }
}

fn check_size(width: u32, height: u32) -> Result<usize, ImageDecodeError> {
    let n = u64::from(width) * u64::from(height);
    if n == 0 || n > MAX_IMAGE_PIXELS {
        return Err(ImageDecodeError::Size { width, height });
    }
    Ok(n as usize)
}

/// Rec. 601 luma of 8-bit RGB.
fn luma(r: u8, g: u8, b: u8) -> u16 {
    ((299 * u32::from(r) + 587 * u32::from(g) + 114 * u32::from(b) + 500) / 1000) as u16
}

impl LoggedImage {
    /// The image's pixels.
    ///
    /// # Errors
    /// An [`ImageDecodeError`]; nothing larger than [`MAX_IMAGE_PIXELS`] is allocated.
    pub fn decode(&self) -> Result<DecodedImage, ImageDecodeError> {
        match &self.data {
            ImageData::Png(bytes) => decode_png(bytes),
            ImageData::Compressed { format, .. } => Err(ImageDecodeError::Encoding(format.clone())),
            ImageData::Raw { width, height, encoding, step, big_endian, data } => {
                decode_raw(*width, *height, encoding, *step, *big_endian, data)
            }
        }
    }
}

fn decode_raw(
    width: u32,
    height: u32,
    encoding: &str,
    step: u32,
    big_endian: bool,
    data: &[u8],
) -> Result<DecodedImage, ImageDecodeError> {
    let n = check_size(width, height)?;
    let (channels, bytes, bit_depth) = match encoding {
        "mono8" | "8UC1" => (1, 1, 8),
        "mono16" | "16UC1" => (1, 2, 16),
        "rgb8" | "bgr8" => (3, 1, 8),
        other => return Err(ImageDecodeError::Encoding(other.to_owned())),
    };
    let row = u64::from(width) * channels * bytes;
    // A row shorter than its pixels is a malformed header, not a layout to guess at.
    if u64::from(step) < row {
        return Err(ImageDecodeError::DataLength { expected: row, actual: u64::from(step) });
    }
    let step = u64::from(step);
    let expected = step * u64::from(height - 1) + row;
    if (data.len() as u64) < expected {
        return Err(ImageDecodeError::DataLength { expected, actual: data.len() as u64 });
    }
    let mut pixels = Vec::with_capacity(n);
    for y in 0..u64::from(height) {
        let line = &data[(y * step) as usize..(y * step + row) as usize];
        match (channels, bytes) {
            (1, 1) => pixels.extend(line.iter().map(|&b| u16::from(b))),
            (1, _) => pixels.extend(line.chunks_exact(2).map(|c| {
                if big_endian { u16::from_be_bytes([c[0], c[1]]) } else { u16::from_le_bytes([c[0], c[1]]) }
            })),
            _ => {
                pixels.extend(line.chunks_exact(3).map(|c| {
                    if encoding == "bgr8" { luma(c[2], c[1], c[0]) } else { luma(c[0], c[1], c[2]) }
                }))
            }
        }
    }
    Ok(DecodedImage { width, height, bit_depth, pixels })
}

fn decode_png(bytes: &[u8]) -> Result<DecodedImage, ImageDecodeError> {
    let png_error = |e: png::DecodingError| ImageDecodeError::Png(e.to_string());
    let mut decoder = png::Decoder::new(bytes);
    // The header is checked below before the frame buffer exists; the limit also bounds what
    // the decoder allocates for itself.
    decoder.set_limits(png::Limits { bytes: (MAX_IMAGE_PIXELS * 8) as usize });
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(png_error)?;
    let (width, height) = (reader.info().width, reader.info().height);
    let n = check_size(width, height)?;
    // Deflate expands at most 1032:1, so a header claiming more pixels than the file's data
    // can hold is refused before its frame buffer exists.
    let size = reader.output_buffer_size();
    if size as u64 > 1032 * bytes.len() as u64 + 4096 {
        return Err(ImageDecodeError::Png(format!(
            "its header claims {width} × {height} pixels, more than its {} bytes can hold",
            bytes.len()
        )));
    }
    let mut buffer = vec![0; size];
    let frame = reader.next_frame(&mut buffer).map_err(png_error)?;
    let data = &buffer[..frame.buffer_size()];
    let (color, depth) = (frame.color_type, frame.bit_depth);
    let pixels: Vec<u16> = match (color, depth) {
        (png::ColorType::Grayscale, png::BitDepth::Sixteen) => {
            data.chunks_exact(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect()
        }
        (png::ColorType::Grayscale, _) => data.iter().map(|&b| u16::from(b)).collect(),
        (png::ColorType::GrayscaleAlpha, png::BitDepth::Eight) => {
            data.chunks_exact(2).map(|c| u16::from(c[0])).collect()
        }
        (png::ColorType::Rgb, png::BitDepth::Eight) => {
            data.chunks_exact(3).map(|c| luma(c[0], c[1], c[2])).collect()
        }
        (png::ColorType::Rgba, png::BitDepth::Eight) => {
            data.chunks_exact(4).map(|c| luma(c[0], c[1], c[2])).collect()
        }
        other => return Err(ImageDecodeError::Png(format!("colour type {other:?} is not read"))),
    };
    if pixels.len() != n {
        return Err(ImageDecodeError::DataLength { expected: n as u64, actual: pixels.len() as u64 });
    }
    let container: u8 = if depth == png::BitDepth::Sixteen { 16 } else { 8 };
    // A grey PNG whose sBIT chunk gives fewer significant bits holds samples scaled to the full
    // range (PNG 1.2, 12.5); the right shift recovers the original values exactly.
    let significant = match (color, reader.info().sbit.as_deref()) {
        (png::ColorType::Grayscale | png::ColorType::GrayscaleAlpha, Some(&[bits, ..]))
            if (1..container).contains(&bits) =>
        {
            bits
        }
        _ => container,
    };
    let mut pixels = pixels;
    if significant < container {
        let shift = container - significant;
        pixels.iter_mut().for_each(|v| *v >>= shift);
    }
    Ok(DecodedImage { width, height, bit_depth: significant, pixels })
}

/// A grey PNG of `image` (8-bit when `bit_depth` ≤ 8, else 16-bit), with fixed settings so
/// that the same pixels give the same bytes. A depth other than 8 or 16 (a 12-bit sensor) is
/// written as the PNG specification asks: samples scaled to the full range, `v·(2^c − 1)/(2^b −
/// 1)` rounded, and an `sBIT` chunk giving `b`, so that viewers show the full range and
/// [`LoggedImage::decode`] returns the original values and depth (the right shift by `c − b`
/// inverts the scaling exactly).
///
/// # Errors
/// A size outside 1–[`MAX_IMAGE_PIXELS`], a depth outside 1–16, pixels that do not match the
/// size or exceed the depth.
pub fn encode_png(image: &DecodedImage) -> Result<Vec<u8>, ImageDecodeError> {
    let n = check_size(image.width, image.height)?;
    if image.pixels.len() != n {
        return Err(ImageDecodeError::DataLength { expected: n as u64, actual: image.pixels.len() as u64 });
    }
    let bits = image.bit_depth;
    if !(1..=16).contains(&bits) {
        return Err(ImageDecodeError::Encoding(format!("a bit depth of {bits}: 1–16 are written")));
    }
    let max = u32::MAX >> (32 - u32::from(bits));
    if let Some(v) = image.pixels.iter().find(|&&v| u32::from(v) > max) {
        return Err(ImageDecodeError::Encoding(format!("a {bits}-bit image with the value {v}")));
    }
    let eight = bits <= 8;
    let container: u32 = if eight { 8 } else { 16 };
    let full = (1u32 << container) - 1;
    let scale = |v: u16| -> u32 {
        if u32::from(bits) == container { u32::from(v) } else { (u32::from(v) * full + max / 2) / max }
    };
    let data: Vec<u8> = if eight {
        image.pixels.iter().map(|&v| scale(v) as u8).collect()
    } else {
        image.pixels.iter().flat_map(|&v| (scale(v) as u16).to_be_bytes()).collect()
    };
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, image.width, image.height);
        e.set_color(png::ColorType::Grayscale);
        e.set_depth(if eight { png::BitDepth::Eight } else { png::BitDepth::Sixteen });
        e.set_compression(png::Compression::Default);
        e.set_filter(png::FilterType::Sub);
        let mut w = e.write_header().map_err(|e| ImageDecodeError::Png(e.to_string()))?;
        if u32::from(bits) != container {
            w.write_chunk(png::chunk::sBIT, &[bits]).map_err(|e| ImageDecodeError::Png(e.to_string()))?;
        }
        w.write_image_data(&data).map_err(|e| ImageDecodeError::Png(e.to_string()))?;
    }
    Ok(out)
}

/// The logged image a fuzz input stands for (the fuzz target and its replay on stable share it):
/// byte 0 even → the rest is a PNG; odd → a raw image whose encoding is picked by byte 0 / 2,
/// width and height are bytes 1–2 and 3–4 (little-endian), step bytes 5–6, big-endian if byte 7
/// is odd, the rest its data. Feature `fuzzing`.
#[cfg(feature = "fuzzing")]
#[must_use]
pub fn fuzz_case(data: &[u8]) -> LoggedImage {
    let (stamp, frame_id) = (Timestamp(0), String::new());
    let Some((&pick, rest)) = data.split_first() else {
        return LoggedImage { stamp, frame_id, data: ImageData::Png(Vec::new()) };
    };
    if pick % 2 == 0 {
        return LoggedImage { stamp, frame_id, data: ImageData::Png(rest.to_vec()) };
    }
    let word = |i: usize| {
        u32::from(u16::from_le_bytes([*rest.get(i).unwrap_or(&0), *rest.get(i + 1).unwrap_or(&0)]))
    };
    let encodings = ["mono8", "mono16", "8UC1", "16UC1", "rgb8", "bgr8", "yuv422", ""];
    LoggedImage {
        stamp,
        frame_id,
        data: ImageData::Raw {
            width: word(0),
            height: word(2),
            encoding: encodings[usize::from(pick / 2) % encodings.len()].to_owned(),
            step: word(4),
            big_endian: rest.get(6).is_some_and(|b| b % 2 == 1),
            data: rest.get(7..).unwrap_or(&[]).to_vec(),
        },
    }
}

const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Base64 (RFC 4648, with padding): how JSON carries an image's bytes.
#[must_use]
pub fn base64_encode(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = u32::from(b[0]) << 16 | u32::from(b[1]) << 8 | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Decodes base64 (RFC 4648; padding optional; no whitespace).
///
/// # Errors
/// A character outside the alphabet, or a length no encoding gives.
pub fn base64_decode(text: &str) -> Result<Vec<u8>, String> {
    let body = text.trim_end_matches('=');
    if text.len() - body.len() > 2 || body.len() % 4 == 1 {
        return Err(format!("{} base64 characters is not a valid length", text.len()));
    }
    let value = |c: u8| -> Result<u32, String> {
        Ok(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return Err(format!("{:?} is not a base64 character", c as char)),
        } as u32)
    };
    let mut out = Vec::with_capacity(body.len() / 4 * 3 + 2);
    for chunk in body.as_bytes().chunks(4) {
        let mut n = 0u32;
        for (k, &c) in chunk.iter().enumerate() {
            n |= value(c)? << (18 - 6 * k);
        }
        let bytes = n.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trips_and_refuses_junk() {
        for n in 0..40usize {
            let bytes: Vec<u8> = (0..n).map(|i| (i * 37 + 11) as u8).collect();
            let text = base64_encode(&bytes);
            assert_eq!(base64_decode(&text).unwrap(), bytes, "{n}");
        }
        assert_eq!(base64_encode(b"pbvs"), "cGJ2cw==");
        assert!(base64_decode("cGJ2c*==").is_err());
        assert!(base64_decode("c").is_err());
    }

    /// A 12-bit image is a 16-bit PNG scaled to the full range with `sBIT` = 12, as the PNG
    /// specification asks (viewers show its full range), and decodes to its own values and depth
    /// (a detector then knows that 4095 is saturated).
    #[test]
    fn a_12_bit_image_is_a_full_range_png_with_its_significant_bits() {
        let image = DecodedImage { width: 4, height: 1, bit_depth: 12, pixels: vec![0, 1, 2048, 4095] };
        let png = encode_png(&image).unwrap();
        let mut reader = png::Decoder::new(png.as_slice()).read_info().unwrap();
        assert_eq!(reader.info().bit_depth, png::BitDepth::Sixteen);
        assert_eq!(reader.info().sbit.as_deref(), Some(&[12u8][..]));
        let mut buffer = vec![0; reader.output_buffer_size()];
        reader.next_frame(&mut buffer).unwrap();
        let stored: Vec<u16> = buffer.chunks_exact(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect();
        assert_eq!(stored, [0, 16, 32776, 65535]);
        let logged = LoggedImage { stamp: Timestamp(0), frame_id: String::new(), data: ImageData::Png(png) };
        assert_eq!(logged.decode().unwrap(), image);
        // Values beyond the depth, or a depth beyond 16, are refused.
        let over = DecodedImage { pixels: vec![0, 0, 0, 4096], ..image.clone() };
        assert_eq!(encode_png(&over).unwrap_err().kind(), "encoding");
        assert_eq!(encode_png(&DecodedImage { bit_depth: 17, ..image }).unwrap_err().kind(), "encoding");
    }

    #[test]
    fn png_round_trips_8_and_16_bit_and_bad_input_is_typed() {
        for bits in [1u8, 5, 8, 10, 12, 16] {
            let max = (1u32 << bits) - 1;
            let pixels: Vec<u16> = (0..64 * 48).map(|i| (i * 7 % (max + 1)) as u16).collect();
            let image = DecodedImage { width: 64, height: 48, bit_depth: bits, pixels };
            let png = encode_png(&image).unwrap();
            assert_eq!(encode_png(&image).unwrap(), png, "the same pixels give the same bytes");
            let logged = LoggedImage {
                stamp: Timestamp(0),
                frame_id: "camera".into(),
                data: ImageData::Png(png.clone()),
            };
            assert_eq!(logged.decode().unwrap(), image);
            // Truncated inside the header or the pixel data: a typed error, never a panic. (Cut
            // after the pixel data, only the end marker is lost and every pixel is there.)
            for cut in [0, 8, 30, png.len() / 2] {
                let t = LoggedImage { data: ImageData::Png(png[..cut].to_vec()), ..logged.clone() };
                assert_eq!(t.decode().err().map(|e| e.kind()), Some("png"), "cut at {cut}");
            }
            for cut in 0..png.len() {
                let t = LoggedImage { data: ImageData::Png(png[..cut].to_vec()), ..logged.clone() };
                if let Ok(d) = t.decode() {
                    assert_eq!(d, image, "a PNG cut at {cut} decodes to other pixels");
                }
            }
        }
        // A header claiming 100,000 × 100,000 pixels is refused before any pixel is allocated.
        let mut huge =
            encode_png(&DecodedImage { width: 1, height: 1, bit_depth: 8, pixels: vec![0] }).unwrap();
        huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = png_crc(&huge[12..29]);
        huge[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = LoggedImage { stamp: Timestamp(0), frame_id: String::new(), data: ImageData::Png(huge) }
            .decode()
            .unwrap_err();
        assert!(matches!(e.kind(), "size" | "png"), "{e}");
        // Raw: every encoding, a short buffer, an unknown encoding.
        let raw = |encoding: &str, step, data: Vec<u8>| LoggedImage {
            stamp: Timestamp(0),
            frame_id: String::new(),
            data: ImageData::Raw {
                width: 2,
                height: 2,
                encoding: encoding.into(),
                step,
                big_endian: true,
                data,
            },
        };
        assert_eq!(raw("mono8", 3, vec![1, 2, 9, 3, 4]).decode().unwrap().pixels, vec![1, 2, 3, 4]);
        assert_eq!(
            raw("mono16", 4, vec![0, 1, 1, 0, 0, 2, 2, 0]).decode().unwrap().pixels,
            vec![1, 256, 2, 512]
        );
        assert_eq!(raw("rgb8", 6, vec![255; 12]).decode().unwrap().pixels, vec![255; 4]);
        assert_eq!(raw("mono8", 2, vec![1, 2, 3]).decode().unwrap_err().kind(), "data_length");
        assert_eq!(
            raw("mono8", 1, vec![1, 2, 3, 4]).decode().unwrap_err().kind(),
            "data_length",
            "step < row"
        );
        assert_eq!(raw("yuv422", 4, vec![0; 8]).decode().unwrap_err().kind(), "encoding");
        let big = LoggedImage {
            stamp: Timestamp(0),
            frame_id: String::new(),
            data: ImageData::Raw {
                width: 100_000,
                height: 100_000,
                encoding: "mono8".into(),
                step: 100_000,
                big_endian: false,
                data: vec![],
            },
        };
        assert_eq!(big.decode().unwrap_err().kind(), "size");
    }

    /// CRC-32 of a PNG chunk (type and data), as the format defines it.
    fn png_crc(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
}
