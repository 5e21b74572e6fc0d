//! The trajectory subscription, off the loop thread.
//!
//! A receiver thread ([`run_receiver`]) owns the `omm/<robot>/trajectory`
//! subscriber. It sleeps on the service's event, takes each message of the
//! trusted sender ([`omm_shared::trust::PeerGate`]: samples of any other
//! publisher are dropped and counted), runs the checks that do not depend
//! on the loop's time ([`crate::trajectory::static_check`]: point count,
//! finiteness, times, envelope, rates) and hands the message with its
//! verdict to the loop through an [`Inbox`]: a preallocated single-producer
//! single-consumer ring of [`qos::TRAJECTORY_SUBSCRIBER_BUFFER`] slots — a
//! copy, no allocation, no lock, no syscall on the loop's side. The loop
//! does only what needs its time (past points, the splice, the jump check).
//!
//! Why: in iceoryx2 0.9.3 a subscriber sets up the connection to a new
//! publisher inside the next `receive()`, and that allocates (a sender that
//! attaches made the loop allocate 37 times in one `omm trajectory send`,
//! issue 24). On this thread, senders that attach and leave make *it*
//! allocate, never the loop.

use crate::trajectory::TrajLimits;
use omm_shared::abi::{qos, trajectory_service, Trajectory};
use omm_shared::ipc::{self, Channel, IpcError};
use omm_shared::trust::PeerGate;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Slots of the ring: a burst of this many messages is seen whole.
pub const INBOX_SLOTS: usize = qos::TRAJECTORY_SUBSCRIBER_BUFFER;

/// One message and the receiver thread's verdict (0 = passed its checks,
/// else the `TRAJ_REFUSED_*` code).
#[derive(Debug, Clone, Copy)]
pub struct Delivered {
    /// The message.
    pub msg: Trajectory,
    /// 0, or the `TRAJ_REFUSED_*` code of the receiver thread's checks.
    pub verdict: u32,
}

/// A single-producer (the receiver thread) single-consumer (the loop)
/// ring of [`INBOX_SLOTS`] messages, preallocated.
pub struct Inbox {
    slots: Box<[UnsafeCell<Delivered>]>,
    /// Messages written (only the producer stores it).
    head: AtomicU64,
    /// Messages taken (only the consumer stores it).
    tail: AtomicU64,
    closed: AtomicBool,
    foreign: AtomicU64,
    received: AtomicU64,
}

// SAFETY: slot `i` is written by the producer only while `head − tail <
// INBOX_SLOTS` says the consumer is not reading it, and read by the consumer
// only after the producer's Release store of `head` made it visible; the
// indices are atomics.
unsafe impl Sync for Inbox {}

impl std::fmt::Debug for Inbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbox")
            .field("head", &self.head.load(Ordering::Relaxed))
            .field("tail", &self.tail.load(Ordering::Relaxed))
            .finish()
    }
}

impl Default for Inbox {
    fn default() -> Self {
        Self::new()
    }
}

impl Inbox {
    /// An empty ring. Not real-time safe (allocates the slots).
    pub fn new() -> Self {
        let empty = Delivered {
            msg: Trajectory::zeroed(),
            verdict: 0,
        };
        Self {
            slots: (0..INBOX_SLOTS).map(|_| UnsafeCell::new(empty)).collect(),
            head: AtomicU64::new(0),
            tail: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            foreign: AtomicU64::new(0),
            received: AtomicU64::new(0),
        }
    }

    /// True when the ring has room for one more message (producer side).
    pub fn has_room(&self) -> bool {
        let h = self.head.load(Ordering::Relaxed);
        let t = self.tail.load(Ordering::Acquire);
        h - t < INBOX_SLOTS as u64
    }

    /// Appends `d`; false (nothing written) when full. Producer only.
    pub fn push(&self, d: &Delivered) -> bool {
        if !self.has_room() {
            return false;
        }
        let h = self.head.load(Ordering::Relaxed);
        // SAFETY: the slot is not readable by the consumer until `head` moves
        // past it, and the ring is not full (see `unsafe impl Sync`).
        unsafe { *self.slots[(h % INBOX_SLOTS as u64) as usize].get() = *d };
        self.head.store(h + 1, Ordering::Release);
        true
    }

