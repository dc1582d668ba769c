//! What one decoded message gives, whatever its encoding (pbvs JSON or ROS 2 CDR): the readers
//! decode into it and the assembly builds an episode from it.

use std::sync::Arc;

use pbvs_core::{LedPoint, LedTarget, Pose, Twist, nalgebra::Vector3};

use crate::calibration::CameraCalibration;
use crate::schema;

/// One transform of a transform message: `parent_from_child` at `stamp` (`None`: unset).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Transform {
    pub parent: String,
    pub child: String,
    pub stamp: Option<u64>,
    pub parent_from_child: Pose,
}

/// What one message gives.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Item {
    /// An image's LED points; `unreadable_ids`: labels that are not LED indices (read as
    /// unlabeled).
    Leds {
        points: Vec<LedPoint>,
        unreadable_ids: usize,
    },
    Calibration(Box<CameraCalibration>),
    Target(LedTarget),
    /// A twist and the frame it is expressed in (shared: one frame name per topic, normally).
    Twist {
        frame_id: Arc<str>,
        twist: Twist,
    },
    /// The pose of the object frame in `frame_id`.
    Pose {
        frame_id: Arc<str>,
        pose: Pose,
    },
    Transforms(Vec<Transform>),
    Estimate(Box<schema::PoseEstimate>),
    /// The servoing state's `x` and `y`.
    State(Vector3<f64>, Vector3<f64>),
    /// A camera image, as logged.
    Image {
        frame_id: String,
        data: crate::image::ImageData,
    },
    /// Decoded and checked against its schema, nothing kept (viewing topics).
    Checked,
}
