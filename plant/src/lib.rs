//! `omm-plant`: the simulated robot ([`sim`]) and the bridge runtime that
//! puts a device — the simulator, or real hardware through a new
//! [`bridge::Backend`] — behind the ABI v1 services (`omm-plant`).

pub mod bridge;
pub mod sim;

pub use bridge::{Backend, Bridge, BridgeConfig, Mode, SimBackend};
pub use sim::{Actuation, SimPlant};