    /// The oldest message not yet taken. Consumer only.
    ///
    /// Real-time safe: one copy, no allocation, no lock.
    #[inline]
    pub fn pop(&self) -> Option<Delivered> {
        let t = self.tail.load(Ordering::Relaxed);
        let h = self.head.load(Ordering::Acquire);
        if t == h {
            return None;
        }
        // SAFETY: `t < head`: the producer finished this slot (Acquire above)
        // and does not touch it again until `tail` moves past it.
        let d = unsafe { *self.slots[(t % INBOX_SLOTS as u64) as usize].get() };
        self.tail.store(t + 1, Ordering::Release);
        Some(d)
    }

    /// Asks the receiver thread to return.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
    }

    /// True once [`Inbox::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }

    /// Messages of a publisher other than the trusted sender, dropped.
    pub fn foreign(&self) -> u64 {
        self.foreign.load(Ordering::Relaxed)
    }

    /// Messages of the trusted sender handed to the loop.
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }
}

/// What the receiver thread did, for `summary.json`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReceiverStats {
    /// Messages handed to the loop.
    pub received: u64,
    /// Messages of a publisher other than the trusted sender, dropped.
    pub foreign: u64,
    /// Times a new sender replaced the previous one.
    pub sender_changes: u64,
}

/// Opens `omm/<robot>/trajectory` on its own node, reports the outcome
/// through `ready`, then hands every message of the trusted sender to
/// `inbox` until it is closed. Runs on its own (non-real-time) thread.
pub fn run_receiver(
    inbox: Arc<Inbox>,
    robot: &str,
    limits: TrajLimits,
    ready: impl FnOnce(Result<(), IpcError>),
) -> ReceiverStats {
    let opened = (|| {
        let cfg = ipc::config()?;
        let node = ipc::create_node("omm-controller-trajectory", &cfg)?;
        let ch = Channel::<Trajectory>::open_trajectory(&node, &trajectory_service(robot))?;
        let rx = ch.receiver()?;
        Ok((node, ch, rx))
    })();
    let (_node, _ch, rx) = match opened {
        Ok(x) => {
            ready(Ok(()));
            x
        }
        Err(e) => {
            ready(Err(e));
            return ReceiverStats::default();
        }
    };
    // A trajectory is one message: any gap between two foreign messages counts as one episode.
    let mut gate = PeerGate::new(u64::MAX);
    let mut stats = ReceiverStats::default();
    while !inbox.is_closed() {
        if !inbox.has_room() {
            // The loop takes at most a ring's worth per cycle; wait for it.
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        let got = rx.next_gated(&mut gate, ipc::monotonic_ns(), |_| true);
        inbox.foreign.store(gate.foreign(), Ordering::Relaxed);
        stats.foreign = gate.foreign();
        stats.sender_changes = gate.rearms();
        match got {
            Some(msg) => {
                let verdict = crate::trajectory::static_check(&limits, &msg)
                    .err()
                    .unwrap_or(0);
                inbox.push(&Delivered { msg, verdict });
                stats.received += 1;
                inbox.received.store(stats.received, Ordering::Relaxed);
            }
            None => {
                rx.wait(Duration::from_millis(20));
            }
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_keeps_order_and_refuses_when_full() {
        let inbox = Inbox::new();
        assert!(inbox.pop().is_none());
        for k in 1..=INBOX_SLOTS as u64 {
            let mut msg = Trajectory::zeroed();
            msg.seq = k;
            assert!(inbox.push(&Delivered { msg, verdict: 0 }));
        }
        let mut msg = Trajectory::zeroed();
        msg.seq = 99;
        assert!(!inbox.push(&Delivered { msg, verdict: 0 }), "full");
        for k in 1..=INBOX_SLOTS as u64 {
            assert_eq!(inbox.pop().unwrap().msg.seq, k);
        }
        assert!(inbox.pop().is_none());
        assert!(inbox.push(&Delivered { msg, verdict: 3 }));
        let d = inbox.pop().unwrap();
        assert_eq!((d.msg.seq, d.verdict), (99, 3));
    }

    #[test]
    fn a_producer_thread_and_a_consumer_see_every_message_once_in_order() {
        let inbox = Arc::new(Inbox::new());
        let p = Arc::clone(&inbox);
        let n = 5_000u64;
        let t = std::thread::spawn(move || {
            let mut k = 1;
            while k <= n {
                let mut msg = Trajectory::zeroed();
                msg.seq = k;
                msg.q[0] = [k as f64; 6];
                if p.push(&Delivered { msg, verdict: 0 }) {
                    k += 1;
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        let mut want = 1;
        while want <= n {
            if let Some(d) = inbox.pop() {
                assert_eq!(d.msg.seq, want);
                assert_eq!(d.msg.q[0], [want as f64; 6], "never torn");
                want += 1;
            }
        }
        t.join().unwrap();
    }
}
