//! The parts of `omm bench` (see `cmd_bench.rs`): histograms and the tools'
//! output formats, the machine description, the in-process step timing,
//! child processes, plots and the Markdown report.

pub mod compute;
pub mod hist;
pub mod machine;
pub mod plots;
pub mod procs;
pub mod report;
pub mod simspeed;
