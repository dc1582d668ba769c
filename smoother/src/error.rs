//! Why a log could not be smoothed.

/// Why a log could not be smoothed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SmootherError {
    /// No frames.
    #[error("the log has no frames")]
    Empty,
    /// Frame timestamps must increase strictly (the prior divides by the interval).
    #[error("frame {frame}: its timestamp is not after the previous frame's")]
    NonIncreasingStamp {
        /// Index of the offending frame.
        frame: usize,
    },
    /// The camera twists must be one per frame.
    #[error("{twists} camera twists for {frames} frames (one per frame is needed)")]
    TwistCount {
        /// Frames.
        frames: usize,
        /// Twists given.
        twists: usize,
    },
    /// A camera twist with a NaN or infinite component.
    #[error("frame {frame}: the camera twist is not finite")]
    NonFiniteTwist {
        /// Index of the frame whose twist is bad.
        frame: usize,
    },
    /// No frame has 4 usable points, so there is no pose to start from.
    #[error("no frame has 4 usable LED points: there is no pose to start from")]
    NoInitialPose,
    /// The per-frame poses the smoother starts from put an LED behind the camera or at an
    /// infinite cost (a pixel no pose explains).
    #[error("the starting poses put an LED behind the camera: the LED points do not fit the target model")]
    UnusableStart,
    /// The damped normal equations stayed indefinite (an unobservable trajectory).
    #[error("the normal equations are not positive definite at iteration {iteration}")]
    Singular {
        /// Gauss–Newton iteration.
        iteration: usize,
    },
    /// A setting out of its domain.
    #[error("invalid smoother setting: {0}")]
    InvalidSetting(&'static str),
}

impl SmootherError {
    /// A stable `snake_case` name of the variant.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Empty => "empty",
            Self::NonIncreasingStamp { .. } => "non_increasing_stamp",
            Self::TwistCount { .. } => "twist_count",
            Self::NonFiniteTwist { .. } => "non_finite_twist",
            Self::NoInitialPose => "no_initial_pose",
            Self::UnusableStart => "unusable_start",
            Self::Singular { .. } => "singular",
            Self::InvalidSetting(_) => "invalid_setting",
        }
    }
}
