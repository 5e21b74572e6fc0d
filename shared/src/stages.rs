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
//!   mean of the cycle work** (exactly, but for the histograms' 0.1 %
//!   quantisation); percentiles do not add up.
//! * The laps share their clock reads (one read per stage boundary), so the
//!   timing costs one `CLOCK_MONOTONIC` read per stage (the timer floor,
//!   ~30 ns) and one histogram record per stage.
//! * The caller reads the clock: the loops pass the instants they read
//!   anyway, and tests drive the timer with a fake clock.
//!
//! Real-time safe after [`StageTimer::new`]: the histograms are allocated
//! there; `begin`, `lap`, `skip` and `end` only add and record.

use crate::latency::{LatencyHistogram, Percentiles};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Per-stage histograms of a cycle with `N` stages.
#[derive(Debug, Clone)]
pub struct StageTimer<const N: usize> {
    names: [&'static str; N],
    hists: Box<[LatencyHistogram; N]>,
    work: LatencyHistogram,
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
    /// Exact mean [ns] (not rounded), so that the stages' means add up.
    pub mean_ns: f64,
}

/// What `summary.json` holds of a [`StageTimer`] (`"stages"`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageSummary {
    /// The stages in cycle order.
    pub stages: Vec<StageRow>,
    /// The cycle's whole work: the sum of the stages of each cycle.
    pub work: StageRow,
    /// Sum of the stages' means [ns] (equals `work.mean_ns` within the
    /// histograms' quantisation).
    pub sum_of_means_ns: f64,
}

impl<const N: usize> StageTimer<N> {
    /// Allocates one histogram per stage and one for the work (≈ 220 KiB
    /// each). Not real-time safe: call before the loop.
    pub fn new(names: [&'static str; N]) -> Self {
        Self {
            names,
            hists: Box::new(std::array::from_fn(|_| LatencyHistogram::new())),
            work: LatencyHistogram::new(),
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
        for (h, &v) in self.hists.iter_mut().zip(self.cur.iter()) {
            h.record(v);
            work += v;
        }
        self.work.record(work);
        work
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
    pub fn stage(&self, i: usize) -> &LatencyHistogram {
        &self.hists[i]
    }

    /// The work histogram.
    pub fn work(&self) -> &LatencyHistogram {
        &self.work
    }

    /// Cycles recorded.
    pub fn cycles(&self) -> u64 {
        self.work.len()
    }

    /// The summary for `summary.json`. Not real-time safe.
    pub fn summary(&self) -> StageSummary {
        let row = |name: &'static str, h: &LatencyHistogram| StageRow {
            name,
            p: h.percentiles(),
            mean_ns: if h.is_empty() {
                0.0
            } else {
                h.histogram().mean()
            },
        };
        let stages: Vec<StageRow> = self
            .names
            .iter()
            .zip(self.hists.iter())
            .map(|(n, h)| row(n, h))
            .collect();
        let sum = stages.iter().map(|s| s.mean_ns).sum();
        StageSummary {
            stages,
            work: row("work", &self.work),
            sum_of_means_ns: sum,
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
            h.write_hgrm(&p)?;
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
