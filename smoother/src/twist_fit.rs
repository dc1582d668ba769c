//! Whether the commanded twists are the camera motion the images show.
//!
//! A twist logged in another frame than pbvs expects (the robot's base, a tool frame), or with
//! the opposite sign, does not break the smoother — its velocity states absorb the difference —
//! but it breaks every causal filter that predicts with it. So the twists are checked against
//! the images directly, before any smoothing: between two frames with a per-frame LM PnP pose
//! the camera moved by `M_k = T_{k+1}·T_k⁻¹`, and a camera twist `U_k` held for `Δ_k` predicts
//! `M_k = exp(−Δ_k·U_k)`. The residual of the motion predicted by `s·U_k`,
//!
//! ```text
//! r_k(s) = log(exp(s·Δ_k·U_k)·M_k)            C_k = σ²·(Σ_{k+1} + Ad(M_k)·Σ_k·Ad(M_k)ᵀ)
//! χ²(s)  = Σ_k r_k(s)ᵀ C_k⁻¹ r_k(s)           (Σ_k: LM's covariance at unit σ)
//! ```
//!
//! is compared for the twists as given (`s = 1`), none (`s = 0`) and negated (`s = −1`), and
//! the gain `s*` that fits best (to first order, `r_k(s) ≈ log M_k + s·Δ_k·U_k`) is reported with
//! its standard error. Twists in the expected convention give `s* ≈ 1`; a flipped sign `s* ≈ −1`;
//! a twist in a rotated frame leaves most of the motion unexplained (and `s*` well below 1).

use pbvs_core::{
    Pose, Twist, adjoint,
    nalgebra::{Matrix6, Vector6},
    twist_from_vector,
};

/// A pair whose χ² exceeds this under every hypothesis (6 degrees of freedom: a p-value far
/// below 1e-200) has a mistaken per-frame pose (a mirror solution, a bad point) and is left out
/// ([`TwistFit::left_out`]): it would weigh on every hypothesis and decide nothing.
pub const MAX_PAIR_CHI2: f64 = 1e4;

/// The gain is checked only when its standard error is below this: a smaller commanded motion
/// is lost in the per-frame poses' noise ([`TwistVerdict::NotExcited`]).
pub const MAX_GAIN_STD: f64 = 0.1;

/// A fitted gain this far from 1 (and more than 3 standard errors) means the twists are not
/// the camera's motion; this close to −1, that their sign is flipped. Measured on the shipped
/// servo logs at 0.5 px: 0.98–1.02 ± 0.02–0.03 for the logged twists, −0.98 to −1.02 negated,
/// −0.04 to 0.02 for the same twists expressed in a base frame (rotated 180° about x), 2.0 for
/// twists at half speed. A frame rotated by θ gives roughly cos θ on motion across the axis, so
/// it is caught beyond about 40°; smaller hand-eye errors are a calibration matter.
pub const MAX_GAIN_ERROR: f64 = 0.25;

/// How well the commanded twists explain the motion between the per-frame poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwistFit {
    /// Consecutive frame pairs compared (both with a per-frame pose and a usable covariance).
    pub intervals: usize,
    /// Pairs left out: worse than [`MAX_PAIR_CHI2`] under every hypothesis.
    pub left_out: usize,
    /// `χ²(1)` per interval: the twists as given.
    pub chi2_as_given: f64,
    /// `χ²(0)` per interval: no twist (the camera did not move).
    pub chi2_without: f64,
    /// `χ²(−1)` per interval: the twists negated.
    pub chi2_negated: f64,
    /// The best-fitting gain `s*` on the twists.
    pub gain: f64,
    /// Its standard error.
    pub gain_std: f64,
}

/// What [`TwistFit`] concludes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TwistVerdict {
    /// The twists are the camera's motion.
    Fits,
    /// The images move as the negated twists say: the sign convention is flipped.
    Negated,
    /// The twists explain too little of the images' motion, or at the wrong scale: another frame
    /// (a base or tool frame), other units, or a robot that did not execute them.
    DoesNotFit,
    /// Too little commanded motion (or too few pose pairs) to tell.
    NotExcited,
}

impl TwistVerdict {
    /// A stable `snake_case` name.
    #[must_use]
    pub fn kind(self) -> &'static str {
        match self {
            Self::Fits => "fits",
            Self::Negated => "negated",
            Self::DoesNotFit => "does_not_fit",
            Self::NotExcited => "not_excited",
        }
    }
}

impl TwistFit {
    /// The verdict: [`TwistVerdict::DoesNotFit`] when the twists as logged give an infinite χ²
    /// (their motion overflows) over 3 intervals or more; [`TwistVerdict::NotExcited`] with fewer
    /// than 3 intervals or a gain's
    /// standard error above [`MAX_GAIN_STD`]; else [`TwistVerdict::Negated`] when the gain is
    /// within [`MAX_GAIN_ERROR`] of −1, [`TwistVerdict::DoesNotFit`] when it is farther than that
    /// (and 3 standard errors) from 1, and [`TwistVerdict::Fits`] otherwise.
    #[must_use]
    pub fn verdict(&self) -> TwistVerdict {
        let off = (self.gain - 1.0).abs();
        if self.intervals >= 3 && self.chi2_as_given.is_infinite() && self.chi2_without.is_finite() {
            // Twists whose motion overflows (absurd magnitudes): they do not fit.
            TwistVerdict::DoesNotFit
        } else if self.intervals < 3 || self.gain_std.is_nan() || self.gain_std > MAX_GAIN_STD {
            TwistVerdict::NotExcited
        } else if (self.gain + 1.0).abs() <= MAX_GAIN_ERROR {
            TwistVerdict::Negated
        } else if off > MAX_GAIN_ERROR && off > 3.0 * self.gain_std {
            TwistVerdict::DoesNotFit
        } else {
            TwistVerdict::Fits
        }
    }

