//! The verdict of a run: one rule, from the counters, that `omm run`, the
//! monitor and any other tool (a ROS 2 bridge) print the same way.
//!
//! [`verdict`] reads [`Counters`] (what the controller's summary and
//! `ControllerStatus`, and the plant's summary, report) and returns
//! `healthy` or `degraded` with one finding per counter that is off, each
//! attributed:
//!
//! | finding | counter | attributed to |
//! |---|---|---|
//! | allocations in a real-time loop | `loop_allocations > 0` | the software (a bug: report it) |
//! | the law's output was not finite | `law_faults > 0` | the controller (gains, model, scenario) |
//! | Run → Hold transitions | `faults > 0` | the machine: a state older than the state timeout means the plant's or the controller's thread was not scheduled in time |
//! | realtime periods missed | `overruns > 0` | the machine (scheduler) |
//! | a compute time over the period | `compute_max_ns > period_ns` | the machine: the law takes a few µs (`omm bench`); a cycle that long was preempted |
//! | paced answers after the deadline | `late_answers > 0` | the machine |
//! | lockstep waits that timed out | `lockstep_timeouts > 0` | the machine, or a peer that stopped |
//! | states skipped | `seq_gaps > 0` | the machine (realtime: the two clocks drift; paced/lockstep: a stall) |
//! | commands for no published state | `unmatched_commands > 0` | the set-up: another controller or a restarted plant |
//! | samples from an unexpected publisher | `foreign_samples > 0` (when reported) | the set-up: a second publisher on the robot's services |
//! | the peer's seq went back | `seq_resets > 0` (when reported) | the set-up: the plant restarted |
//!
//! The machine findings say "(the machine, not the controller: see
//! docs/deploy.md)": on a PREEMPT_RT kernel with isolated cores they go.
//! Start-up and shutdown Holds (re-arming, the final Hold) are not
//! findings: they are counted in `hold_cycles` on every healthy run.
//!
//! Not real-time safe (formats); call it on a summary or a status sample.

/// The counters the rule reads. `None`: not reported by this source (an
/// older status, a controller without a plant summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Controller loop allocations after warm-up (plus the plant's, when known).
    pub loop_allocations: u64,
    /// Cycles whose law output was not finite.
    pub law_faults: u64,
    /// Run → Hold transitions.
    pub faults: u64,
    /// Realtime periods missed by the controller (plus the plant's).
    pub overruns: u64,
    /// Largest compute time of a cycle [ns], 0 = unknown.
    pub compute_max_ns: u64,
    /// Loop period [ns], 0 = unknown.
    pub period_ns: u64,
    /// States skipped.
    pub seq_gaps: u64,
    /// Paced: answers after the plant's deadline.
    pub late_answers: Option<u64>,
    /// Lockstep: plant waits that timed out.
    pub lockstep_timeouts: Option<u64>,
    /// Commands naming a state never published.
    pub unmatched_commands: Option<u64>,
    /// Samples from a publisher other than the expected one.
    pub foreign_samples: Option<u64>,
    /// Times the peer's seq went down.
    pub seq_resets: Option<u64>,
}

/// Whom a finding points at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// The machine (scheduling, load): see docs/deploy.md.
    Machine,
    /// The controller's configuration or scenario.
    Controller,
    /// omm itself (a bug).
    Software,
    /// How the processes were set up (a second publisher, a restart).
    Setup,
}

/// One counter that is off.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finding {
    /// What, with the count (`2 Run → Hold faults (...)`).
    pub what: String,
    /// Whom it points at.
    pub cause: Cause,
}

/// The verdict: healthy, or degraded with its findings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// The counters that are off; empty = healthy.
    pub findings: Vec<Finding>,
}

impl Verdict {
    /// True when nothing is off.
    pub fn healthy(&self) -> bool {
        self.findings.is_empty()
    }
}

impl std::fmt::Display for Verdict {
    /// `healthy`, or `degraded: A, B (the machine, not the controller: see
    /// docs/deploy.md); C (the controller: …)` grouped by cause.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.healthy() {
            return f.write_str("healthy");
        }
        f.write_str("degraded: ")?;
        let mut first = true;
        for (cause, note) in [
            (Cause::Software, "omm itself: a bug, please report it"),
            (
                Cause::Controller,
                "the controller: check its gains, model and scenario",
            ),
            (
                Cause::Setup,
                "the set-up: another publisher or a restarted peer",
            ),
            (
                Cause::Machine,
                "the machine, not the controller: see docs/deploy.md",
            ),
        ] {
            let items: Vec<&str> = self
                .findings
                .iter()
                .filter(|x| x.cause == cause)
                .map(|x| x.what.as_str())
                .collect();
            if items.is_empty() {
                continue;
            }
            if !first {
                f.write_str("; ")?;
            }
            first = false;
            write!(f, "{} ({note})", items.join(", "))?;
        }
        Ok(())
    }
}

