//! The seed paper's experiment 1 as a closed loop: the camera starts with the LED tetrahedron at
//! 0.5 m and servos to see it at 1.2 m with roll, pitch, yaw = (15, −15, −30)°; POSIT, K = 0.5,
//! T = 80 ms, 0.3 px of pixel noise.
//!
//! Run: `cargo run -p pbvs_examples --example closed_loop`. Expected output (exact, seeded):
//! ```text
//! x(0) = (0.172, 0.049, 0.734) m   y(0) = (-0.174, 0.302, 0.455)
//! k =   0  |x| = 755.2 mm  θ = 34.94°
//! k =  50  |x| =  98.5 mm  θ =  4.25°
//! k = 100  |x| =  13.1 mm  θ =  0.53°
//! k = 150  |x| =   2.7 mm  θ =  0.11°
//! k = 200  |x| =   3.2 mm  θ =  0.17°
//! final: |x| = 1.8 mm, θ = 0.074°, straight-line deviation 3.5 mm
//! ```

use anyhow::Context as _;
use pbvs_control::{EpisodeSummary, NonlinearPbvs, ServoLoop, StopRule};
use pbvs_core::{LedTarget, PinholeIntrinsics, Situation};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::SimulatedEyeInHand;
use rand_chacha::{ChaCha8Rng, rand_core::SeedableRng};

fn main() -> anyhow::Result<()> {
    let intrinsics = PinholeIntrinsics::default(); // f = 800 px, 768 × 576
    let target = LedTarget::tetrahedron(0.10); // four LEDs, 0.1 m edge

    // ᶜTₒ at the start and its desired value ᶜ*Tₒ (the paper's M_pt(0) and M_o).
    let c_from_o = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose();
    let cd_from_o = Situation::new(0.0, 0.0, 1.2, 15.0, -15.0, -30.0).to_pose();

    let plant = SimulatedEyeInHand::new(intrinsics, target.clone(), c_from_o, ChaCha8Rng::seed_from_u64(1))
        .noise_std_px(0.3);
    let estimator = Posit::new(intrinsics, target);
    let controller = NonlinearPbvs::new(cd_from_o).gain(0.5); // U = −B⁻¹(X)·K·X

    let mut servo = ServoLoop::new(plant, estimator, Passthrough::default(), controller).dt_secs(0.08);
    let episode = servo.run(StopRule::iterations(250));

    let s = EpisodeSummary::of(&episode);
    let (x, y) = (s.x0_measured.unwrap_or_default(), s.y0_measured.unwrap_or_default());
    println!("x(0) = ({:.3}, {:.3}, {:.3}) m   y(0) = ({:.3}, {:.3}, {:.3})", x.x, x.y, x.z, y.x, y.y, y.z);
    for step in episode.steps.iter().step_by(50) {
        let state = step.true_state.context("a simulated plant has ground truth")?;
        let theta = state.y.norm().atan2(state.cos_theta()).to_degrees();
        println!("k = {:3}  |x| = {:5.1} mm  θ = {theta:5.2}°", step.k, state.x.norm() * 1e3);
    }
    let (t, r, d) = (s.final_translation_error_m, s.final_rotation_error_rad, s.max_path_deviation_m);
    let (t, r, d) = (t.context("truth")?, r.context("truth")?, d.context("truth")?);
    println!(
        "final: |x| = {:.1} mm, θ = {:.3}°, straight-line deviation {:.1} mm",
        t * 1e3,
        r.to_degrees(),
        d * 1e3
    );
    Ok(())
}
