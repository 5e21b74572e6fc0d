//! The controller's safety logic (`docs/safety.md`) as a pure state
//! machine: no clock, no I/O; the loop passes the time and what it received.
//!
//! Per tick, [`Safety::tick`] decides **Run** or **Hold**:
//!
//! * no state received yet ⇒ Hold, [`HOLD_NO_STATE`];
//! * the newest state older than `state_timeout` (`now − stamp_ns`) ⇒
//!   Hold, [`HOLD_STALE`];
//! * its seq has not changed for `state_timeout` (measured on the
//!   controller's clock from when that seq first arrived) ⇒ Hold,
//!   [`HOLD_SEQ_STUCK`];
//! * a non-finite value ⇒ Hold, [`HOLD_NON_FINITE`]; a value beyond
//!   [`Limits`] ⇒ Hold, [`HOLD_OUT_OF_RANGE`];
//! * plant status e-stop or actuator fault ⇒ Hold, [`HOLD_PLANT_FAULT`];
//! * otherwise, after any Hold (and at start-up), Hold with
//!   [`HOLD_REARMING`] until `rearm_good_states` consecutive good *new*
//!   states have arrived; the N-th of them is answered with Run, and the
//!   verdict says `rearmed` so that the law can forget its filter history.
//!
//! * foreign samples on `omm/<robot>/state` persist
//!   ([`omm_shared::trust::PeerGate::persisting`], told by the loop) ⇒
//!   Hold, [`HOLD_FOREIGN`].
//!
//! Seq gaps (states skipped because newest wins) are counted, not treated as
//! faults; a seq that goes *down* is a restarted peer, not a gap, and so is
//! the first state of a new plant publisher ([`Safety::note_new_peer`]):
//! both count one `seq_reset` and no gap. The gap count saturates, it never
//! wraps. A transition Run → Hold counts as one fault. Nothing here ever fails.
//!
//! Real-time safe: no allocation, no lock.

use crate::config::Limits;
use omm_shared::abi::{
    PlantState, HOLD_FOREIGN, HOLD_NON_FINITE, HOLD_NO_STATE, HOLD_OUT_OF_RANGE, HOLD_PLANT_FAULT,
    HOLD_REARMING, HOLD_SEQ_STUCK, HOLD_STALE, STATUS_ACTUATOR_FAULT, STATUS_ESTOP,
};

/// Parameters of the safety logic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Staleness bound [ns] (age of the state, and time without a new seq).
    pub state_timeout_ns: u64,
    /// Consecutive good new states needed to (re-)arm; ≥ 1.
    pub rearm_good_states: u32,
    /// Plausibility limits.
    pub limits: Limits,
}

/// The decision of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// True: compute and publish a Run command. False: publish Hold.
    pub run: bool,
    /// `HOLD_*` bits (0 when `run`).
    pub hold_reason: u32,
    /// A new state arrived this tick (its seq differs from the previous one).
    pub fresh: bool,
    /// This tick leaves Hold: reset the law's history before using the state.
    pub rearmed: bool,
    /// This tick enters Hold from Run (counted as a fault).
    pub fault: bool,
}

/// Counters of the safety logic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafetyCounters {
    /// Ticks that decided Hold.
    pub hold_cycles: u64,
    /// Run → Hold transitions.
    pub faults: u64,
    /// States skipped (seq jumped by more than 1).
    pub seq_gaps: u64,
    /// New states received (distinct seqs).
    pub states: u64,
    /// Times the peer's seq went down, or a new peer was armed (restarts).
    pub seq_resets: u64,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Safety {
    cfg: SafetyConfig,
    last: Option<PlantState>,
    /// Controller time at which `last.seq` first arrived.
    last_seq_change_ns: u64,
    armed: bool,
    good_streak: u32,
    counters: SafetyCounters,
    /// The next state comes from a new publisher (a restarted plant).
    new_peer: bool,
}

/// `HOLD_*` bits of a state's content (finiteness, limits, plant status).
///
/// Real-time safe.
pub fn content_check(s: &PlantState, limits: &Limits) -> u32 {
    let mut bits = 0;
    if !s.is_finite() {
        bits |= HOLD_NON_FINITE;
    }
    // Comparisons with NaN are false, so NaN never reads as out of range.
    let over = |v: f64, lim: f64| v.abs() > lim;
    let mut out = over(s.q[0], limits.position_m) || over(s.q[1], limits.position_m);
    out |= s.q[2..].iter().any(|v| over(*v, limits.angle_rad));
    out |= over(s.qd[0], limits.linear_rate_m_s) || over(s.qd[1], limits.linear_rate_m_s);
    out |= s.qd[2..]
        .iter()
        .any(|v| over(*v, limits.angular_rate_rad_s));
    out |= s
        .wheel_rate
        .iter()
        .any(|v| over(*v, limits.wheel_rate_rad_s));
    if out {
        bits |= HOLD_OUT_OF_RANGE;
    }
    if s.status & (STATUS_ESTOP | STATUS_ACTUATOR_FAULT) != 0 {
        bits |= HOLD_PLANT_FAULT;
    }
    bits
}

