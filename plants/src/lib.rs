//! # pbvs_plants — a simulated eye-in-hand camera on a velocity-controlled Cartesian robot
//!
//! [`SimulatedEyeInHand`] is the paper's set-up: a camera on the end effector of a 6-DOF Cartesian
//! robot that executes a camera-frame velocity screw, looking at the LED target.
//!
//! ```text
//! robot:   w_from_c ← w_from_c · exp(ξ T)        ξ = (V, Ω), camera frame, held for T (zero-order hold)
//!          (or, TwistHold::BaseFrame: V held in the base frame, w_t_c += w_R_c V T)
//! sensor:  uvᵢ = π(c_from_o · Pᵢ) + nᵢ,           nᵢ ~ N(0, σ² I₂)   (σ = 0: ideal)
//!          LED i is reported only if Zᵢ > 0 and uvᵢ lies on the sensor
//! ```
//!
//! Frames: `w` world = the camera frame at the start, `c` camera, `o` object. The RNG is passed in,
//! so a run is reproducible from its seed.
//!
//! Feature `serde`: `Serialize`/`Deserialize` for [`TwistHold`] (scenario files).
//!
//! ```
//! use pbvs_core::{Plant, Situation, Twist, nalgebra::Vector3};
//! use pbvs_plants::SimulatedEyeInHand;
//! use rand::SeedableRng;
//!
//! let c_from_o = Situation::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0).to_pose();
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let mut plant = SimulatedEyeInHand::new(Default::default(), Default::default(), c_from_o, rng)
//!     .noise_std_px(0.5);
//! plant.step(&Twist::new(Vector3::new(0.0, 0.0, -0.1), Vector3::zeros()), 0.08)?; // back off 8 mm
//! assert!((plant.truth().c_from_o().translation.z - 0.508).abs() < 1e-12);
//! assert_eq!(plant.observe()?.points.len(), 4);
//! # Ok::<(), pbvs_core::PlantError>(())
//! ```

mod eye_in_hand;
mod realism;

pub use eye_in_hand::{SimulatedEyeInHand, TwistHold};
pub use realism::{
    Calibrated, MAX_SENSOR_TIME_S, ModelError, RobotField, RobotModel, SensorField, SensorModel,
};