    /// One line for a user: what was found and what it means.
    #[must_use]
    pub fn describe(&self) -> String {
        let numbers = format!(
            "the images' motion fits {:.2} ± {:.2} times the commanded twist; χ² per interval {:.3} as \
             logged, {:.3} without, {:.3} negated ({} intervals, {} left out)",
            self.gain,
            self.gain_std,
            self.chi2_as_given,
            self.chi2_without,
            self.chi2_negated,
            self.intervals,
            self.left_out
        );
        match self.verdict() {
            TwistVerdict::Fits => format!("the commanded twists fit the images: {numbers}"),
            TwistVerdict::NotExcited => {
                format!("too little commanded motion to check the twists against the images: {numbers}")
            }
            TwistVerdict::Negated => format!(
                "the commanded twists fit the images better negated: is their sign flipped? pbvs expects \
                 the camera's own twist in the camera frame ({numbers})"
            ),
            TwistVerdict::DoesNotFit => format!(
                "the commanded twists do not fit the images: are they in another frame (the robot's base, a \
                 tool frame) or other units? pbvs expects the camera's own twist in the camera frame, m/s \
                 and rad/s ({numbers})"
            ),
        }
    }
}

/// One frame's input: its per-frame pose and covariance at unit pixel σ (when it has them), its
/// time (s), and the camera twist held from it to the next frame.
pub(crate) struct FramePose<'a> {
    pub pose: Option<&'a (Pose, Matrix6<f64>)>,
    pub secs: f64,
    pub u: &'a Vector6<f64>,
}

/// The fit over consecutive frames, pixel noise `sigma_px`; `None` with no usable pair.
pub(crate) fn fit(frames: &[FramePose<'_>], sigma_px: f64) -> Option<TwistFit> {
    let s2 = sigma_px * sigma_px;
    let (mut chi2, mut n, mut left_out) = ([0.0; 3], 0usize, 0usize);
    let (mut pwp, mut pwm) = (0.0, 0.0);
    // The gain's noise is −Σ a_kᵀ ε_k / Σ a_kᵀ p_k with a_k = C_k⁻¹ p_k and ε_k = δ_{k+1} − Ad(M_k) δ_k:
    // pairs sharing a frame are correlated, so its variance is gathered per frame,
    // Σ_j b_jᵀ σ²Σ_j b_j with b_j the sum of the a's that frame's δ_j enters.
    let mut b = vec![Vector6::<f64>::zeros(); frames.len()];
    for (k, w) in frames.windows(2).enumerate() {
        let (Some((t0, s0)), Some((t1, s1))) = (w[0].pose, w[1].pose) else { continue };
        let dt = w[1].secs - w[0].secs;
        let motion = t1 * t0.inverse();
        let ad = adjoint(&motion);
        let Some(info) = ((s1 + ad * s0 * ad.transpose()) * s2).try_inverse() else { continue };
        let p = w[0].u * dt;
        let residual = |s: f64| Twist::log(&(twist_from_vector(&(p * s)).exp(1.0) * motion)).to_vector();
        let r: [Vector6<f64>; 3] = [residual(1.0), residual(0.0), residual(-1.0)];
        // A twist whose motion overflows explains nothing: its hypotheses are infinitely unlikely
        // (not a pair to drop, which left logs of absurd twists unchecked). Only a pair whose
        // poses themselves give no finite χ² is skipped.
        let each = r
            .map(|r| (r.transpose() * info * r)[(0, 0)])
            .map(|c| if c.is_finite() { c } else { f64::INFINITY });
        if !each[1].is_finite() {
            continue;
        }
        if each.iter().all(|&c| c > MAX_PAIR_CHI2) {
            left_out += 1;
            continue;
        }
        for (sum, c) in chi2.iter_mut().zip(each) {
            *sum += c;
        }
        n += 1;
        let a = info * p;
        if !(a.dot(&p).is_finite() && a.iter().all(|x| x.is_finite())) {
            // No gain to fit to a twist of that size: its χ² says enough.
            continue;
        }
        pwp += a.dot(&p);
        pwm += a.dot(&r[1]);
        b[k + 1] += a;
        b[k] -= ad.transpose() * a;
    }
    if n == 0 {
        return None;
    }
    let variance: f64 = frames
        .iter()
        .zip(&b)
        .filter_map(|(f, b)| f.pose.map(|(_, sigma)| (b.transpose() * sigma * b)[(0, 0)] * s2))
        .sum();
    let per = |c: f64| c / n as f64;
    Some(TwistFit {
        intervals: n,
        left_out,
        chi2_as_given: per(chi2[0]),
        chi2_without: per(chi2[1]),
        chi2_negated: per(chi2[2]),
        gain: if pwp > 0.0 { -pwm / pwp } else { 0.0 },
        gain_std: if pwp > 0.0 { variance.sqrt() / pwp } else { f64::INFINITY },
    })
}
