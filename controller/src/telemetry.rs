//! Telemetry off the loop thread.
//!
//! The loop leaves a [`ControllerStatus`] snapshot in a [`StatusSlot`] every
//! cycle: a single-slot sequence lock (one writer, any number of readers) of
//! 42 atomic words — a copy, no allocation, no lock, no syscall. A
//! non-real-time thread ([`run_publisher`]) reads the newest snapshot at a
//! configured rate (default 10 Hz) and publishes it on `omm/<robot>/status`.
//!
//! Why: in iceoryx2 0.9.3 a publisher sets up the connection to a new
//! subscriber inside the next send (the first send after a monitor attaches
//! allocates) and drops it when the subscriber leaves (which allocates too).
//! With the status publisher on its own thread, monitors that attach or leave
//! make *that* thread allocate, never the loop (`docs/monitor.md`).

use omm_shared::abi::{qos, status_service, ControllerStatus};
use omm_shared::ipc::{self, Channel, IpcError};
use std::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// 64-bit words in one [`ControllerStatus`].
const WORDS: usize = core::mem::size_of::<ControllerStatus>() / 8;

// The transmutes below need a layout without implicit padding that is a
// whole number of 8-byte words (every field is u64/f64, or u32 in pairs).
const _: () = assert!(core::mem::size_of::<ControllerStatus>() == WORDS * 8);
const _: () = assert!(core::mem::align_of::<ControllerStatus>() == 8);

/// A single-slot sequence lock holding the newest status snapshot.
///
/// One writer (the loop thread) and any number of readers. The writer never
/// waits; a reader retries while a write is in progress. Every word is an
/// atomic, so there is no data race even while a reader overlaps a write.
#[derive(Debug)]
pub struct StatusSlot {
    /// Even: stable; odd: a write is in progress. +2 per snapshot.
    version: AtomicU64,
    words: [AtomicU64; WORDS],
    closed: AtomicBool,
}

impl Default for StatusSlot {
    fn default() -> Self {
        Self::new()
    }
}

impl StatusSlot {
    /// An empty slot (version 0: no snapshot yet).
    pub fn new() -> Self {
        Self {
            version: AtomicU64::new(0),
            words: core::array::from_fn(|_| AtomicU64::new(0)),
            closed: AtomicBool::new(false),
        }
    }

    /// Leaves a snapshot. Only one thread may write. Real-time safe: 42
    /// relaxed stores and three on the version, no allocation, no lock.
    #[inline]
    pub fn write(&self, s: &ControllerStatus) {
        // SAFETY: ControllerStatus is repr(C), 8-aligned, WORDS * 8 bytes,
        // with explicit padding only (checked above): every byte is
        // initialised and the bytes form WORDS u64 words.
        let w: [u64; WORDS] = unsafe { core::mem::transmute_copy(s) };
        let v = self.version.load(Ordering::Relaxed);
        self.version.store(v.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (dst, x) in self.words.iter().zip(w) {
            dst.store(x, Ordering::Relaxed);
        }
        self.version.store(v.wrapping_add(2), Ordering::Release);
    }

    /// The newest complete snapshot and its version (0 = none yet). Never
    /// returns a torn snapshot.
    pub fn read(&self) -> (u64, ControllerStatus) {
        loop {
            let v1 = self.version.load(Ordering::Acquire);
            if v1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut w = [0u64; WORDS];
            for (dst, src) in w.iter_mut().zip(&self.words) {
                *dst = src.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            let v2 = self.version.load(Ordering::Relaxed);
            if v1 == v2 {
                // SAFETY: any bit pattern is a valid ControllerStatus (only
                // integer and float fields), same size and alignment checks.
                let s: ControllerStatus = unsafe { core::mem::transmute(w) };
                return (v1, s);
            }
        }
    }

    /// Marks the end of the run: the publisher sends the last snapshot and returns.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
    }

    /// True once [`StatusSlot::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }
}

/// What the publisher thread did, for `summary.json`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct PublisherStats {
    /// Status samples published.
    pub published: u64,
    /// Failed sends.
    pub send_errors: u64,
}

