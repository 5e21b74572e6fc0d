//! The timing vocabulary every process and the C API share
//! (`docs/timing.md`): the three timing modes, their names, and the bounds
//! of the period and of the paced deadline with their one validator.
//! The clock itself ([`crate::rt::monotonic_ns`]) and the schedule of a
//! periodic loop ([`crate::rt::Pacer`]) live in [`crate::rt`].
//!
//! Not in the loop: the mode and bounds are checked once, at configuration.

use serde::{Deserialize, Serialize};
use std::fmt;

/// How a controller and a plant (or bridge) share a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimingMode {
    /// Free-running loops on absolute deadlines at the period: the plant
    /// publishes each tick, the controller takes the newest state each tick.
    #[default]
    Realtime,
    /// The plant's (or bridge's) cycle paces the run: it publishes state `k`
    /// each period and applies the answer until its deadline in the same
    /// period; the controller wakes on each state and answers it at once,
    /// with the realtime staleness rules.
    Paced,
    /// The plant publishes state `k`, waits for the command for `k`, steps;
    /// the controller answers each state (simulated time, no wall clock).
    Lockstep,
}

impl TimingMode {
    /// Every mode, in the order of the docs.
    pub const ALL: [Self; 3] = [Self::Realtime, Self::Paced, Self::Lockstep];

    /// `"realtime"`, `"paced"` or `"lockstep"`: the name on the command
    /// line, in configuration files, summaries and record metadata.
    pub fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Paced => "paced",
            Self::Lockstep => "lockstep",
        }
    }

    /// Parses a [`TimingMode::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

impl fmt::Display for TimingMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Shortest period [ns]: 100 µs (10 kHz). Shorter periods cannot be
/// served: the paced round trip alone (state published → its command
/// back) takes 39–100 µs at p50 on the project's VMs (`docs/timing.md`), and the
/// controller, which every run needs, always refused them. (The plant, the
/// C API and scenario files accepted 10 µs until the bounds were unified.)
pub const PERIOD_NS_MIN: u64 = 100_000;
/// Longest period [ns]: 100 ms (10 Hz).
pub const PERIOD_NS_MAX: u64 = 100_000_000;
/// [`PERIOD_NS_MIN`] in seconds (scenario files give `period_s`).
pub const PERIOD_S_MIN: f64 = PERIOD_NS_MIN as f64 / 1e9;
/// [`PERIOD_NS_MAX`] in seconds.
pub const PERIOD_S_MAX: f64 = PERIOD_NS_MAX as f64 / 1e9;
/// Shortest paced deadline after the start of a period [ns]; the deadline
/// must also lie inside the period.
pub const DEADLINE_NS_MIN: u64 = 1_000;

/// A period or deadline out of its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimingError {
    /// `period_ns` outside [`PERIOD_NS_MIN`]`..=`[`PERIOD_NS_MAX`].
    Period {
        /// The value given [ns].
        period_ns: u64,
    },
    /// `deadline_ns` outside [`DEADLINE_NS_MIN`]`..period_ns`.
    Deadline {
        /// The value given [ns].
        deadline_ns: u64,
        /// The period it must lie inside [ns].
        period_ns: u64,
    },
}

impl TimingError {
    /// The field at fault: `period_ns` or `deadline_ns`.
    pub fn field(&self) -> &'static str {
        match self {
            Self::Period { .. } => "period_ns",
            Self::Deadline { .. } => "deadline_ns",
        }
    }

    /// What is wrong with the value, without the field's name
    /// (`= 5 must be in 100000..=100000000`).
    pub fn detail(&self) -> String {
        match *self {
            Self::Period { period_ns } => {
                format!("= {period_ns} must be in {PERIOD_NS_MIN}..={PERIOD_NS_MAX}")
            }
            Self::Deadline {
                deadline_ns,
                period_ns,
            } => format!(
                "= {deadline_ns} must be in {DEADLINE_NS_MIN}..{period_ns} (inside the period)"
            ),
        }
    }
}

impl fmt::Display for TimingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}", self.field(), self.detail())
    }
}

impl std::error::Error for TimingError {}

/// Checks a period [ns] against [`PERIOD_NS_MIN`]`..=`[`PERIOD_NS_MAX`].
pub fn check_period_ns(period_ns: u64) -> Result<(), TimingError> {
    if (PERIOD_NS_MIN..=PERIOD_NS_MAX).contains(&period_ns) {
        Ok(())
    } else {
        Err(TimingError::Period { period_ns })
    }
}

/// Checks a paced deadline [ns] after the start of a period of `period_ns`:
/// [`DEADLINE_NS_MIN`]`..period_ns`.
pub fn check_deadline_ns(deadline_ns: u64, period_ns: u64) -> Result<(), TimingError> {
    if (DEADLINE_NS_MIN..period_ns).contains(&deadline_ns) {
        Ok(())
    } else {
        Err(TimingError::Deadline {
            deadline_ns,
            period_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_serde_uses_them() {
        for m in TimingMode::ALL {
            assert_eq!(TimingMode::parse(m.name()), Some(m));
            assert_eq!(
                serde_json::to_string(&m).unwrap(),
                format!("\"{}\"", m.name())
            );
        }
        assert_eq!(TimingMode::parse("Realtime"), None);
        assert_eq!(TimingMode::default(), TimingMode::Realtime);
    }

    #[test]
    fn bounds_are_inclusive_for_the_period_and_inside_it_for_the_deadline() {
        assert!(check_period_ns(PERIOD_NS_MIN).is_ok());
        assert!(check_period_ns(PERIOD_NS_MAX).is_ok());
        let e = check_period_ns(PERIOD_NS_MIN - 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "period_ns = 99999 must be in 100000..=100000000"
        );
        assert!(check_period_ns(PERIOD_NS_MAX + 1).is_err());
        assert!(check_deadline_ns(1_000, 1_000_000).is_ok());
        assert!(check_deadline_ns(999_999, 1_000_000).is_ok());
        let e = check_deadline_ns(1_000_000, 1_000_000).unwrap_err();
        assert_eq!(e.field(), "deadline_ns");
        assert_eq!(
            e.to_string(),
            "deadline_ns = 1000000 must be in 1000..1000000 (inside the period)"
        );
        assert!(check_deadline_ns(999, 1_000_000).is_err());
        assert_eq!(PERIOD_S_MIN, 1e-4);
        assert_eq!(PERIOD_S_MAX, 0.1);
    }
}