impl Safety {
    /// Starts in Hold (no state yet).
    pub fn new(cfg: SafetyConfig) -> Self {
        Self {
            cfg: SafetyConfig {
                rearm_good_states: cfg.rearm_good_states.max(1),
                ..cfg
            },
            last: None,
            last_seq_change_ns: 0,
            armed: false,
            good_streak: 0,
            counters: SafetyCounters::default(),
            new_peer: false,
        }
    }

    /// The next state received comes from a new publisher (the trust gate
    /// re-armed to a restarted plant): it counts as a seq reset, never as
    /// a gap, whatever its seq. Real-time safe.
    pub fn note_new_peer(&mut self) {
        self.new_peer = true;
    }

    /// The configuration.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// The newest state received so far.
    pub fn last_state(&self) -> Option<&PlantState> {
        self.last.as_ref()
    }

    /// Seq of the newest state received (0 if none).
    pub fn last_seq(&self) -> u64 {
        self.last.map_or(0, |s| s.seq)
    }

    /// True while in Run.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The counters.
    pub fn counters(&self) -> &SafetyCounters {
        &self.counters
    }

    /// One tick at controller time `now_ns` with `received`, the newest
    /// sample taken this tick (if any).
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn tick(&mut self, now_ns: u64, received: Option<&PlantState>) -> Verdict {
        self.tick_with(now_ns, received, false)
    }

    /// [`Safety::tick`], told whether foreign samples on the state service
    /// persist now (then Hold, [`HOLD_FOREIGN`]).
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn tick_with(
        &mut self,
        now_ns: u64,
        received: Option<&PlantState>,
        foreign_persisting: bool,
    ) -> Verdict {
        let mut fresh = false;
        if let Some(s) = received {
            let prev = self.last.map(|p| p.seq);
            if self.new_peer && prev.is_some() {
                // A new publisher: a restart, whatever its seq says.
                self.new_peer = false;
                fresh = true;
                self.counters.states += 1;
                self.counters.seq_resets += 1;
                self.last_seq_change_ns = now_ns;
            } else if prev != Some(s.seq) {
                self.new_peer = false;
                fresh = true;
                self.counters.states += 1;
                match prev {
                    // `s.seq > p` first, so `s.seq - p - 1` cannot overflow
                    // (not even at `p = u64::MAX − 1`, nor wrap at `u64::MAX`);
                    // the sum saturates.
                    Some(p) if s.seq > p => {
                        self.counters.seq_gaps =
                            self.counters.seq_gaps.saturating_add(s.seq - p - 1)
                    }
                    Some(p) if s.seq < p => self.counters.seq_resets += 1,
                    _ => {}
                }
                self.last_seq_change_ns = now_ns;
            }
            self.last = Some(*s);
        }

        let mut reason = 0;
        if foreign_persisting {
            reason |= HOLD_FOREIGN;
        }
        match &self.last {
            None => reason |= HOLD_NO_STATE,
            Some(s) => {
                let timeout = self.cfg.state_timeout_ns;
                if now_ns.saturating_sub(s.stamp_ns) > timeout {
                    reason |= HOLD_STALE;
                }
                if now_ns.saturating_sub(self.last_seq_change_ns) > timeout {
                    reason |= HOLD_SEQ_STUCK;
                }
                reason |= content_check(s, &self.cfg.limits);
            }
        }

        let mut rearmed = false;
        if reason != 0 {
            self.good_streak = 0;
        } else if !self.armed {
            if fresh {
                self.good_streak = self.good_streak.saturating_add(1);
            }
            if self.good_streak >= self.cfg.rearm_good_states {
                self.armed = true;
                rearmed = true;
            } else {
                reason |= HOLD_REARMING;
            }
        }

        let run = reason == 0;
        let fault = self.armed && !run;
        if fault {
            self.counters.faults += 1;
        }
        if !run {
            self.armed = false;
            self.counters.hold_cycles += 1;
        }
        Verdict {
            run,
            hold_reason: reason,
            fresh,
            rearmed,
            fault,
        }
    }

