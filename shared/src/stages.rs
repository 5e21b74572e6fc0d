//! Per-stage timing of a loop's cycle: where the cycle's work goes.
//!
//! A [`StageTimer`] splits each cycle into named stages, each with its own
//! [`LatencyHistogram`], plus one histogram of the cycle's whole work. The
//! loop calls [`StageTimer::begin`] with the instant the cycle's work
//! starts, [`StageTimer::lap`] with the instant each stage ends (the time
//! since the previous instant is that stage's), [`StageTimer::skip`] across
//! a wait that is not work (the plant's wait for its command), and
//! [`StageTimer::end`] at the end of the cycle.
//!
//! * One value per stage per cycle: a stage that ran several times in a
//!   cycle is added up, a stage that did not run records 0. So every
//!   histogram has the same count and the stages' **means add up to the
//!   mean of the cycle work**. The means are exact (kept as sums beside
//!   the histograms, whose percentiles are within 1 %); percentiles do
//!   not add up.
//! * The laps share their clock reads (one read per stage boundary), so the
//!   timing costs one `CLOCK_MONOTONIC` read per stage (the timer floor,
//!   ~30 ns) and one histogram record per stage.
//! * The caller reads the clock: the loops pass the instants they read
//!   anyway, and tests drive the timer with a fake clock.
//!
//! * The histograms are compact (1 ns ..= 10 ms, 2 significant digits:
//!   18 KiB each instead of the 220 KiB of a `LatencyHistogram`), so the
//!   lines a cycle records into stay in the caches; longer values are
//!   recorded as 10 ms and counted ([`StageTimer::saturated`]).
//!
//! Real-time safe after [`StageTimer::new`]: the histograms are allocated
//! there; `begin`, `lap`, `skip` and `end` only add and record.

/// Highest stage time tracked [ns] (10 ms); longer ones saturate to it.
pub const STAGE_HIGHEST_NS: u64 = 10_000_000;
/// Significant digits of the stage histograms (1 % resolution).
pub const STAGE_SIGFIG: u8 = 2;

fn stage_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, STAGE_HIGHEST_NS, STAGE_SIGFIG)
        .expect("constant histogram bounds are valid")
}

use crate::latency::{self, Percentiles};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Per-stage histograms of a cycle with `N` stages.
#[derive(Debug, Clone)]
pub struct StageTimer<const N: usize> {
    names: [&'static str; N],
    hists: Box<[Histogram<u64>; N]>,
    work: Histogram<u64>,
    saturated: u64,
    sum_ns: [u128; N],
    work_sum_ns: u128,
    cur: [u64; N],
    last_ns: u64,
    open: bool,
}

/// One stage of a [`StageSummary`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageRow {
    /// Stage name.
    pub name: &'static str,
    /// Percentiles [ns] (p50 … max, count, mean rounded).
    #[serde(flatten)]
    pub p: Percentiles,
    /// Exact mean [ns] (from the sum of the values, not the histogram),
    /// so that the stages' means add up.
    pub mean_ns: f64,
}

/// What `summary.json` holds of a [`StageTimer`] (`"stages"`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageSummary {
    /// The stages in cycle order.
    pub stages: Vec<StageRow>,
    /// The cycle's whole work: the sum of the stages of each cycle.
    pub work: StageRow,
    /// Sum of the stages' means [ns] (equals `work.mean_ns` but for
    /// floating-point rounding).
    pub sum_of_means_ns: f64,
    /// Cycles whose work exceeded 10 ms (recorded as 10 ms).
    pub saturated: u64,
}

