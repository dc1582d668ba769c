//! The identity pose filter.

use pbvs_core::{FilterError, PoseEstimate, PoseFilter, Timestamp};

/// The identity filter: every measurement passes unchanged.
///
/// It has no motion model, so [`PoseFilter::predict`] returns `None`: on a dropped frame the servo
/// loop then stops the robot rather than act on a stale pose.
#[derive(Clone, Debug, Default)]
pub struct Passthrough {
    last_stamp: Option<Timestamp>,
}

impl PoseFilter for Passthrough {
    /// # Errors
    /// [`FilterError::NonFinite`] for a pose with NaN or infinite entries;
    /// [`FilterError::OutOfOrder`] for a measurement older than the previous one.
    fn update(&mut self, measured: &PoseEstimate) -> Result<PoseEstimate, FilterError> {
        let c_from_o = &measured.c_from_o;
        let finite = c_from_o.translation.vector.iter().all(|v| v.is_finite())
            && c_from_o.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(FilterError::NonFinite);
        }
        if let Some(last) = self.last_stamp
            && measured.stamp < last
        {
            return Err(FilterError::OutOfOrder { stamp: measured.stamp, state: last });
        }
        self.last_stamp = Some(measured.stamp);
        Ok(measured.clone())
    }

    fn predict(&mut self, _stamp: Timestamp) -> Option<PoseEstimate> {
        None
    }

    fn reset(&mut self) {
        self.last_stamp = None;
    }

    fn name(&self) -> &str {
        "none"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::Pose;

    #[test]
    fn passthrough_passes_rejects_and_predicts_nothing() {
        let mut f = Passthrough::default();
        assert!(f.predict(Timestamp(0)).is_none());
        let m = PoseEstimate::from_pose(Timestamp(80), Pose::identity());
        assert_eq!(f.update(&m).unwrap(), m);
        assert!(f.predict(Timestamp(160)).is_none(), "no motion model, no prediction");
        let older = PoseEstimate::from_pose(Timestamp(40), Pose::identity());
        assert!(matches!(f.update(&older), Err(FilterError::OutOfOrder { .. })));
        let mut nan = m.clone();
        nan.c_from_o.translation.y = f64::NAN;
        assert!(matches!(f.update(&nan), Err(FilterError::NonFinite)));
        f.reset();
        assert!(f.update(&older).is_ok(), "reset forgets the last stamp");
    }
}
