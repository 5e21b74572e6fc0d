//! Histograms of `omm bench`: every quantity is aggregated in an
//! HdrHistogram with the bounds of `omm_shared::latency` (1 ns ..= 60 s,
//! 3 significant digits, values in ns), whichever tool measured it, so all
//! get the same percentiles.
//!
//! * [`parse_hgrm`] rebuilds a histogram from an HdrHistogram percentile
//!   distribution (`.hgrm`, as `omm-controller`, `omm-plant` and
//!   `omm-pingpong` write): the counts between two lines are placed at the
//!   later line's value. Percentiles at the file's ticks (0, 10 … 50, 55 …
//!   90 %, …) are exact; between ticks the rebuilt value is an upper bound
//!   no further than the next tick (for p99 the 99.06 % tick, for p99.9 the
//!   99.902 % tick).
//! * [`parse_hlog`] adds up the histograms of one tag of an HdrHistogram
//!   interval log (`.hlog`, as `omm-controller` writes): lossless, so it
//!   is preferred where a tool writes one.
//! * [`parse_cyclictest`] reads cyclictest's `-h` histogram (1 µs bins
//!   `[i, i+1)` µs, recorded at their middle); samples beyond the
//!   histogram (its overflows) are recorded at cyclictest's maximum.

use hdrhistogram::Histogram;
use omm_shared::latency::{HIGHEST_NS, LOWEST_NS, SIGFIG};

/// A latency histogram [ns] with the bounds of `omm_shared::latency`.
pub type Hist = Histogram<u64>;

/// An empty histogram with the fixed bounds (allocates ≈ 220 KiB).
pub fn new_hist() -> Hist {
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).expect("constant bounds are valid")
}

/// Adds `other` into `into` (same bounds).
pub fn add(into: &mut Hist, other: &Hist) {
    into.add(other)
        .expect("histograms with identical bounds add");
}

/// p50 … p99.99, max, count and mean of `h`: the same computation as
/// `omm_shared::latency::LatencyHistogram::percentiles`.
pub use omm_shared::latency::percentiles;

/// Rebuilds a histogram from `.hgrm` text (values in ns).
pub fn parse_hgrm(text: &str) -> Result<Hist, String> {
    let mut h = new_hist();
    let mut prev_total = 0u64;
    let mut lines = 0usize;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') || t.starts_with("Value") {
            continue;
        }
        let f: Vec<&str> = t.split_whitespace().collect();
        if f.len() < 3 {
            return Err(format!(
                "line {}: expected `Value Percentile TotalCount`",
                i + 1
            ));
        }
        let bad = |what: &str| format!("line {}: bad {what} '{t}'", i + 1);
        let value: f64 = f[0].parse().map_err(|_| bad("value"))?;
        let q: f64 = f[1].parse().map_err(|_| bad("percentile"))?;
        let total: u64 = f[2].parse().map_err(|_| bad("total count"))?;
        if !(value.is_finite() && value >= 0.0 && (0.0..=1.0).contains(&q)) || total < prev_total {
            return Err(bad("line"));
        }
        let v = (value.round() as u64).clamp(LOWEST_NS, HIGHEST_NS);
        if total > prev_total {
            h.record_n(v, total - prev_total)
                .map_err(|e| format!("line {}: {e:?}", i + 1))?;
        }
        prev_total = total;
        lines += 1;
    }
    if lines == 0 && !text.contains("Total count") {
        return Err("no percentile lines".into());
    }
    Ok(h)
}

/// The sum of the interval histograms tagged `tag` in an interval log,
/// with the number of intervals.
pub fn parse_hlog(bytes: &[u8], tag: &str) -> Result<(Hist, usize), String> {
    use base64::Engine as _;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let mut h = new_hist();
    let mut de = Deserializer::new();
    let mut n = 0usize;
    for entry in IntervalLogIterator::new(bytes) {
        let entry = entry.map_err(|e| format!("interval log: {e:?}"))?;
        let LogEntry::Interval(ilh) = entry else {
            continue;
        };
        if ilh.tag().map(|t| t.as_str()) != Some(tag) {
            continue;
        }
        let raw = base64::engine::general_purpose::STANDARD
            .decode(ilh.encoded_histogram())
            .map_err(|e| format!("interval log, tag {tag}: base64: {e}"))?;
        let x: Histogram<u64> = de
            .deserialize(&mut raw.as_slice())
            .map_err(|e| format!("interval log, tag {tag}: {e:?}"))?;
        for v in x.iter_recorded() {
            h.record_n(
                v.value_iterated_to().clamp(LOWEST_NS, HIGHEST_NS),
                v.count_at_value(),
            )
            .map_err(|e| format!("interval log, tag {tag}: {e:?}"))?;
        }
        n += 1;
    }
    Ok((h, n))
}

/// cyclictest's result for one thread.
#[derive(Debug)]
pub struct Cyclictest {
    /// The latencies [ns].
    pub hist: Hist,
    /// Samples beyond the histogram's range (recorded at cyclictest's maximum).
    pub overflows: u64,
}