/// Sleeps `total` in slices of at most 20 ms, returning early once the slot is closed.
fn sleep_unless_closed(slot: &StatusSlot, total: Duration) {
    let slice = Duration::from_millis(20);
    let end = std::time::Instant::now() + total;
    loop {
        let now = std::time::Instant::now();
        if now >= end || slot.is_closed() {
            return;
        }
        std::thread::sleep((end - now).min(slice));
    }
}

/// The telemetry thread's body: opens its own iceoryx2 node and the
/// `omm/<robot>/status` publisher (iceoryx2 objects are not `Send`), calls
/// `ready` with the outcome, then publishes every new snapshot at `rate_hz`
/// until the slot is closed, and the last one after that.
///
/// Each published sample gets `seq` +1 per sample (the loop's snapshot
/// count is not the sample count); the other fields are the loop's, its
/// `stamp_ns` is the time of the cycle that left the snapshot.
pub fn run_publisher(
    slot: Arc<StatusSlot>,
    robot: &str,
    rate_hz: f64,
    ready: impl FnOnce(Result<(), IpcError>),
) -> PublisherStats {
    let opened = (|| {
        let cfg = ipc::config()?;
        let node = ipc::create_node("omm-controller-telemetry", &cfg)?;
        let ch =
            Channel::<ControllerStatus>::open(&node, &status_service(robot), qos::MAX_PUBLISHERS)?;
        let tx = ch.sender()?;
        Ok((node, ch, tx))
    })();
    let (_node, _ch, tx) = match opened {
        Ok(x) => {
            ready(Ok(()));
            x
        }
        Err(e) => {
            ready(Err(e));
            return PublisherStats::default();
        }
    };
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut stats = PublisherStats::default();
    let mut last_version = 0;
    let mut seq = 0;
    let mut next = std::time::Instant::now();
    loop {
        let closed = slot.is_closed();
        let (v, mut s) = slot.read();
        if v != 0 && v != last_version {
            last_version = v;
            seq += 1;
            s.seq = seq;
            if tx.send(&s).is_ok() {
                stats.published += 1;
            } else {
                stats.send_errors += 1;
            }
        }
        if closed {
            return stats;
        }
        next += period;
        let now = std::time::Instant::now();
        if next > now {
            sleep_unless_closed(&slot, next - now);
        } else {
            // Fell behind (e.g. the machine is loaded): no burst to catch up.
            next = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshots_round_trip_and_versions_advance() {
        let slot = StatusSlot::new();
        assert_eq!(slot.read().0, 0, "no snapshot yet");
        let mut s = ControllerStatus::zeroed();
        s.cycles = 7;
        s.error[5] = -0.25;
        s.hold_reason = 3;
        s.traj_pending = 9;
        slot.write(&s);
        let (v1, r) = slot.read();
        assert_eq!(r, s);
        assert!(v1 > 0 && v1 & 1 == 0);
        s.cycles = 8;
        slot.write(&s);
        let (v2, r) = slot.read();
        assert_eq!(r.cycles, 8);
        assert!(v2 > v1);
    }

    #[test]
    fn a_reader_never_sees_a_torn_snapshot() {
        // Every field of a snapshot carries the same value: a torn read
        // would mix two values.
        let slot = Arc::new(StatusSlot::new());
        let w = Arc::clone(&slot);
        let writer = std::thread::spawn(move || {
            for i in 1..=200_000u64 {
                let mut s = ControllerStatus::zeroed();
                s.seq = i;
                s.cycles = i;
                s.faults = i;
                s.traj_last_refused_seq = i;
                s.error = [i as f64; 6];
                w.write(&s);
            }
            w.close();
        });
        let mut last = 0;
        let mut reads = 0u64;
        while !slot.is_closed() || reads == 0 {
            let (_, s) = slot.read();
            assert_eq!(s.cycles, s.seq);
            assert_eq!(s.faults, s.seq);
            assert_eq!(s.traj_last_refused_seq, s.seq);
            assert!(s.error.iter().all(|e| *e == s.seq as f64));
            assert!(s.seq >= last, "snapshots never go back");
            last = s.seq;
            reads += 1;
        }
        writer.join().unwrap();
        assert_eq!(slot.read().1.cycles, 200_000);
    }
}
