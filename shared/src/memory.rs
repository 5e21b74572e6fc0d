//! Where a process's resident and locked memory goes, by owner, from
//! `/proc/self/smaps`: the flight recorder's rings, the iceoryx2 segments,
//! thread stacks, the heap, the program and its libraries.
//!
//! Each mapping of `/proc/<pid>/smaps` is given to one owner by its path
//! and shape:
//!
//! | owner | mappings |
//! |---|---|
//! | `recorder_ring` | files ending in `.ring` (the recorder's `MAP_SHARED` rings) |
//! | `iceoryx2` | files under `/dev/shm` or iceoryx2's `/tmp/iceoryx2` (the services' segments, this process's and the peers') |
//! | `stacks` | `[stack]` and the anonymous mappings right above a guard page (thread stacks) |
//! | `heap` | `[heap]` and glibc's per-thread arenas (a read-write mapping followed by its reserved, inaccessible rest) |
//! | `heap_reserve` | the inaccessible rest of those arenas (counts toward `VmLck` under `mlockall`, never resident) |
//! | `anonymous` | other anonymous mappings (large allocations made before `M_MMAP_MAX = 0`, e.g. histograms) |
//! | `program` | the executable, shared libraries, `[vdso]` and the other files |
//!
//! Not real-time safe: reads and parses a `/proc` file.

use serde::Serialize;
use std::collections::BTreeMap;

/// Resident, locked and mapped memory of one owner [KiB].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Owner {
    /// `Rss`: resident now.
    pub rss_kb: u64,
    /// `Locked`: locked (by `mlock`/`mlockall`).
    pub locked_kb: u64,
    /// `Size`: mapped.
    pub size_kb: u64,
    /// Mappings.
    pub mappings: u64,
}

/// The memory of this process by owner, with the totals of
/// `/proc/self/status` beside them.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct Breakdown {
    /// Owner name → its memory (see the module documentation).
    pub owners: BTreeMap<&'static str, Owner>,
    /// Sum of the owners' `Rss` [KiB] (≈ `VmRSS`).
    pub rss_kb: u64,
    /// Sum of the owners' `Locked` [KiB].
    pub locked_kb: u64,
    /// `VmLck` of `/proc/self/status` [KiB]: the kernel's count of locked
    /// pages, which includes locked mappings that are not resident (the
    /// arenas' reserves).
    pub vm_lck_kb: u64,
    /// `VmRSS` of `/proc/self/status` [KiB].
    pub vm_rss_kb: u64,
}

/// Owner names, in the order of the table in the module documentation.
pub const OWNERS: [&str; 7] = [
    "recorder_ring",
    "iceoryx2",
    "stacks",
    "heap",
    "heap_reserve",
    "anonymous",
    "program",
];

#[derive(Debug, Clone)]
struct Map {
    start: u64,
    end: u64,
    perms: String,
    path: String,
    rss: u64,
    locked: u64,
    size: u64,
}

fn parse_smaps(text: &str) -> Vec<Map> {
    let mut maps: Vec<Map> = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let Some(first) = it.next() else { continue };
        if let Some((a, b)) = first.split_once('-') {
            if let (Ok(start), Ok(end)) = (u64::from_str_radix(a, 16), u64::from_str_radix(b, 16)) {
                let perms = it.next().unwrap_or("").to_string();
                // offset, dev, inode, then the path (may contain spaces).
                let rest: Vec<&str> = it.skip(3).collect();
                maps.push(Map {
                    start,
                    end,
                    perms,
                    path: rest.join(" "),
                    rss: 0,
                    locked: 0,
                    size: (end - start) / 1024,
                });
                continue;
            }
        }
        let Some(m) = maps.last_mut() else { continue };
        let val = || {
            it.clone()
                .next()
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
        };
        match first {
            "Rss:" => m.rss = val(),
            "Locked:" => m.locked = val(),
            _ => {}
        }
    }
    maps
}

fn classify(maps: &[Map]) -> Vec<&'static str> {
    let mut out = Vec::with_capacity(maps.len());
    for (i, m) in maps.iter().enumerate() {
        let prev = i.checked_sub(1).map(|j| &maps[j]);
        let adjacent_prev = prev.filter(|p| p.end == m.start && p.path.is_empty());
        let owner = if m.path.ends_with(".ring") {
            "recorder_ring"
        } else if m.path.starts_with("/dev/shm/") || m.path.contains("/iceoryx2") {
            "iceoryx2"
        } else if m.path == "[stack]" {
            "stacks"
        } else if m.path == "[heap]" {
            "heap"
        } else if m.path.is_empty() {
            let inaccessible = m.perms.starts_with("---");
            if inaccessible {
                match adjacent_prev {
                    // The reserved rest of an arena: right after its
                    // read-write part.
                    Some(p) if p.perms.starts_with("rw") && out.get(i - 1) == Some(&"heap") => {
                        "heap_reserve"
                    }
                    _ => {
                        // A guard page below a stack, or a reserve whose
                        // arena has not touched any of it yet.
                        if m.size >= 1024 {
                            "heap_reserve"
                        } else {
                            "stacks"
                        }
                    }
                }
            } else {
                let next = maps
                    .get(i + 1)
                    .filter(|n| n.start == m.end && n.path.is_empty());
                match (adjacent_prev, next) {
                    // Thread stack: a read-write mapping right above its guard.
                    (Some(p), _) if p.perms.starts_with("---") && p.size < 1024 => "stacks",
                    // Arena: a read-write part followed by its reserve, both
                    // inside one 64 MiB-aligned block.
                    (_, Some(n))
                        if n.perms.starts_with("---") && (m.start >> 26) == ((n.end - 1) >> 26) =>
                    {
                        "heap"
                    }
                    _ => "anonymous",
                }
            }
        } else {
            "program"
        };
        out.push(owner);
    }
    out
}

