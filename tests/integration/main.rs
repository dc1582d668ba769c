//! Cross-crate integration tests: one binary (nalgebra's `tests/lib.rs` style).

mod closed_loop;
mod controllers;
mod estimators;
mod plant;
mod support;
