//! pbvs from another program: LED centroids from your own tracker, a calibration without an
//! image size, POSIT then LM with its covariance, a refused frame by its error kind, and the
//! paper's command for the estimated pose.
//!
//! Run: `cargo run -p pbvs_examples --example from_your_tracker`. Expected output (exact):
//! ```text
//! POSIT: t = (0.0200, -0.0100, 0.9000) m after 8 passes, 0.000 px
//! LM:    t = (0.0200, -0.0100, 0.9025) m, σ_z = 2.98 mm, rms 0.156 px
//! a frame with 3 LEDs: too_few_points (need at least 4 LED points, got 3)
//! command: V = (0.079, -0.027, -0.144) m/s, |Ω| = 47.39 °/s
//! ```

use pbvs_control::NonlinearPbvs;
use pbvs_core::{Controller, LedTarget, Observation, PinholeIntrinsics, PoseEstimator, Situation, Timestamp};
use pbvs_estimators::{LmPnp, Posit};

fn main() -> anyhow::Result<()> {
    // A calibration gives fx, fy, cx, cy; no estimator needs the image size.
    let intrinsics = PinholeIntrinsics::new(800.0, 800.0, 384.0, 288.0);
    let target = LedTarget::tetrahedron(0.10);

    // Centroids as your tracker writes them: LED id, then (u, v) in pixels.
    let tracked: [(u32, [f64; 2]); 4] = [
        (0, [383.247150, 240.754133]),
        (1, [456.139735, 284.630557]),
        (2, [377.517095, 327.556898]),
        (3, [390.233350, 263.312552]),
    ];
    let frame = Observation::new(Timestamp(40_000_000), tracked);

    let posit = Posit::new(intrinsics, target.clone()).estimate(&frame)?;
    let t = posit.c_from_o.translation.vector;
    println!(
        "POSIT: t = ({:.4}, {:.4}, {:.4}) m after {} passes, {:.3} px",
        t.x, t.y, t.z, posit.iterations, posit.reprojection_rms_px
    );

    // A tracker with 0.3 px of noise, rounding to 0.1 px; LM refines with the known σ.
    let noisy = Observation::new(
        Timestamp(40_000_000),
        [(0, [383.2, 240.8]), (1, [456.1, 284.4]), (2, [377.4, 327.3]), (3, [390.3, 263.7])],
    );
    let mut lm = LmPnp::new(intrinsics, target.clone()).pixel_noise_std_px(Some(0.3));
    let refined = lm.estimate(&noisy)?;
    let t = refined.c_from_o.translation.vector;
    let sigma_z = refined.covariance.map_or(f64::NAN, |c| c[(2, 2)].sqrt());
    println!(
        "LM:    t = ({:.4}, {:.4}, {:.4}) m, σ_z = {:.2} mm, rms {:.3} px",
        t.x,
        t.y,
        t.z,
        sigma_z * 1e3,
        refined.reprojection_rms_px
    );

    // A frame that cannot give a pose: the error's kind is a stable name for logs and tables.
    let occluded = Observation::new(Timestamp(120_000_000), &tracked[..3]);
    if let Err(e) = Posit::new(intrinsics, target).estimate(&occluded) {
        println!("a frame with 3 LEDs: {} ({e})", e.kind());
    }

    // The paper's law for this estimate, towards seeing the target at 1.2 m, rpy (15, −15, −30)°.
    let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();
    let command = NonlinearPbvs::new(cd_from_o).gain(0.5).command(&refined, 0.08)?;
    let v = command.twist.linear;
    println!(
        "command: V = ({:.3}, {:.3}, {:.3}) m/s, |Ω| = {:.2} °/s",
        v.x,
        v.y,
        v.z,
        command.twist.angular.norm().to_degrees()
    );
    Ok(())
}
