//! Cross-crate integration tests: one binary (nalgebra's `tests/lib.rs` style).

mod calibrate;
mod closed_loop;
mod conformance;
mod consistency;
mod controllers;
mod coplanar;
mod correspondence;
mod dependency_direction;
mod estimators;
mod forward_motion;
mod hostile_files;
mod image_sensor;
mod latency;
mod loop_errors;
mod plant;
mod realism;
mod reference;
mod robustness;
mod serve;
mod smoother;
mod support;
mod untidy;
