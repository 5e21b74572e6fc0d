//! `omm-shared`: what the controller and the plant have in common, and the only
//! place they meet (`docs/abi.md`): robot parameters, the unified model
//! of Section II (kinematics and dynamics), the scenario parts of Section IV
//! (trajectory, friction, disturbance) and the ABI v1 sample types.

pub mod abi;
pub mod alloc_count;
pub mod dynamics;
pub mod health;
pub mod ipc;
pub mod kinematics;
pub mod latency;
pub mod linalg;
pub mod memory;
pub mod outdir;
pub mod params;
pub mod record;
pub mod rt;
pub mod scenario;
pub mod stages;
pub mod strict;
pub mod timing;
pub mod trajlog;
pub mod trust;

pub use dynamics::{Model, ModelData};
pub use params::RobotParams;
