//! Latency measurement with HdrHistogram, preallocated before the loop.
//!
//! * [`LatencyHistogram`]: fixed bounds 1 ns ..= 60 s, 3 significant digits
//!   (every value within 0.1 %), built before the loop; [`LatencyHistogram::record`]
//!   never allocates: values above 60 s are saturated to 60 s and counted.
//! * [`LatencyHistogram::write_hgrm`]: the percentile-distribution text of
//!   HdrHistogram's `outputPercentileDistribution` (what
//!   `HistogramLogProcessor` writes and the online plotter reads), with values
//!   in **nanoseconds** (value unit scaling ratio 1).
//! * [`IntervalLog`]: one histogram per metric per interval (default 1 s),
//!   recorded in the loop into preallocated histograms; a low-priority writer
//!   thread serialises filled intervals to an HdrHistogram interval log
//!   (`.hlog`, V2 deflate, base64, the format `HistogramLogProcessor` and
//!   `IntervalLogIterator` read). The hand-off is a fixed ring of slots with
//!   one atomic state each: no allocation and no lock on the loop's side.
//! * [`percentile_table`]: p50, p90, p99, p99.9, p99.99 and max of several
//!   named histograms, in µs, as one text table.

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::cell::UnsafeCell;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

/// Lowest discernible value [ns].
pub const LOWEST_NS: u64 = 1;
/// Highest trackable value [ns] (60 s); larger values saturate to it.
pub const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits kept.
pub const SIGFIG: u8 = 3;
/// Percentile ticks per half distance of the `.hgrm` output (HdrHistogram's default).
pub const HGRM_TICKS_PER_HALF_DISTANCE: u32 = 5;

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// A latency histogram [ns] with fixed bounds (1 ns ..= 60 s, 3 digits).
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    saturated: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Percentiles of a [`LatencyHistogram`] [ns].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest value recorded.
    pub max: u64,
    /// Number of values.
    pub count: u64,
    /// Mean (rounded).
    pub mean: u64,
}

impl LatencyHistogram {
    /// Allocates the histogram (≈ 220 KiB). Not real-time safe: call before the loop.
    pub fn new() -> Self {
        Self {
            hist: new_histogram(),
            saturated: 0,
        }
    }

    /// Records one value [ns]; values above [`HIGHEST_NS`] are recorded as
    /// [`HIGHEST_NS`] and counted in [`Self::saturated`].
    ///
    /// Real-time safe: no allocation, no lock.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        if ns > HIGHEST_NS {
            self.saturated += 1;
        }
        self.hist.saturating_record(ns.min(HIGHEST_NS));
    }

    /// Values that exceeded [`HIGHEST_NS`].
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// Number of values recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Adds every value of `other` (same bounds, so it cannot fail).
    pub fn add(&mut self, other: &LatencyHistogram) {
        self.hist
            .add(&other.hist)
            .expect("histograms with identical bounds add");
        self.saturated += other.saturated;
    }

    /// The underlying HdrHistogram.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// p50 … p99.99, max, count and mean (see [`percentiles`]).
    pub fn percentiles(&self) -> Percentiles {
        percentiles(&self.hist)
    }

    /// The `.hgrm` text (see [`write_hgrm_text`]). Not real-time safe.
    pub fn hgrm_text(&self) -> String {
        hgrm_text(&self.hist)
    }

    /// Writes [`Self::hgrm_text`] to `path`. Not real-time safe.
    pub fn write_hgrm(&self, path: &Path) -> io::Result<()> {
        write_hgrm(&self.hist, path)
    }
}

/// p50 … p99.99, max, count and mean of `h` (all zero when `h` is empty).
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    Percentiles {
        p50: h.value_at_quantile(0.50),
        p90: h.value_at_quantile(0.90),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        p9999: h.value_at_quantile(0.9999),
        max: h.max(),
        count: h.len(),
        mean: h.mean().round() as u64,
    }
}

/// The number of sub-buckets HdrHistogram uses for `sigfig` digits
/// (printed in the `#[Buckets …]` footer).
fn sub_bucket_count(sigfig: u8) -> u64 {
    let largest = 2 * 10u64.pow(u32::from(sigfig));
    largest.next_power_of_two()
}

