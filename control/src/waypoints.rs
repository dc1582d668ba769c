//! A sequence of goals: one controller per goal, each for a fixed number of commands, the last
//! one for the rest of the run. A motion through goals that rotate the camera about different
//! axes excites what a calibration from the log needs (`pbvs calibrate`).

use pbvs_core::{ControlError, ControlOutput, Controller, Pose, PoseEstimate};

/// Goals in turn: `legs[i]` commands the loop for `commands_per_leg` periods, the last leg for
/// every period after.
#[derive(Debug)]
pub struct Waypoints<C> {
    legs: Vec<C>,
    commands_per_leg: usize,
    commands: usize,
}

impl<C: Controller> Waypoints<C> {
    /// The legs (at least one; an empty list gets none and panics on use) and their length.
    ///
    /// # Panics
    /// With no legs.
    #[must_use]
    pub fn new(legs: Vec<C>, commands_per_leg: usize) -> Self {
        assert!(!legs.is_empty(), "a waypoint sequence needs a goal");
        Self { legs, commands_per_leg: commands_per_leg.max(1), commands: 0 }
    }

    fn leg(&self) -> usize {
        (self.commands / self.commands_per_leg).min(self.legs.len() - 1)
    }
}

impl<C: Controller> Controller for Waypoints<C> {
    fn command(&mut self, estimate: &PoseEstimate, dt_secs: f64) -> Result<ControlOutput, ControlError> {
        let leg = self.leg();
        self.commands += 1;
        self.legs[leg].command(estimate, dt_secs)
    }

    fn cd_from_o(&self) -> &Pose {
        self.legs[self.leg()].cd_from_o()
    }

    fn reset(&mut self) {
        self.commands = 0;
        for c in &mut self.legs {
            c.reset();
        }
    }

    fn name(&self) -> &str {
        self.legs[0].name()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NonlinearPbvs;
    use pbvs_core::Situation;

    #[test]
    fn goals_take_turns_then_the_last_holds() {
        let goals =
            [Situation::new(0.0, 0.0, 1.0, 10.0, 0.0, 0.0), Situation::new(0.0, 0.0, 0.8, 0.0, 10.0, 0.0)];
        let mut w = Waypoints::new(goals.iter().map(|g| NonlinearPbvs::new(g.to_pose())).collect(), 3);
        let estimate = PoseEstimate::from_pose(
            pbvs_core::Timestamp(0),
            Situation::new(0.0, 0.0, 0.9, 0.0, 0.0, 0.0).to_pose(),
        );
        for k in 0..8 {
            let expected = if k < 3 { goals[0] } else { goals[1] };
            assert_eq!(*w.cd_from_o(), expected.to_pose(), "command {k}");
            let u = w.command(&estimate, 0.08).unwrap();
            let direct = NonlinearPbvs::new(expected.to_pose()).command(&estimate, 0.08).unwrap();
            assert_eq!(u.twist, direct.twist);
        }
        w.reset();
        assert_eq!(*w.cd_from_o(), goals[0].to_pose());
    }
}
