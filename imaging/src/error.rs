//! Typed errors of the image level.

/// An image that cannot be made or used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    /// A width or height of zero.
    #[error("an image of {width} × {height} pixels has no pixels")]
    Empty {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// More pixels than [`crate::MAX_PIXELS`].
    #[error("an image of {width} × {height} pixels exceeds the limit of {} pixels", crate::MAX_PIXELS)]
    TooLarge {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// A bit depth outside 1–16.
    #[error("a bit depth of {0} is not supported (1 to 16 bits)")]
    BitDepth(u8),
    /// The pixel buffer does not hold `width × height` values.
    #[error("the pixel buffer holds {actual} values where {expected} were expected")]
    DataLength {
        /// `width × height`.
        expected: usize,
        /// What was given.
        actual: usize,
    },
    /// A pixel above what the bit depth can hold.
    #[error("pixel {index} is {value}, above the {max} a {bits}-bit image can hold")]
    ValueTooLarge {
        /// Its index, row-major.
        index: usize,
        /// Its value.
        value: u16,
        /// The largest value of the bit depth.
        max: u16,
        /// The bit depth.
        bits: u8,
    },
    /// An image whose size differs from the camera's calibration.
    #[error(
        "the image is {width} × {height} pixels but the camera's calibration is {expected_width} × {expected_height}"
    )]
    SizeMismatch {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// The calibration's width (px).
        expected_width: u32,
        /// The calibration's height (px).
        expected_height: u32,
    },
}

impl ImageError {
    /// A stable `snake_case` name of the error.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Empty { .. } => "empty",
            Self::TooLarge { .. } => "too_large",
            Self::BitDepth(_) => "bit_depth",
            Self::DataLength { .. } => "data_length",
            Self::ValueTooLarge { .. } => "value_too_large",
            Self::SizeMismatch { .. } => "size_mismatch",
        }
    }
}

/// A renderer setting outside what the model can mean, naming the setting.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// A setting out of its range.
    #[error("{field} = {value} is out of range: {expected}")]
    Setting {
        /// The setting's name, as in a scenario file.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The camera has no image size (the renderer needs one).
    #[error("the camera has no image size: the renderer needs its width and height")]
    NoImageSize,
    /// The camera's intrinsics are not valid.
    #[error("the camera's intrinsics are not valid")]
    Intrinsics,
    /// The image cannot be made.
    #[error(transparent)]
    Image(#[from] ImageError),
}

impl RenderError {
    /// A stable `snake_case` name of the error.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Setting { .. } => "setting",
            Self::NoImageSize => "no_image_size",
            Self::Intrinsics => "intrinsics",
            Self::Image(e) => e.kind(),
        }
    }
}

/// A detector setting, or an image the detector cannot use.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// A setting out of its range.
    #[error("{field} = {value} is out of range: {expected}")]
    Setting {
        /// The setting's name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The image cannot be used.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// A predicted point of the tracking mode is not finite.
    #[error("predicted point {index} is not finite")]
    NonFinitePrediction {
        /// Its index.
        index: usize,
    },
}

impl DetectError {
    /// A stable `snake_case` name of the error.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Setting { .. } => "setting",
            Self::Image(e) => e.kind(),
            Self::NonFinitePrediction { .. } => "non_finite_prediction",
        }
    }
}
