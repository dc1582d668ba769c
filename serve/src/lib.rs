//! # pbvs_serve — the servo loop in wall-clock time, against a camera and a robot in other
//! processes
//!
//! * [`wire`]: the datagram format (a 20-byte header and a ROS 2 CDR payload);
//! * [`transport`]: the [`transport::Transport`] trait and UDP;
//! * [`node`]: [`node::ServePlant`], the camera and robot as a [`pbvs_core::Plant`] for the
//!   ordinary servo loop, with the safety supervisor and the absolute-deadline schedule;
//! * [`sim`]: the simulated camera and robot as a process of their own (`pbvs sim serve`);
//! * [`clock`]: clocks, the schedule and its timing statistics.

pub mod clock;
pub mod node;
pub mod sim;
pub mod transport;
pub mod wire;

pub use clock::{Clock, Quantiles, Schedule, TimingStats};
pub use node::{NodeCounts, ServeConfig, ServePlant};
pub use sim::{NetworkModel, SimConfig, SimError, SimReport};
pub use transport::{Received, Transport, TransportError, UdpTransport};
pub use wire::{Datagram, MAX_LEDS, Message, WireError};