impl<const N: usize> StageTimer<N> {
    /// Allocates one histogram per stage and one for the work (≈ 18 KiB
    /// each). Not real-time safe: call before the loop.
    pub fn new(names: [&'static str; N]) -> Self {
        Self {
            names,
            hists: Box::new(std::array::from_fn(|_| stage_histogram())),
            work: stage_histogram(),
            saturated: 0,
            sum_ns: [0; N],
            work_sum_ns: 0,
            cur: [0; N],
            last_ns: 0,
            open: false,
        }
    }

    /// Starts a cycle's work at `t_ns`. A cycle still open is ended first.
    ///
    /// Real-time safe.
    #[inline]
    pub fn begin(&mut self, t_ns: u64) {
        if self.open {
            self.end();
        }
        self.cur = [0; N];
        self.last_ns = t_ns;
        self.open = true;
    }

    /// Stage `stage` ended at `t_ns`: the time since the previous instant
    /// is added to it. Ignored outside a cycle or for an unknown stage.
    ///
    /// Real-time safe.
    #[inline]
    pub fn lap(&mut self, stage: usize, t_ns: u64) {
        if !self.open {
            return;
        }
        if let Some(c) = self.cur.get_mut(stage) {
            *c += t_ns.saturating_sub(self.last_ns);
        }
        self.last_ns = self.last_ns.max(t_ns);
    }

    /// A wait that is not work ended at `t_ns`: the time since the previous
    /// instant is not counted. Real-time safe.
    #[inline]
    pub fn skip(&mut self, t_ns: u64) {
        self.last_ns = self.last_ns.max(t_ns);
    }

    /// True between [`Self::begin`] and [`Self::end`].
    #[inline]
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// Ends the cycle: records each stage (0 for those that did not run)
    /// and the work (their sum); returns the work [ns]. 0 when no cycle is
    /// open.
    ///
    /// Real-time safe.
    #[inline]
    pub fn end(&mut self) -> u64 {
        if !self.open {
            return 0;
        }
        self.open = false;
        let mut work = 0;
        for (i, (h, &v)) in self.hists.iter_mut().zip(self.cur.iter()).enumerate() {
            h.saturating_record(v.min(STAGE_HIGHEST_NS));
            self.sum_ns[i] += u128::from(v);
            work += v;
        }
        self.work_sum_ns += u128::from(work);
        if work > STAGE_HIGHEST_NS {
            self.saturated += 1;
        }
        self.work.saturating_record(work.min(STAGE_HIGHEST_NS));
        work
    }

    /// Cycles whose work exceeded [`STAGE_HIGHEST_NS`] (recorded as it).
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// This cycle's time so far in `stage` [ns].
    pub fn current(&self, stage: usize) -> u64 {
        self.cur.get(stage).copied().unwrap_or(0)
    }

    /// The stage names, in cycle order.
    pub fn names(&self) -> &[&'static str; N] {
        &self.names
    }

    /// Stage `i`'s histogram.
    pub fn stage(&self, i: usize) -> &Histogram<u64> {
        &self.hists[i]
    }

    /// The work histogram.
    pub fn work(&self) -> &Histogram<u64> {
        &self.work
    }

    /// Cycles recorded.
    pub fn cycles(&self) -> u64 {
        self.work.len()
    }

    /// The summary for `summary.json`. Not real-time safe.
    pub fn summary(&self) -> StageSummary {
        let row = |name: &'static str, h: &Histogram<u64>, sum: u128| StageRow {
            name,
            p: latency::percentiles(h),
            mean_ns: if h.is_empty() {
                0.0
            } else {
                sum as f64 / h.len() as f64
            },
        };
        let stages: Vec<StageRow> = (0..N)
            .map(|i| row(self.names[i], &self.hists[i], self.sum_ns[i]))
            .collect();
        let sum = stages.iter().map(|s| s.mean_ns).sum();
        StageSummary {
            stages,
            work: row("work", &self.work, self.work_sum_ns),
            sum_of_means_ns: sum,
            saturated: self.saturated,
        }
    }

    /// Writes `<prefix><stage>.hgrm` per stage and `<prefix>work.hgrm` into
    /// `dir`; returns the paths. Not real-time safe.
    pub fn write_hgrm(&self, dir: &Path, prefix: &str) -> std::io::Result<Vec<String>> {
        let mut out = Vec::with_capacity(N + 1);
        let all = self
            .names
            .iter()
            .zip(self.hists.iter())
            .chain(std::iter::once((&"work", &self.work)));
        for (n, h) in all {
            let p = dir.join(format!("{prefix}{n}.hgrm"));
            latency::write_hgrm(h, &p)?;
            out.push(p.display().to_string());
        }
        Ok(out)
    }
}

/// The stage means [ns] of a `"stages"` object read back from a
/// `summary.json` (`{"stages": [{"name", "mean_ns", "count", …}], "work": {…}}`):
/// `(name → (mean_ns, count))`, with the work under `"work"`. Not real-time safe.
pub fn means_from_json(v: &serde_json::Value) -> Option<BTreeMap<String, (f64, u64)>> {
    let mut m = BTreeMap::new();
    let one = |r: &serde_json::Value| -> Option<(String, f64, u64)> {
        Some((
            r.get("name")?.as_str()?.to_string(),
            r.get("mean_ns")?.as_f64()?,
            r.get("count")?.as_u64()?,
        ))
    };
    for r in v.get("stages")?.as_array()? {
        let (n, mean, c) = one(r)?;
        m.insert(n, (mean, c));
    }
    let (_, mean, c) = one(v.get("work")?)?;
    m.insert("work".into(), (mean, c));
    Some(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_add_up_to_the_work_and_waits_are_not_counted() {
        let mut t = StageTimer::new(["a", "b", "c"]);
        for k in 0..100u64 {
            let t0 = 1_000_000 * k;
            t.begin(t0);
            t.lap(0, t0 + 100);
            // A wait of 10 µs, not work.
            t.skip(t0 + 10_100);
            t.lap(1, t0 + 10_350);
            t.lap(0, t0 + 10_400); // stage a again: added up
            if k % 2 == 0 {
                t.lap(2, t0 + 11_400);
            }
            assert_eq!(t.end(), if k % 2 == 0 { 1_400 } else { 400 });
        }
        let s = t.summary();
        assert_eq!(s.stages.len(), 3);
        assert!(s.stages.iter().all(|r| r.p.count == 100));
        assert_eq!(s.stages[0].p.p50, 150);
        assert_eq!(s.stages[1].p.max, 250);
        assert_eq!(s.stages[2].p.p50, 0, "half the cycles skipped stage c");
        assert!((s.work.mean_ns - 900.0).abs() < 1.0, "{}", s.work.mean_ns);
        assert!((s.sum_of_means_ns - s.work.mean_ns).abs() < 1.0);
        let v = serde_json::to_value(&s).unwrap();
        let m = means_from_json(&v).unwrap();
        assert_eq!(m["b"].1, 100);
        assert!((m["work"].0 - 900.0).abs() < 1.0);
    }

    #[test]
    fn laps_outside_a_cycle_are_ignored() {
        let mut t = StageTimer::new(["a"]);
        t.lap(0, 5);
        assert_eq!(t.end(), 0);
        t.begin(10);
        t.lap(7, 20); // unknown stage: time dropped
        t.lap(0, 25);
        assert_eq!(t.end(), 5);
        assert_eq!(t.cycles(), 1);
    }
}