/// HdrHistogram's percentile distribution (`outputPercentileDistribution`
/// with 5 ticks per half distance and a value unit scaling ratio of 1, so
/// the `Value` column is in ns), written like the Java implementation:
///
/// ```text
///        Value     Percentile TotalCount 1/(1-Percentile)
///
///    25087.000 0.000000000000          1           1.00
///    …
///  1203199.000 1.000000000000      10000
/// #[Mean    =    30112.457, StdDeviation   =    12004.112]
/// #[Max     =  1203199.000, Total count    =        10000]
/// #[Buckets =           26, SubBuckets     =         2048]
/// ```
pub fn hgrm_text<T: hdrhistogram::Counter>(h: &Histogram<T>) -> String {
    let prec = h.sigfig() as usize;
    let mut out = String::new();
    let _ = write!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(HGRM_TICKS_PER_HALF_DISTANCE) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = v.value_iterated_to() as f64;
            if q < 1.0 {
                let _ = writeln!(
                    out,
                    "{value:12.prec$} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:12.prec$} {q:2.12} {total:10}");
            }
        }
    }
    let (mean, stdev) = if h.is_empty() {
        (0.0, 0.0)
    } else {
        (h.mean(), h.stdev())
    };
    let _ = writeln!(
        out,
        "#[Mean    = {mean:12.prec$}, StdDeviation   = {stdev:12.prec$}]"
    );
    let _ = writeln!(
        out,
        "#[Max     = {:12.prec$}, Total count    = {:12}]",
        h.max() as f64,
        h.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_bucket_count(h.sigfig())
    );
    out
}

/// Writes [`hgrm_text`] to `path`. Not real-time safe.
pub fn write_hgrm<T: hdrhistogram::Counter>(h: &Histogram<T>, path: &Path) -> io::Result<()> {
    std::fs::write(path, hgrm_text(h))
        .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

/// A text table of p50, p90, p99, p99.9, p99.99 and max [µs] (plus count)
/// for named percentiles. Not real-time safe.
pub fn percentile_table(rows: &[(&str, Percentiles)]) -> String {
    let width = rows.iter().map(|(n, _)| n.len()).max().unwrap_or(0).max(12);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<width$} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "latency [µs]", "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"
    );
    let us = |ns: u64| ns as f64 / 1000.0;
    for (name, p) in rows {
        let _ = writeln!(
            out,
            "{name:<width$} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10}",
            us(p.p50),
            us(p.p90),
            us(p.p99),
            us(p.p999),
            us(p.p9999),
            us(p.max),
            p.count
        );
    }
    out
}

/// Prints [`percentile_table`] of several named histograms to stdout.
pub fn print_percentile_table(rows: &[(&str, &LatencyHistogram)]) {
    let p: Vec<(&str, Percentiles)> = rows.iter().map(|(n, h)| (*n, h.percentiles())).collect();
    print!("{}", percentile_table(&p));
}

// ---------------------------------------------------------------------------
// Interval log
// ---------------------------------------------------------------------------

const SLOT_LOOP: u8 = 0;
const SLOT_WRITER: u8 = 1;

/// One interval: a histogram per metric.
struct Frame {
    hists: Vec<Histogram<u64>>,
    start_ns: u64,
    end_ns: u64,
}

struct Slot {
    state: AtomicU8,
    frame: UnsafeCell<Frame>,
}

struct Shared {
    slots: Box<[Slot]>,
    done: AtomicBool,
}

// SAFETY: a slot's frame is accessed only by the side that owns it according
// to `state` (SLOT_LOOP: the recording side, SLOT_WRITER: the writer thread);
// ownership changes with a Release store observed by an Acquire load.
unsafe impl Sync for Shared {}
// SAFETY: see above; Histogram<u64> is Send.
unsafe impl Send for Shared {}

/// What the interval log wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct IntervalLogStats {
    /// Intervals written (each with one histogram per metric).
    pub intervals: u64,
    /// Interval ends at which the writer had no free slot, so the interval
    /// was extended to the next boundary instead (nothing lost).
    pub merged: u64,
}

