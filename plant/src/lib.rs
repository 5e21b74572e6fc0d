//! `omm-plant`: the simulated robot ([`sim`]) and the bridge runtime that
//! puts a device — the simulator, or real hardware through a new
//! [`bridge::Backend`] — behind the ABI v1 services (`omm-plant`).

pub mod bridge;
pub mod cli;
pub mod recorder;
pub mod sim;

pub use bridge::{Backend, Bridge, BridgeConfig, SimBackend, TimingMode};

/// Text `omm-plant` prints on its start-up line once its services are open
/// (`plant/src/main.rs`); launchers (`omm run`, `omm bench`) wait for it
/// before they start the controller.
pub const PLANT_READY_MARK: &str = "real-time set-up";
pub use sim::{Actuation, SimPlant};