    /// Forces Hold from outside (e.g. the law produced a non-finite
    /// command): counts a fault if armed and restarts the re-arm count.
    /// The caller has already counted the tick through [`Self::tick`]; this
    /// converts that tick into a Hold tick.
    ///
    /// Real-time safe.
    pub fn force_hold(&mut self) {
        if self.armed {
            self.counters.faults += 1;
            self.counters.hold_cycles += 1;
        }
        self.armed = false;
        self.good_streak = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn cfg() -> SafetyConfig {
        SafetyConfig {
            state_timeout_ns: 3 * MS,
            rearm_good_states: 3,
            limits: Limits::default(),
        }
    }

    fn state(seq: u64, stamp: u64) -> PlantState {
        let mut s = PlantState::zeroed();
        s.seq = seq;
        s.stamp_ns = stamp;
        s.sim_time_ns = seq * MS;
        s.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
        s
    }

    /// Feeds one new state per ms, returns the verdicts.
    fn feed(s: &mut Safety, seqs: std::ops::RangeInclusive<u64>) -> Vec<Verdict> {
        seqs.map(|k| s.tick(k * MS, Some(&state(k, k * MS))))
            .collect()
    }

    #[test]
    fn starts_in_hold_and_arms_after_n_good_states() {
        let mut s = Safety::new(cfg());
        let v = s.tick(0, None);
        assert!(!v.run && v.hold_reason == HOLD_NO_STATE);
        let v = feed(&mut s, 1..=4);
        assert!(!v[0].run && v[0].hold_reason == HOLD_REARMING);
        assert!(!v[1].run);
        assert!(
            v[2].run && v[2].rearmed && v[2].hold_reason == 0,
            "{:?}",
            v[2]
        );
        assert!(v[3].run && !v[3].rearmed);
        assert_eq!(s.counters().hold_cycles, 3);
        assert_eq!(s.counters().faults, 0, "start-up is not a fault");
    }

    #[test]
    fn nan_holds_counts_a_fault_and_needs_n_good_states_again() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        assert!(s.armed());
        let mut bad = state(6, 6 * MS);
        bad.qd[4] = f64::NAN;
        let v = s.tick(6 * MS, Some(&bad));
        assert!(!v.run && v.fault);
        assert_eq!(
            v.hold_reason, HOLD_NON_FINITE,
            "NaN is not also out of range"
        );
        // The same bad state again (no new seq): still Hold, no second fault.
        let v = s.tick(6 * MS + 500_000, Some(&bad));
        assert!(!v.run && !v.fault && !v.fresh);
        let v = feed(&mut s, 7..=9);
        assert!(!v[0].run && v[0].hold_reason == HOLD_REARMING);
        assert!(!v[1].run);
        assert!(v[2].run && v[2].rearmed);
        assert_eq!(s.counters().faults, 1);
        assert_eq!(s.counters().hold_cycles, 2 + 2 + 2); // start-up 2, NaN 2, re-arm 2
    }