/// Per-interval histograms of several metrics, serialised to an
/// HdrHistogram interval log (`.hlog`) by a low-priority writer thread.
///
/// The recording side ([`record`](Self::record), [`tick`](Self::tick)) is
/// real-time safe: it writes into preallocated histograms and hands a full
/// interval over with one atomic store. Create it before the loop thread
/// raises its priority (the writer thread drops to `SCHED_OTHER` anyway).
pub struct IntervalLog {
    shared: Arc<Shared>,
    cur: usize,
    metrics: usize,
    interval_ns: u64,
    next_rotate_ns: u64,
    started: bool,
    merged: u64,
    writer: Option<JoinHandle<io::Result<u64>>>,
}

impl std::fmt::Debug for IntervalLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLog")
            .field("metrics", &self.metrics)
            .field("slots", &self.shared.slots.len())
            .field("interval_ns", &self.interval_ns)
            .finish()
    }
}

impl IntervalLog {
    /// Creates `path` and the writer thread. `tags` name the metrics (no
    /// `,` or spaces; they become the `Tag=` of each line), `interval_ns` is
    /// the interval length, `slots` (≥ 2) the number of preallocated
    /// intervals in flight. `base_mono_ns` is the `CLOCK_MONOTONIC` instant
    /// taken as the log's StartTime/BaseTime (interval timestamps are
    /// seconds since it). Not real-time safe.
    pub fn create(
        path: &Path,
        tags: &[&str],
        interval_ns: u64,
        slots: usize,
        base_mono_ns: u64,
    ) -> io::Result<Self> {
        let invalid = |m: String| io::Error::new(io::ErrorKind::InvalidInput, m);
        if tags.is_empty() {
            return Err(invalid("interval log: no metric".into()));
        }
        for t in tags {
            if Tag::new(t).is_none() || t.is_empty() {
                return Err(invalid(format!("interval log: invalid tag '{t}'")));
            }
        }
        if slots < 2 {
            return Err(invalid(format!(
                "interval log: slots = {slots} must be ≥ 2"
            )));
        }
        if interval_ns == 0 {
            return Err(invalid("interval log: interval_ns must be > 0".into()));
        }
        let file = std::fs::File::create(path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        let slots: Box<[Slot]> = (0..slots)
            .map(|_| Slot {
                state: AtomicU8::new(SLOT_LOOP),
                frame: UnsafeCell::new(Frame {
                    hists: tags.iter().map(|_| new_histogram()).collect(),
                    start_ns: 0,
                    end_ns: 0,
                }),
            })
            .collect();
        let shared = Arc::new(Shared {
            slots,
            done: AtomicBool::new(false),
        });
        // One histogram per tag in every frame: counted here, before the
        // writer thread exists, so no frame is read to learn it.
        let metrics = tags.len();
        let wall = SystemTime::now();
        let tags: Vec<String> = tags.iter().map(|t| t.to_string()).collect();
        let sh = Arc::clone(&shared);
        let writer = std::thread::Builder::new()
            .name("omm-hlog".into())
            .stack_size(512 * 1024)
            .spawn(move || writer_thread(sh, file, tags, wall, base_mono_ns))?;
        Ok(Self {
            metrics,
            shared,
            cur: 0,
            interval_ns,
            next_rotate_ns: 0,
            started: false,
            merged: 0,
            writer: Some(writer),
        })
    }

    /// Number of metrics (histograms per interval).
    pub fn metrics(&self) -> usize {
        self.metrics
    }

    #[inline]
    fn frame(&mut self) -> &mut Frame {
        // SAFETY: slot `cur` is in state SLOT_LOOP (invariant of this side):
        // only this side touches its frame; `&mut self` excludes aliasing here.
        unsafe { &mut *self.shared.slots[self.cur].frame.get() }
    }

    /// Records `ns` for metric `metric` (index into the tags) in the current
    /// interval; values above 60 s saturate; an unknown index is ignored.
    ///
    /// Real-time safe: no allocation, no lock.
    #[inline]
    pub fn record(&mut self, metric: usize, ns: u64) {
        if metric < self.metrics {
            self.frame().hists[metric].saturating_record(ns.min(HIGHEST_NS));
        }
    }

    /// Advances the interval clock to `now_ns`: at each interval boundary
    /// the current interval is handed to the writer (or, if the writer has
    /// no free slot, extended to the next boundary). Call once per cycle.
    ///
    /// Real-time safe: no allocation, no lock.
    #[inline]
    pub fn tick(&mut self, now_ns: u64) {
        if !self.started {
            self.started = true;
            self.frame().start_ns = now_ns;
            self.next_rotate_ns = now_ns.saturating_add(self.interval_ns);
            return;
        }
        if now_ns < self.next_rotate_ns {
            return;
        }
        // Next boundary after now (no burst of empty intervals after a stall).
        let behind = (now_ns - self.next_rotate_ns) / self.interval_ns + 1;
        self.next_rotate_ns += behind * self.interval_ns;
        let next = (self.cur + 1) % self.shared.slots.len();
        if self.shared.slots[next].state.load(Ordering::Acquire) != SLOT_LOOP {
            self.merged += 1;
            return;
        }
        self.frame().end_ns = now_ns;
        self.shared.slots[self.cur]
            .state
            .store(SLOT_WRITER, Ordering::Release);
        self.cur = next;
        self.frame().start_ns = now_ns;
    }

    /// Hands over the last (partial) interval, waits for the writer to
    /// serialise everything and closes the file. Not real-time safe.
    pub fn finish(mut self, now_ns: u64) -> io::Result<IntervalLogStats> {
        if self.started {
            let f = self.frame();
            f.end_ns = now_ns.max(f.start_ns);
            let empty = f.hists.iter().all(|h| h.is_empty());
            if !empty {
                self.shared.slots[self.cur]
                    .state
                    .store(SLOT_WRITER, Ordering::Release);
            }
        }
        self.shared.done.store(true, Ordering::Release);
        let intervals = match self.writer.take().map(|w| w.join()) {
            Some(Ok(r)) => r?,
            Some(Err(_)) => return Err(io::Error::other("interval log writer panicked")),
            None => 0,
        };
        Ok(IntervalLogStats {
            intervals,
            merged: self.merged,
        })
    }
}

impl Drop for IntervalLog {
    fn drop(&mut self) {
        // Without finish(): let the writer drain what it has and end.
        self.shared.done.store(true, Ordering::Release);
    }
}

fn writer_thread(
    shared: Arc<Shared>,
    file: std::fs::File,
    tags: Vec<String>,
    wall_base: SystemTime,
    base_mono_ns: u64,
) -> io::Result<u64> {
    crate::rt::set_normal_priority();
    let mut out = io::BufWriter::new(file);
    let mut serializer = V2DeflateSerializer::new();
    {
        let _header = IntervalLogWriterBuilder::new()
            .add_comment("[omm latency interval log: values in ns]")
            .add_comment("[Histogram log format version 1.3]")
            .add_comment(&format!("[Tags: {}]", tags.join(", ")))
            .with_start_time(wall_base)
            .with_base_time(wall_base)
            .begin_log_with(&mut out, &mut serializer)?;
    }
    out.write_all(
        b"\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n",
    )?;
    // Interval_Max in ms (the Java HistogramLogWriter's default ratio for ns).
    let mut log = IntervalLogWriterBuilder::new()
        .with_max_value_divisor(1_000_000.0)
        .begin_log_with(&mut out, &mut serializer)?;
    let n = shared.slots.len();
    let mut next = 0usize;
    let mut written = 0u64;
    loop {
        let slot = &shared.slots[next];
        if slot.state.load(Ordering::Acquire) == SLOT_WRITER {
            // SAFETY: state SLOT_WRITER: the recording side has released this
            // frame and will not touch it until we store SLOT_LOOP.
            let frame = unsafe { &mut *slot.frame.get() };
            let start = Duration::from_nanos(frame.start_ns.saturating_sub(base_mono_ns));
            let len = Duration::from_nanos(frame.end_ns.saturating_sub(frame.start_ns));
            for (h, tag) in frame.hists.iter_mut().zip(&tags) {
                log.write_histogram(h, start, len, Tag::new(tag))
                    .map_err(|e| io::Error::other(format!("interval log: {e}")))?;
                h.reset();
            }
            slot.state.store(SLOT_LOOP, Ordering::Release);
            written += 1;
            next = (next + 1) % n;
            continue;
        }
        if shared.done.load(Ordering::Acquire) {
            // The final hand-off happens before `done`; re-check once.
            if slot.state.load(Ordering::Acquire) == SLOT_WRITER {
                continue;
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(log);
    out.flush()?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;

    fn uniform() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for v in 1..=10_000u64 {
            h.record(v * 1000); // 1 µs .. 10 ms, uniform
        }
        h
    }

    fn within(value: u64, expect: u64) -> bool {
        (value as f64 - expect as f64).abs() <= expect as f64 * 1e-3 + 1.0
    }

    #[test]
    fn percentiles_of_a_uniform_distribution() {
        let p = uniform().percentiles();
        assert_eq!(p.count, 10_000);
        assert!(within(p.p50, 5_000_000), "{p:?}");
        assert!(within(p.p90, 9_000_000), "{p:?}");
        assert!(within(p.p99, 9_900_000), "{p:?}");
        assert!(within(p.p999, 9_990_000), "{p:?}");
        assert!(within(p.p9999, 9_999_000), "{p:?}");
        assert!(within(p.max, 10_000_000), "{p:?}");
        assert!(within(p.mean, 5_000_500), "{p:?}");
        assert_eq!(
            LatencyHistogram::new().percentiles(),
            Percentiles::default()
        );
    }

    #[test]
    fn record_saturates_and_counts() {
        let mut h = LatencyHistogram::new();
        h.record(0);
        h.record(120_000_000_000);
        h.record(u64::MAX);
        assert_eq!(h.len(), 3);
        assert_eq!(h.saturated(), 2);
        assert!(within(h.percentiles().max, HIGHEST_NS));
        let mut sum = LatencyHistogram::new();
        sum.add(&h);
        sum.add(&uniform());
        assert_eq!(sum.len(), 10_003);
        assert_eq!(sum.saturated(), 2);
    }

    #[test]
    fn hgrm_has_the_java_layout_and_parses_back() {
        let h = uniform();
        let text = h.hgrm_text();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
        assert_eq!(
            header,
            ["Value", "Percentile", "TotalCount", "1/(1-Percentile)"]
        );
        assert_eq!(lines.next(), Some(""));
        let mut rows = Vec::new();
        let mut footer = Vec::new();
        for l in lines {
            if l.starts_with("#[") {
                footer.push(l);
                continue;
            }
            let cols: Vec<f64> = l
                .split_whitespace()
                .map(|c| c.parse::<f64>().unwrap())
                .collect();
            rows.push(cols);
        }
        assert!(rows.len() > 50, "{} rows", rows.len());
        // All but the last row have 4 columns; the last is the 100 % row.
        for r in &rows[..rows.len() - 1] {
            assert_eq!(r.len(), 4);
            assert!((r[3] - 1.0 / (1.0 - r[1])).abs() < 0.01 * r[3].max(1.0));
        }
        let last = rows.last().unwrap();
        assert_eq!(last.len(), 3);
        assert_eq!(last[1], 1.0);
        assert_eq!(last[2], 10_000.0);
        // Monotone value, percentile and count columns.
        for w in rows.windows(2) {
            assert!(w[1][0] >= w[0][0] && w[1][1] >= w[0][1] && w[1][2] >= w[0][2]);
        }
        // The median row sits near 5 ms (value column in ns).
        let median = rows.iter().find(|r| r[1] >= 0.5).unwrap();
        assert!((median[0] - 5.0e6).abs() < 5.0e6 * 2e-3, "{median:?}");
        assert_eq!(footer.len(), 3);
        assert!(footer[0].starts_with("#[Mean    = "), "{}", footer[0]);
        assert!(footer[1].starts_with("#[Max     = "), "{}", footer[1]);
        assert!(footer[1].contains("Total count    =        10000]"));
        assert!(footer[2].contains("SubBuckets     =         2048]"));
        // Written to a file, identical.
        let dir = std::env::temp_dir().join(format!("omm-latency-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.hgrm");
        h.write_hgrm(&p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), text);
        // Empty histogram: header and footer only.
        let empty = LatencyHistogram::new().hgrm_text();
        assert_eq!(empty.lines().filter(|l| l.starts_with("#[")).count(), 3);
    }

    #[test]
    fn table_lists_every_histogram() {
        let t = percentile_table(&[
            ("wake", uniform().percentiles()),
            ("x", Percentiles::default()),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].contains("p99.99") && lines[0].contains("max"));
        assert!(lines[1].starts_with("wake"));
        let p50: f64 = lines[1].split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!((p50 - 5000.0).abs() < 5.0, "{}", lines[1]); // p50 = 5 ms, in µs
    }

    #[test]
    fn interval_log_is_readable_by_interval_log_iterator() {
        let dir = std::env::temp_dir().join(format!("omm-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("latency.hlog");
        let base = 1_000_000_000_000u64;
        // Enough slots that the writer never has to keep up (no timing here).
        let mut log =
            IntervalLog::create(&path, &["wake", "compute"], 1_000_000_000, 8, base).unwrap();
        // 5.5 simulated seconds at 1 kHz.
        let mut total = [0u64; 2];
        for k in 0..5_500u64 {
            let now = base + k * 1_000_000;
            log.tick(now);
            log.record(0, 10_000 + k);
            log.record(1, 2_000);
            log.record(7, 1); // ignored
            total[0] += 1;
            total[1] += 1;
        }
        let stats = log.finish(base + 5_500 * 1_000_000).unwrap();
        assert_eq!(stats.merged, 0, "{stats:?}");
        assert_eq!(stats.intervals, 6);
        let bytes = std::fs::read(&path).unwrap();
        let mut de = Deserializer::new();
        let mut seen = [0u64; 2];
        let mut intervals = 0;
        let mut had_start = false;
        for e in IntervalLogIterator::new(&bytes) {
            match e.unwrap() {
                LogEntry::StartTime(_) | LogEntry::BaseTime(_) => had_start = true,
                LogEntry::Interval(i) => {
                    intervals += 1;
                    let raw = base64_decode(i.encoded_histogram());
                    let h: Histogram<u64> = de.deserialize(&mut raw.as_slice()).unwrap();
                    let idx = match i.tag().unwrap().as_str() {
                        "wake" => 0,
                        "compute" => 1,
                        t => panic!("tag {t}"),
                    };
                    seen[idx] += h.len();
                    assert!(i.duration() <= Duration::from_millis(1001));
                    assert!(i.start_timestamp() < Duration::from_secs(6));
                }
            }
        }
        assert!(had_start);
        assert_eq!(intervals, 12);
        assert_eq!(seen, total);
    }

    #[test]
    fn interval_log_merges_when_the_writer_lags_and_loses_nothing() {
        let dir = std::env::temp_dir().join(format!("omm-hlog2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fast.hlog");
        let mut log = IntervalLog::create(&path, &["a"], 1_000, 2, 0).unwrap();
        for k in 0..100_000u64 {
            log.tick(k * 100);
            log.record(0, k + 1);
        }
        let stats = log.finish(100_000 * 100).unwrap();
        assert!(stats.intervals >= 1);
        let bytes = std::fs::read(&path).unwrap();
        let mut de = Deserializer::new();
        let mut n = 0;
        for e in IntervalLogIterator::new(&bytes) {
            if let LogEntry::Interval(i) = e.unwrap() {
                let raw = base64_decode(i.encoded_histogram());
                let h: Histogram<u64> = de.deserialize(&mut raw.as_slice()).unwrap();
                n += h.len();
            }
        }
        assert_eq!(n, 100_000);
    }

    /// Minimal standard base64 decoder for the tests.
    fn base64_decode(s: &str) -> Vec<u8> {
        let val = |c: u8| -> u32 {
            match c {
                b'A'..=b'Z' => (c - b'A') as u32,
                b'a'..=b'z' => (c - b'a' + 26) as u32,
                b'0'..=b'9' => (c - b'0' + 52) as u32,
                b'+' => 62,
                b'/' => 63,
                _ => panic!("bad base64 {c}"),
            }
        };
        let bytes: Vec<u8> = s.bytes().filter(|c| *c != b'=').collect();
        let mut out = Vec::new();
        for chunk in bytes.chunks(4) {
            let mut acc = 0u32;
            for (i, c) in chunk.iter().enumerate() {
                acc |= val(*c) << (18 - 6 * i);
            }
            let n = chunk.len() * 6 / 8;
            for i in 0..n {
                out.push((acc >> (16 - 8 * i)) as u8);
            }
        }
        out
    }
}
