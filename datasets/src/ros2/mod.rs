//! ROS 2 bags: `ros2msg` schemas, CDR payloads, and the message types pbvs reads and writes.
//!
//! rosbag2 records MCAP with the `ros2` profile: each channel's schema is the message's `.msg`
//! text with its dependencies appended (encoding `ros2msg`), each message is CDR (encoding
//! `cdr`). Nothing here needs a ROS installation.

pub mod cdr;
pub mod encode;
pub mod msgdef;
pub mod types;
pub mod value;

pub use cdr::{CdrError, CdrReader, CdrWriter};
pub use msgdef::{Definitions, MsgDefError};
pub use value::{Decoder, Interest, MAX_VALUES, Value, resolve_path};