fn plural(n: u64, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The rule of this module's table, applied to `c`.
pub fn verdict(c: &Counters) -> Verdict {
    let mut v = Vec::new();
    let mut add = |n: u64, what: String, cause: Cause| {
        if n > 0 {
            v.push(Finding { what, cause });
        }
    };
    add(
        c.loop_allocations,
        plural(
            c.loop_allocations,
            "allocation in a real-time loop",
            "allocations in a real-time loop",
        ),
        Cause::Software,
    );
    add(
        c.law_faults,
        plural(
            c.law_faults,
            "cycle with a non-finite law output",
            "cycles with a non-finite law output",
        ),
        Cause::Controller,
    );
    add(
        c.unmatched_commands.unwrap_or(0),
        plural(
            c.unmatched_commands.unwrap_or(0),
            "command for no published state",
            "commands for no published state",
        ),
        Cause::Setup,
    );
    add(
        c.foreign_samples.unwrap_or(0),
        plural(
            c.foreign_samples.unwrap_or(0),
            "sample from a foreign publisher",
            "samples from a foreign publisher",
        ),
        Cause::Setup,
    );
    add(
        c.seq_resets.unwrap_or(0),
        plural(
            c.seq_resets.unwrap_or(0),
            "restart of the peer",
            "restarts of the peer",
        ),
        Cause::Setup,
    );
    add(
        c.faults,
        plural(
            c.faults,
            "scheduler stall longer than the state timeout (Run → Hold)",
            "scheduler stalls longer than the state timeout (Run → Hold)",
        ),
        Cause::Machine,
    );
    add(
        c.overruns,
        plural(c.overruns, "missed period", "missed periods"),
        Cause::Machine,
    );
    let slow = c.period_ns > 0 && c.compute_max_ns > c.period_ns;
    add(
        u64::from(slow),
        format!(
            "a cycle computed for {:.0} µs, over the {:.0} µs period (preempted)",
            c.compute_max_ns as f64 / 1e3,
            c.period_ns as f64 / 1e3
        ),
        Cause::Machine,
    );
    add(
        c.late_answers.unwrap_or(0),
        plural(
            c.late_answers.unwrap_or(0),
            "answer after the plant's deadline",
            "answers after the plant's deadline",
        ),
        Cause::Machine,
    );
    add(
        c.lockstep_timeouts.unwrap_or(0),
        plural(
            c.lockstep_timeouts.unwrap_or(0),
            "lockstep wait that timed out",
            "lockstep waits that timed out",
        ),
        Cause::Machine,
    );
    add(
        c.seq_gaps,
        plural(c.seq_gaps, "state skipped", "states skipped"),
        Cause::Machine,
    );
    Verdict { findings: v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_counters_are_healthy() {
        let v = verdict(&Counters {
            period_ns: 1_000_000,
            compute_max_ns: 40_000,
            ..Counters::default()
        });
        assert!(v.healthy());
        assert_eq!(v.to_string(), "healthy");
    }

    #[test]
    fn findings_are_grouped_by_cause() {
        let v = verdict(&Counters {
            faults: 2,
            late_answers: Some(178),
            compute_max_ns: 2_219_000,
            period_ns: 1_000_000,
            ..Counters::default()
        });
        assert_eq!(
            v.to_string(),
            "degraded: 2 scheduler stalls longer than the state timeout (Run → Hold), \
             a cycle computed for 2219 µs, over the 1000 µs period (preempted), \
             178 answers after the plant's deadline \
             (the machine, not the controller: see docs/deploy.md)"
        );
        let v = verdict(&Counters {
            loop_allocations: 1,
            seq_resets: Some(1),
            ..Counters::default()
        });
        let s = v.to_string();
        assert!(
            s.starts_with("degraded: 1 allocation in a real-time loop (omm itself")
                && s.contains("1 restart of the peer (the set-up"),
            "{s}"
        );
    }
}