    #[test]
    fn stale_and_stuck_states_hold_and_recover() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        // No new state: fine up to the timeout, then stale + stuck.
        assert!(s.tick(7 * MS, None).run);
        assert!(s.tick(8 * MS, None).run);
        let v = s.tick(8 * MS + 1, None);
        assert!(!v.run && v.fault);
        assert_eq!(v.hold_reason, HOLD_STALE | HOLD_SEQ_STUCK);
        // A peer re-publishing the same seq with fresh stamps is stuck, not stale.
        let mut s2 = Safety::new(cfg());
        feed(&mut s2, 1..=5);
        let v = s2.tick(9 * MS, Some(&state(5, 9 * MS)));
        assert_eq!(v.hold_reason, HOLD_SEQ_STUCK);
        // A state that was old on arrival is stale.
        let mut s3 = Safety::new(cfg());
        feed(&mut s3, 1..=5);
        let v = s3.tick(20 * MS, Some(&state(6, 10 * MS)));
        assert!(v.fresh && v.hold_reason == HOLD_STALE);
        // Resume: N good states re-arm.
        let v = feed(&mut s, 20..=22);
        assert!(!v[0].run && !v[1].run && v[2].run && v[2].rearmed);
    }

    #[test]
    fn seq_gaps_are_counted_not_faults_and_restarts_are_not_gaps() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        let v = s.tick(6 * MS, Some(&state(9, 6 * MS)));
        assert!(v.run, "a gap is not a fault");
        assert_eq!(s.counters().seq_gaps, 3);
        // Peer restarted: seq back to 1.
        let v = s.tick(7 * MS, Some(&state(1, 7 * MS)));
        assert!(v.run && v.fresh);
        assert_eq!(s.counters().seq_gaps, 3);
        assert_eq!(s.counters().seq_resets, 1);
        assert_eq!(s.counters().faults, 0);
    }

    #[test]
    fn seq_near_u64_max_neither_overflows_nor_counts_false_gaps() {
        let mut s = Safety::new(cfg());
        s.tick(1_000, Some(&state(u64::MAX - 2, 1_000)));
        s.tick(2_000, Some(&state(u64::MAX, 2_000)));
        assert_eq!(s.counters().seq_gaps, 1);
        // A peer that wraps (or restarts) after u64::MAX: a reset, no panic.
        s.tick(3_000, Some(&state(1, 3_000)));
        assert_eq!(s.counters().seq_resets, 1);
        assert_eq!(s.counters().seq_gaps, 1);
    }

    #[test]
    fn a_new_peer_is_a_reset_never_a_gap_and_gaps_saturate() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        // A new publisher whose seq happens to be far ahead: a reset, no gap.
        s.note_new_peer();
        let v = s.tick(6 * MS, Some(&state(u64::MAX - 1, 6 * MS)));
        assert!(v.fresh && v.run);
        assert_eq!(s.counters().seq_resets, 1);
        assert_eq!(s.counters().seq_gaps, 0);
        // ... and one whose seq equals the last one is still a new state.
        s.note_new_peer();
        let v = s.tick(7 * MS, Some(&state(u64::MAX - 1, 7 * MS)));
        assert!(v.fresh);
        assert_eq!(s.counters().seq_resets, 2);
        // Huge forward jumps add up without wrapping.
        let mut g = Safety::new(cfg());
        for (k, seq) in [1, u64::MAX / 2, 2, u64::MAX - 1, 3, u64::MAX]
            .iter()
            .enumerate()
        {
            g.tick(k as u64 * MS, Some(&state(*seq, k as u64 * MS)));
        }
        assert_eq!(g.counters().seq_gaps, u64::MAX, "saturated, not wrapped");
        assert_eq!(g.counters().seq_resets, 2);
    }

    #[test]
    fn persisting_foreign_samples_hold_and_good_states_rearm_after() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        let v = s.tick_with(6 * MS, Some(&state(6, 6 * MS)), true);
        assert!(!v.run && v.fault);
        assert_eq!(v.hold_reason, HOLD_FOREIGN);
        let v = s.tick_with(7 * MS, Some(&state(7, 7 * MS)), true);
        assert!(!v.run && !v.fault);
        let v: Vec<Verdict> = (8..=10)
            .map(|k| s.tick_with(k * MS, Some(&state(k, k * MS)), false))
            .collect();
        assert!(!v[0].run && v[0].hold_reason == HOLD_REARMING);
        assert!(v[2].run && v[2].rearmed);
        assert_eq!(s.counters().faults, 1);
    }

    #[test]
    fn out_of_range_and_plant_faults_hold() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        let mut far = state(6, 6 * MS);
        far.q[0] = 5000.0;
        assert_eq!(s.tick(6 * MS, Some(&far)).hold_reason, HOLD_OUT_OF_RANGE);
        let mut fast = state(7, 7 * MS);
        fast.wheel_rate[3] = -2e4;
        assert_eq!(s.tick(7 * MS, Some(&fast)).hold_reason, HOLD_OUT_OF_RANGE);
        let mut estop = state(8, 8 * MS);
        estop.status = STATUS_ESTOP;
        assert_eq!(s.tick(8 * MS, Some(&estop)).hold_reason, HOLD_PLANT_FAULT);
        let mut act = state(9, 9 * MS);
        act.status = STATUS_ACTUATOR_FAULT | omm_shared::abi::STATUS_SIMULATED;
        assert_eq!(s.tick(9 * MS, Some(&act)).hold_reason, HOLD_PLANT_FAULT);
        // Safe-state and simulated bits alone are not faults of the state.
        let mut ok = state(10, 10 * MS);
        ok.status = omm_shared::abi::STATUS_SAFE_STATE | omm_shared::abi::STATUS_SIMULATED;
        assert_eq!(content_check(&ok, &Limits::default()), 0);
        assert_eq!(s.counters().faults, 1, "one Run→Hold transition");
        let mut inf = state(11, 11 * MS);
        inf.wheel[0] = f64::INFINITY;
        assert_eq!(
            content_check(&inf, &Limits::default()),
            HOLD_NON_FINITE,
            "infinite wheel angle: non-finite (angles are not range-checked)"
        );
    }

    #[test]
    fn forced_hold_counts_once_and_rearms() {
        let mut s = Safety::new(cfg());
        feed(&mut s, 1..=5);
        s.force_hold();
        assert!(!s.armed());
        assert_eq!(s.counters().faults, 1);
        let v = feed(&mut s, 6..=8);
        assert!(!v[0].run && !v[1].run && v[2].run);
    }
}
