//! The parts a scenario can choose, as enums with one stable spelling each.
//!
//! The spelling (`posit`, `cv-kalman`, `theta-u`, …) is the same in TOML files, on the command
//! line, in tables, CSV and JSON; [`Kind::name`] gives it and [`Kind::from_name`] reads it back,
//! so nothing compares parts as free text.

use serde::{Deserialize, Serialize};

/// An enum of named choices.
pub trait Kind: Copy + Eq + Sized + 'static {
    /// Every value, in the order tables list them.
    const ALL: &'static [Self];
    /// The stable spelling.
    fn name(self) -> &'static str;
    /// A short description for `--help`.
    fn help(self) -> &'static str;
    /// The value spelled `name`, if any.
    #[must_use]
    fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| k.name() == name)
    }
}

macro_rules! kind {
    ($(#[$doc:meta])* $ty:ident { $($(#[$vdoc:meta])* $variant:ident = $name:literal : $help:literal),+ $(,)? } default $default:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize, Serialize)]
        pub enum $ty {
            $(
                $(#[$vdoc])*
                #[serde(rename = $name)]
                $variant,
            )+
        }

        impl Default for $ty {
            fn default() -> Self {
                Self::$default
            }
        }

        impl Kind for $ty {
            const ALL: &'static [Self] = &[$(Self::$variant),+];
            fn name(self) -> &'static str {
                match self { $(Self::$variant => $name),+ }
            }
            fn help(self) -> &'static str {
                match self { $(Self::$variant => $help),+ }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = UnknownKind;
            fn from_str(s: &str) -> Result<Self, UnknownKind> {
                Self::from_name(s).ok_or_else(|| UnknownKind {
                    what: stringify!($ty),
                    got: s.to_owned(),
                    expected: Self::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
                })
            }
        }
    };
}

/// A name that is not one of a kind's values.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{got}` is not a {what}; expected one of {expected}")]
pub struct UnknownKind {
    /// The enum.
    pub what: &'static str,
    /// What was given.
    pub got: String,
    /// The accepted names.
    pub expected: String,
}

kind!(
    /// Which pose estimator a scenario uses.
    EstimatorKind {
        /// DeMenthon & Davis' POSIT.
        Posit = "posit": "DeMenthon & Davis' POSIT, iterated to its fixed point",
        /// Levenberg–Marquardt PnP (POSIT start).
        Lm = "lm": "Levenberg-Marquardt PnP on SE(3), POSIT start",
        /// The 12-state feature EKF.
        Ekf = "ekf": "the 12-state EKF over the LEDs' pixels",
        /// The same filter with its update iterated by Gauss–Newton on the manifold.
        Iekf = "iekf": "the iterated EKF: the same filter, its update iterated to the posterior mode",
        /// The same state and model with σ-points on SE(3) × R⁶ for the prediction and update.
        Ukf = "ukf": "the unscented filter: the same state and model, sigma points on SE(3) x R^6",
        /// The plant's ground truth (ideal 3D sensor).
        Truth = "truth": "the simulator's ground truth (an ideal 3D sensor)",
    } default Posit
);

kind!(
    /// Which pose filter a scenario uses.
    FilterKind {
        /// No filter (passthrough).
        None = "none": "no filter",
        /// Constant-velocity Kalman filter on SE(3).
        CvKalman = "cv-kalman": "constant-velocity Kalman filter on SE(3)",
    } default None
);

kind!(
    /// Which controller a scenario uses.
    ControllerKind {
        /// The seed paper's `U = −B⁻¹KX`.
        Nonlinear = "nonlinear": "the paper's non-linear law U = -B^-1(X) K X",
        /// Classic PBVS, `ω = −λθu`.
        ThetaU = "theta-u": "classic PBVS (Chaumette & Hutchinson), omega = -lambda theta u",
        /// Wilson-style Cartesian PD.
        Pd = "pd": "Wilson-style Cartesian PD",
    } default Nonlinear
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_match_serde() {
        for &k in EstimatorKind::ALL {
            assert_eq!(k.name().parse::<EstimatorKind>(), Ok(k));
            assert_eq!(toml::Value::try_from(k).unwrap().as_str(), Some(k.name()));
        }
        for &k in FilterKind::ALL {
            assert_eq!(FilterKind::from_name(k.name()), Some(k));
        }
        for &k in ControllerKind::ALL {
            assert_eq!(k.to_string(), k.name());
        }
        let e = "median".parse::<FilterKind>().unwrap_err();
        assert_eq!(e.to_string(), "`median` is not a FilterKind; expected one of none, cv-kalman");
    }
}
