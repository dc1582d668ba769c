//! A single-channel image.

use crate::ImageError;

/// The most pixels an image may have (8192 × 8192): a header claiming more is refused before
/// anything is allocated.
pub const MAX_PIXELS: u64 = 1 << 26;

/// A single-channel image of `width × height` grey levels, row-major from the top-left pixel,
/// of `bit_depth` bits (1–16) stored as `u16`.
///
/// Pixel coordinates follow [`pbvs_core::PinholeIntrinsics`]: the image spans
/// `[0, width) × [0, height)` with the origin at the top-left corner, so pixel `(i, j)` covers
/// `[i, i + 1) × [j, j + 1)` and its centre is `(i + ½, j + ½)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    width: u32,
    height: u32,
    bit_depth: u8,
    data: Vec<u16>,
}

fn check_size(width: u32, height: u32, bit_depth: u8) -> Result<usize, ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(ImageError::TooLarge { width, height });
    }
    if !(1..=16).contains(&bit_depth) {
        return Err(ImageError::BitDepth(bit_depth));
    }
    Ok(width as usize * height as usize)
}

impl GrayImage {
    /// A black image.
    ///
    /// # Errors
    /// A zero size, more than [`MAX_PIXELS`] pixels, a bit depth outside 1–16.
    pub fn new(width: u32, height: u32, bit_depth: u8) -> Result<Self, ImageError> {
        let n = check_size(width, height, bit_depth)?;
        Ok(Self { width, height, bit_depth, data: vec![0; n] })
    }

    /// An image from its pixels, row-major from the top-left.
    ///
    /// # Errors
    /// As [`GrayImage::new`]; a buffer of another length; a value above the bit depth's range.
    pub fn from_pixels(width: u32, height: u32, bit_depth: u8, data: Vec<u16>) -> Result<Self, ImageError> {
        let n = check_size(width, height, bit_depth)?;
        if data.len() != n {
            return Err(ImageError::DataLength { expected: n, actual: data.len() });
        }
        let max = max_value(bit_depth);
        if let Some(index) = data.iter().position(|&v| v > max) {
            return Err(ImageError::ValueTooLarge { index, value: data[index], max, bits: bit_depth });
        }
        Ok(Self { width, height, bit_depth, data })
    }

    /// An 8-bit image from bytes, row-major from the top-left (`mono8`).
    ///
    /// # Errors
    /// As [`GrayImage::from_pixels`].
    pub fn from_mono8(width: u32, height: u32, bytes: &[u8]) -> Result<Self, ImageError> {
        let n = check_size(width, height, 8)?;
        if bytes.len() != n {
            return Err(ImageError::DataLength { expected: n, actual: bytes.len() });
        }
        Ok(Self { width, height, bit_depth: 8, data: bytes.iter().map(|&b| u16::from(b)).collect() })
    }

    /// Width (px).
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height (px).
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Bits per pixel.
    #[must_use]
    pub fn bit_depth(&self) -> u8 {
        self.bit_depth
    }

    /// The largest value a pixel can hold, `2^bit_depth − 1`.
    #[must_use]
    pub fn max_value(&self) -> u16 {
        max_value(self.bit_depth)
    }

    /// Every pixel, row-major from the top-left.
    #[must_use]
    pub fn pixels(&self) -> &[u16] {
        &self.data
    }

    /// The pixel at column `x`, row `y`, if inside.
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> Option<u16> {
        (x < self.width && y < self.height).then(|| self.data[y as usize * self.width as usize + x as usize])
    }

    /// Mutable pixels (the caller keeps them within [`GrayImage::max_value`]).
    pub(crate) fn pixels_mut(&mut self) -> &mut [u16] {
        &mut self.data
    }
}

/// `2^bits − 1`.
#[must_use]
pub fn max_value(bits: u8) -> u16 {
    if bits >= 16 { u16::MAX } else { (1u16 << bits) - 1 }
}
