//! Library part of the `omm` front door: the in-process simulation and the
//! reports shared by `omm sim`, `omm run` and `omm bench`, and the child
//! process type of `omm run`, `omm bench` and the integration tests.

pub mod holds;
pub mod ident;
pub mod perturb;
pub mod plot;
pub mod procs;
pub mod progress;
pub mod report;
pub mod simrun;
pub mod sweep;
pub mod tune;