fn status_field(text: &str, key: &str) -> u64 {
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// The breakdown of `smaps` (the text of `/proc/<pid>/smaps`) and
/// `status` (of `/proc/<pid>/status`).
pub fn breakdown_of(smaps: &str, status: &str) -> Breakdown {
    let maps = parse_smaps(smaps);
    let owners = classify(&maps);
    let mut b = Breakdown {
        vm_lck_kb: status_field(status, "VmLck:"),
        vm_rss_kb: status_field(status, "VmRSS:"),
        ..Breakdown::default()
    };
    for n in OWNERS {
        b.owners.insert(n, Owner::default());
    }
    for (m, o) in maps.iter().zip(owners) {
        let e = b.owners.entry(o).or_default();
        e.rss_kb += m.rss;
        e.locked_kb += m.locked;
        e.size_kb += m.size;
        e.mappings += 1;
        b.rss_kb += m.rss;
        b.locked_kb += m.locked;
    }
    b
}

/// This process's memory by owner (empty when `/proc` is unavailable).
/// Not real-time safe.
pub fn breakdown() -> Breakdown {
    let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap_or_default();
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    breakdown_of(&smaps, &status)
}

/// A text table of a breakdown [MiB], one owner per line. Not real-time safe.
pub fn table(b: &Breakdown) -> String {
    use std::fmt::Write as _;
    let mib = |kb: u64| kb as f64 / 1024.0;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<14} {:>10} {:>10} {:>10} {:>9}",
        "memory [MiB]", "resident", "locked", "mapped", "mappings"
    );
    for (n, o) in &b.owners {
        let _ = writeln!(
            out,
            "{n:<14} {:>10.1} {:>10.1} {:>10.1} {:>9}",
            mib(o.rss_kb),
            mib(o.locked_kb),
            mib(o.size_kb),
            o.mappings
        );
    }
    let _ = writeln!(
        out,
        "{:<14} {:>10.1} {:>10.1}   (VmRSS {:.1}, VmLck {:.1})",
        "total",
        mib(b.rss_kb),
        mib(b.locked_kb),
        mib(b.vm_rss_kb),
        mib(b.vm_lck_kb)
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMAPS: &str = "\
55d0a0000000-55d0a0100000 r-xp 00000000 08:01 123 /usr/bin/omm-controller
Size:               1024 kB
Rss:                 800 kB
Locked:              800 kB
55d0a1000000-55d0a1200000 rw-p 00000000 00:00 0 [heap]
Size:               2048 kB
Rss:                2048 kB
Locked:             2048 kB
7f0000000000-7f0000021000 rw-p 00000000 00:00 0
Size:                132 kB
Rss:                 132 kB
Locked:              132 kB
7f0000021000-7f0004000000 ---p 00000000 00:00 0
Size:              65404 kB
Rss:                   0 kB
Locked:                0 kB
7f1000000000-7f1000001000 ---p 00000000 00:00 0
Size:                  4 kB
Rss:                   0 kB
Locked:                0 kB
7f1000001000-7f1000201000 rw-p 00000000 00:00 0
Size:               2048 kB
Rss:                2048 kB
Locked:             2048 kB
7f2000000000-7f2000b80000 rw-s 00000000 08:01 9 /tmp/out/controller/record.ring
Size:              11776 kB
Rss:               11776 kB
Locked:            11776 kB
7f3000000000-7f3000010000 rw-s 00000000 00:19 7 /dev/shm/iox2_abc.data
Size:                 64 kB
Rss:                  64 kB
Locked:               64 kB
7f4000000000-7f4000036000 rw-p 00000000 00:00 0
Size:                216 kB
Rss:                 216 kB
Locked:              216 kB
7ffd00000000-7ffd00021000 rw-p 00000000 00:00 0 [stack]
Size:                132 kB
Rss:                  16 kB
Locked:               16 kB
";

    #[test]
    fn mappings_are_given_to_their_owners() {
        let b = breakdown_of(SMAPS, "VmRSS:\t 17200 kB\nVmLck:\t  82000 kB\n");
        let o = |n: &str| b.owners[n];
        assert_eq!(o("program").rss_kb, 800);
        assert_eq!(o("heap").rss_kb, 2048 + 132, "[heap] and the arena's part");
        assert_eq!(o("heap_reserve").size_kb, 65404);
        assert_eq!(o("stacks").rss_kb, 2048 + 16);
        assert_eq!(o("stacks").mappings, 3, "guard, thread stack, [stack]");
        assert_eq!(o("recorder_ring").locked_kb, 11776);
        assert_eq!(o("iceoryx2").rss_kb, 64);
        assert_eq!(o("anonymous").rss_kb, 216);
        assert_eq!(b.rss_kb, 800 + 2048 + 132 + 2048 + 11776 + 64 + 216 + 16);
        assert_eq!(b.vm_lck_kb, 82000);
        assert!(table(&b).contains("recorder_ring"));
    }

    #[test]
    fn this_process_has_a_program_and_a_heap() {
        let b = breakdown();
        assert!(b.owners["program"].rss_kb > 0, "{b:?}");
        assert!(b.rss_kb > 0);
    }
}
