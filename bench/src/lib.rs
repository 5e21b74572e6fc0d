//! Library part of the `omm` front door: the in-process simulation and the
//! reports shared by `omm sim`, `omm run` and `omm bench`.

pub mod plot;
pub mod report;
pub mod simrun;
pub mod sweep;
