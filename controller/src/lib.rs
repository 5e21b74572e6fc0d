//! `omm-controller`: the adaptive hybrid controller (AHC) of Section III and
//! the computed-torque baseline (CTC), as plain testable code, plus the
//! real-time process around it (`omm-controller`).
//!
//! * [`riccati`]: the stabilising solution of eq. (31), at configure time.
//! * [`rbf`]: the RBF network (eqs. 17–25) and the corrected learning law.
//! * [`law`]: platform law (10), CTC (14) with the coupling torque, AHC (16).

pub mod law;
pub mod rbf;
pub mod riccati;

pub use law::{ArmLaw, ConfigError, Diagnostics, LawConfig};
