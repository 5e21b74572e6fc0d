//! `omm-controller`: the adaptive hybrid controller (AHC) of Section III and
//! the computed-torque baseline (CTC), as plain testable code, plus the
//! real-time process around it (`omm-controller`).
//!
//! * [`riccati`]: the stabilising solution of eq. (31), at configure time.
//! * [`rbf`]: the RBF network (eqs. 17–25) and the corrected learning law.
//! * [`law`]: platform law (10), CTC (14) with the coupling torque, AHC (16).
//! * [`tde`]: the time-delay estimation baseline (`--controller tde`).
//! * [`config`]: the process configuration (`config/controller.toml`).
//! * [`safety`]: the Run/Hold state machine of `docs/safety.md`.
//! * [`runtime`]: the real-time loop (realtime and lockstep), with the clock
//!   and IPC behind traits.
//! * [`telemetry`]: the status snapshot slot and the thread that publishes it.
//! * [`trajectory`]: the follower of received `omm::Trajectory.v1` messages.
//! * [`recorder`]: the flight recorder (ring files → `record.mcap`).
//! * [`replay`]: re-running the law over a record, command by command.
//! * [`alloc_count`]: the counting global allocator of the binary
//!   (re-exported from `omm_shared`, which the plant shares).

pub use omm_shared::alloc_count;
pub mod accel;
pub mod config;
pub mod law;
pub mod rbf;
pub mod recorder;
pub mod replay;
pub mod riccati;
pub mod runtime;
pub mod safety;
pub mod tde;
pub mod telemetry;
pub mod trajectory;
pub mod trajectory_rx;

pub use law::{ArmLaw, ConfigError, Diagnostics, LawConfig};
