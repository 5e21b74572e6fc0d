//! The parts of `omm bench` (see `cmd_bench.rs`): histograms and the tools'
//! output formats, the machine description, the in-process step timing,
//! and the Markdown report (child processes: `omm_bench::procs`; plots:
//! `omm_bench::plot`).

pub mod compute;
pub mod cycle;
pub mod hist;
pub mod machine;
pub mod recordcost;
pub mod report;
pub mod simspeed;
