//! One trusted peer per inbound service (`docs/safety.md`, "One trusted
//! peer"; `docs/abi.md`, "Publishers per service").
//!
//! iceoryx2 names the publisher of every sample it delivers (the
//! subscriber's connection to that publisher, `Sample::origin()`). A
//! [`PeerGate`] arms on the first sample its owner accepts and from then on
//! admits only that publisher:
//!
//! * a sample of the armed publisher is [`Admit::Trusted`];
//! * a sample of another publisher while the service has more than one
//!   publisher is [`Admit::Foreign`]: the owner drops it unused, and it is
//!   counted ([`PeerGate::foreign`]);
//! * a sample of another publisher while the service has **at most one**
//!   publisher is the armed publisher's successor (the armed one has left:
//!   a restarted plant, controller or trajectory sender): the gate re-arms
//!   to it ([`Admit::Rearmed`], counted in [`PeerGate::rearms`]);
//! * before the first arming every sample is an [`Admit::Candidate`]; the
//!   owner checks it and calls [`PeerGate::arm`] with its publisher.
//!
//! Foreign samples **persist** ([`PeerGate::persisting`]) when they have
//! kept arriving, with no pause longer than the gate's window between two
//! of them, for at least the window (the controller uses its
//! `state_timeout`, 3 ms by default). One stray sample, or a burst shorter
//! than the window, is counted but does not persist; the episode ends after
//! a window without foreign samples.
//!
//! What the gate cannot do: once the armed publisher has gone, the next
//! single publisher is taken as its successor, whoever it is. Keeping the
//! domain closed (`omm tunnel --import` refuses a live robot's domain,
//! iceoryx2 file permissions, `docs/deploy.md`) is what stops that.
//!
//! Real-time safe: no allocation, no lock.

/// What to do with one received sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Not armed yet: check the sample, and [`PeerGate::arm`] on its publisher if good.
    Candidate,
    /// From the armed publisher.
    Trusted,
    /// From a new publisher that replaced the armed one (now armed to it).
    Rearmed,
    /// From another publisher beside the armed one: drop it.
    Foreign,
}

/// The trusted publisher of one inbound service, and what others sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerGate {
    armed: Option<u128>,
    foreign: u64,
    rearms: u64,
    window_ns: u64,
    episode_start_ns: u64,
    last_foreign_ns: Option<u64>,
}

impl PeerGate {
    /// An unarmed gate; foreign samples persist after `window_ns`.
    pub const fn new(window_ns: u64) -> Self {
        Self {
            armed: None,
            foreign: 0,
            rearms: 0,
            window_ns,
            episode_start_ns: 0,
            last_foreign_ns: None,
        }
    }

    /// Classifies a sample of publisher `origin` received at `now_ns`,
    /// with `publishers_now` publishers on the service. Real-time safe.
    #[inline]
    pub fn admit(&mut self, origin: u128, publishers_now: usize, now_ns: u64) -> Admit {
        match self.armed {
            None => Admit::Candidate,
            Some(a) if a == origin => Admit::Trusted,
            Some(_) if publishers_now <= 1 => {
                self.armed = Some(origin);
                self.rearms += 1;
                Admit::Rearmed
            }
            Some(_) => {
                self.foreign += 1;
                let new_episode = self
                    .last_foreign_ns
                    .is_none_or(|t| now_ns.saturating_sub(t) > self.window_ns);
                if new_episode {
                    self.episode_start_ns = now_ns;
                }
                self.last_foreign_ns = Some(now_ns);
                Admit::Foreign
            }
        }
    }

    /// Arms the gate on publisher `origin` (after its first good sample).
    #[inline]
    pub fn arm(&mut self, origin: u128) {
        self.armed = Some(origin);
    }

    /// True once armed.
    pub fn is_armed(&self) -> bool {
        self.armed.is_some()
    }

    /// The armed publisher's iceoryx2 id, if armed.
    pub fn armed_publisher(&self) -> Option<u128> {
        self.armed
    }

    /// Samples dropped as foreign so far.
    pub fn foreign(&self) -> u64 {
        self.foreign
    }

    /// Times the gate re-armed to a successor publisher.
    pub fn rearms(&self) -> u64 {
        self.rearms
    }

    /// True while foreign samples persist at `now_ns` (see the module
    /// documentation). Real-time safe.
    #[inline]
    pub fn persisting(&self, now_ns: u64) -> bool {
        match self.last_foreign_ns {
            None => false,
            Some(last) => {
                now_ns.saturating_sub(last) <= self.window_ns
                    && last.saturating_sub(self.episode_start_ns) >= self.window_ns
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn arms_then_admits_only_its_publisher_and_counts_the_rest() {
        let mut g = PeerGate::new(3 * MS);
        assert_eq!(g.admit(7, 1, 0), Admit::Candidate);
        g.arm(7);
        assert_eq!(g.admit(7, 2, MS), Admit::Trusted);
        assert_eq!(g.admit(9, 2, MS), Admit::Foreign);
        assert_eq!(g.admit(7, 2, 2 * MS), Admit::Trusted);
        assert_eq!(g.foreign(), 1);
        assert_eq!(g.armed_publisher(), Some(7));
    }

    #[test]
    fn a_successor_is_armed_only_when_it_is_alone() {
        let mut g = PeerGate::new(3 * MS);
        g.arm(7);
        // Two publishers: the newcomer is foreign, even after the armed one went quiet.
        assert_eq!(g.admit(8, 2, 10 * MS), Admit::Foreign);
        // The armed one has left: the newcomer is its successor.
        assert_eq!(g.admit(8, 1, 20 * MS), Admit::Rearmed);
        assert_eq!(g.admit(8, 1, 21 * MS), Admit::Trusted);
        assert_eq!(
            g.admit(7, 2, 22 * MS),
            Admit::Foreign,
            "the old one is now foreign"
        );
        assert_eq!(g.rearms(), 1);
    }

    #[test]
    fn foreign_samples_persist_only_after_the_window() {
        let mut g = PeerGate::new(3 * MS);
        g.arm(1);
        g.admit(2, 2, 100 * MS);
        assert!(!g.persisting(100 * MS), "one stray sample");
        assert!(!g.persisting(110 * MS));
        // One per ms from 200 ms: persists from 203 ms on.
        for k in 0..=2 {
            g.admit(2, 2, (200 + k) * MS);
            assert!(!g.persisting((200 + k) * MS), "{k}");
        }
        g.admit(2, 2, 203 * MS);
        assert!(g.persisting(203 * MS));
        assert!(g.persisting(206 * MS), "within a window of the last one");
        assert!(
            !g.persisting(206 * MS + 1),
            "a window without foreign samples ends it"
        );
        // A new episode starts from scratch.
        g.admit(2, 2, 300 * MS);
        assert!(!g.persisting(300 * MS));
        assert_eq!(g.foreign(), 6);
    }
}
