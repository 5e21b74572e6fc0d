//! `omm-plant`: the simulated robot ([`sim`]) and the bridge runtime that
//! publishes its state over iceoryx2 (`omm-plant`).

pub mod sim;

pub use sim::{Actuation, SimPlant};