/// Parses the output of `cyclictest -t 1 -q -h N` (one histogram column).
pub fn parse_cyclictest(text: &str) -> Result<Cyclictest, String> {
    let mut h = new_hist();
    let (mut overflows, mut max_us, mut seen_hist) = (None, None, false);
    let field = |l: &str| -> Option<u64> {
        l.split(':')
            .nth(1)?
            .split_whitespace()
            .next()?
            .parse::<u64>()
            .ok()
    };
    for line in text.lines() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('#') {
            let rest = rest.trim();
            if rest.starts_with("Histogram Overflows:") {
                overflows = field(rest);
            } else if rest.starts_with("Max Latencies:") {
                max_us = field(rest);
            } else if rest == "Histogram" {
                seen_hist = true;
            }
            continue;
        }
        if !seen_hist {
            continue;
        }
        let f: Vec<&str> = t.split_whitespace().collect();
        if f.len() != 2 {
            continue; // summary lines ("T: 0 ( pid) P:80 …") and the like
        }
        let (Ok(bin), Ok(count)) = (f[0].parse::<u64>(), f[1].parse::<u64>()) else {
            continue;
        };
        if count > 0 {
            let v = (bin * 1000 + 500).clamp(LOWEST_NS, HIGHEST_NS);
            h.record_n(v, count)
                .map_err(|e| format!("bin {bin}: {e:?}"))?;
        }
    }
    if !seen_hist {
        return Err("no `# Histogram` section (was cyclictest run with -h?)".into());
    }
    let overflows = overflows.ok_or("no `# Histogram Overflows:` line")?;
    let max_us = max_us.ok_or("no `# Max Latencies:` line")?;
    if overflows > 0 {
        h.record_n((max_us * 1000).clamp(LOWEST_NS, HIGHEST_NS), overflows)
            .map_err(|e| format!("overflows: {e:?}"))?;
    }
    Ok(Cyclictest { hist: h, overflows })
}

/// Points of the percentile curve (HdrHistogram's convention):
/// `(1 / (1 − p), value [µs])`, `p` up to `1 − 1/count` for the max.
pub fn percentile_curve(h: &Hist) -> Vec<(f64, f64)> {
    if h.is_empty() {
        return Vec::new();
    }
    let x_max = (h.len() as f64).max(1.0);
    let mut pts = Vec::new();
    for v in h.iter_quantiles(20) {
        let q = v.quantile_iterated_to();
        let x = if q >= 1.0 {
            x_max
        } else {
            (1.0 / (1.0 - q)).min(x_max)
        };
        pts.push((
            x,
            h.highest_equivalent(v.value_iterated_to()) as f64 / 1000.0,
        ));
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hgrm_round_trip_keeps_the_tick_percentiles() {
        let mut h = new_hist();
        for i in 1..=10_000u64 {
            h.record(20_000 + (i * 7919) % 30_000).unwrap();
        }
        h.record(5_000_000).unwrap();
        let text = omm_shared::latency::hgrm_text(&h);
        let back = parse_hgrm(&text).unwrap();
        assert_eq!(back.len(), h.len());
        assert_eq!(back.max(), h.max());
        for q in [0.5, 0.9] {
            assert_eq!(back.value_at_quantile(q), h.value_at_quantile(q), "q = {q}");
        }
        // Between ticks: an upper bound, within the next tick.
        assert!(back.value_at_quantile(0.99) >= h.value_at_quantile(0.99));
        assert!(back.value_at_quantile(0.99) <= h.value_at_quantile(0.9907));
        assert!(parse_hgrm("garbage line\n").is_err());
        assert!(parse_hgrm(&omm_shared::latency::hgrm_text(&new_hist()))
            .unwrap()
            .is_empty());
    }

    #[test]
    fn interval_log_is_summed_per_tag() {
        use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
        use hdrhistogram::serialization::V2DeflateSerializer;
        let mut out = Vec::new();
        let mut ser = V2DeflateSerializer::new();
        {
            let mut log = IntervalLogWriterBuilder::new()
                .add_comment("[test]")
                .begin_log_with(&mut out, &mut ser)
                .unwrap();
            for i in 0..3u64 {
                let mut a = new_hist();
                a.record_n(10_000 + i, 5).unwrap();
                let mut b = new_hist();
                b.record(99_000_000).unwrap();
                let at = std::time::Duration::from_secs(i);
                let len = std::time::Duration::from_secs(1);
                log.write_histogram(&a, at, len, Tag::new("wake")).unwrap();
                log.write_histogram(&b, at, len, Tag::new("compute"))
                    .unwrap();
            }
        }
        let (h, n) = parse_hlog(&out, "wake").unwrap();
        assert_eq!((n, h.len()), (3, 15));
        assert!(h.equivalent(h.max(), 10_002));
        let (c, n) = parse_hlog(&out, "compute").unwrap();
        assert_eq!((n, c.len()), (3, 3));
        assert_eq!(parse_hlog(&out, "nope").unwrap().1, 0);
    }

    #[test]
    fn cyclictest_histogram_with_overflows() {
        let text = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000000 000000\n000011 000002\n000030 000007\n\
                    # Total: 000000009\n# Min Latencies: 00011\n# Avg Latencies: 00048\n# Max Latencies: 02376\n\
                    # Histogram Overflows: 00001\n# Histogram Overflow at cycle number:\n# Thread 0: 00582\n";
        let c = parse_cyclictest(text).unwrap();
        assert_eq!(c.hist.len(), 10);
        assert_eq!(c.overflows, 1);
        assert!(c.hist.equivalent(c.hist.value_at_quantile(0.1), 11_500));
        assert!(c.hist.equivalent(c.hist.value_at_quantile(0.5), 30_500));
        assert!(c.hist.equivalent(c.hist.max(), 2_376_000));
        assert!(parse_cyclictest("T: 0 ( 1) P:80 I:1000 C: 10 Min: 1\n").is_err());
    }

    #[test]
    fn curve_ends_at_the_max() {
        let mut h = new_hist();
        for v in [10_000u64, 20_000, 30_000, 1_000_000] {
            h.record_n(v, 250).unwrap();
        }
        let c = percentile_curve(&h);
        let last = *c.last().unwrap();
        assert!((last.0 - 1000.0).abs() < 1e-9, "{last:?}");
        assert!((last.1 - 1000.0).abs() < 1.0);
        assert!(c.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
    }
}
