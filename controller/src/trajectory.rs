//! The trajectory follower: the desired motion received as
//! `omm::Trajectory.v1` messages, sampled at the trajectory time of each
//! state, in the style of a joint-trajectory controller.
//!
//! * A message is checked whole when it arrives ([`Follower::offer`]):
//!   `n_points` in `1..=64` and known flag bits, finite values, strictly
//!   increasing `time_from_start_ns`, every position inside the envelope,
//!   every rate (the secant `Δq/Δt` between consecutive points and, when
//!   given, `qd`) within `max_rate`, not every point in the past. A refused
//!   message is counted by reason and changes nothing.
//! * An accepted message waits for its start time (at most
//!   [`MAX_PENDING`]; a new one supersedes those starting at or after its own
//!   start). At the splice instant — its start, or the current instant when
//!   the start is already past — the path is rebuilt from the desired state
//!   of the path in force at that instant (`q_d`, `q̇_d`, `q̈_d`), so the
//!   desired motion never jumps; points before the splice instant are
//!   dropped. A first point exactly at the splice instant replaces that
//!   state if it lies within `max_jump` of it (else the message is refused,
//!   `TRAJ_REFUSED_JUMP`); the secant rate from the splice state to the first
//!   point must be within `max_rate` too. Only a message that passes these
//!   last checks counts as accepted.
//! * Every segment is a quintic between two knots with given position,
//!   rate and acceleration at both ends, so `q_d`, `q̇_d` and `q̈_d` are
//!   continuous and each waypoint is passed exactly (the sample at a knot's
//!   time is the knot). Rates and accelerations come from the message when
//!   its flags say so; otherwise the rate at an interior point is the
//!   harmonic mean of the two adjacent secant rates (0 where they differ in
//!   sign, so a position-only path does not overshoot a turning point; a
//!   straight line at constant speed stays one) and the acceleration is 0.
//!   The last point's rate and acceleration are 0: after it the path holds
//!   it (`q̇_d = q̈_d = 0`).
//! * Before any message, the follower holds the pose it was armed with
//!   ([`Follower::hold_at`]).
//!
//! Real-time safe after [`Follower::new`]: every buffer is fixed size and
//! preallocated; `offer`, `advance` and `sample` allocate nothing, take no
//! lock and format nothing (checked in `tests/tests/no_alloc_update.rs`).

use omm_shared::abi::{
    Trajectory, TRAJ_FLAG_QD, TRAJ_FLAG_QDD, TRAJ_MAX_POINTS, TRAJ_REFUSAL_REASONS,
    TRAJ_REFUSED_ENVELOPE, TRAJ_REFUSED_JUMP, TRAJ_REFUSED_NON_FINITE, TRAJ_REFUSED_N_POINTS,
    TRAJ_REFUSED_PAST, TRAJ_REFUSED_QUEUE_FULL, TRAJ_REFUSED_RATE, TRAJ_REFUSED_TIMES,
};
use omm_shared::scenario::Desired;
use serde::Serialize;

/// Accepted messages that can wait for their start time (the subscriber buffer).
pub const MAX_PENDING: usize = 16;
/// Knots of a path: the splice state plus up to 64 points.
pub const KNOTS: usize = TRAJ_MAX_POINTS + 1;

/// The limits a message is checked against (from the controller config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajLimits {
    /// Lowest position of each axis [m, m, rad, rad, rad, rad].
    pub position_min: [f64; 6],
    /// Highest position of each axis [m, m, rad, rad, rad, rad].
    pub position_max: [f64; 6],
    /// Largest rate of each axis [m/s, rad/s].
    pub max_rate: [f64; 6],
    /// Largest distance of a first point at `time_from_start = 0` from the
    /// desired state [m, rad].
    pub max_jump: [f64; 6],
}

/// A piecewise-quintic path through `n` knots at absolute trajectory times.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Path {
    seq: u64,
    n: usize,
    t_ns: [u64; KNOTS],
    q: [[f64; 6]; KNOTS],
    v: [[f64; 6]; KNOTS],
    a: [[f64; 6]; KNOTS],
}

impl Path {
    const fn empty() -> Self {
        Self {
            seq: 0,
            n: 0,
            t_ns: [0; KNOTS],
            q: [[0.0; 6]; KNOTS],
            v: [[0.0; 6]; KNOTS],
            a: [[0.0; 6]; KNOTS],
        }
    }

    fn end_ns(&self) -> u64 {
        if self.n == 0 {
            0
        } else {
            self.t_ns[self.n - 1]
        }
    }

    /// The desired state at `t_ns`. Real-time safe.
    fn sample(&self, t_ns: u64) -> Desired {
        let mut d = Desired::default();
        if self.n == 0 {
            return d;
        }
        if t_ns <= self.t_ns[0] {
            d.q = self.q[0];
            d.qd = self.v[0];
            d.qdd = self.a[0];
            return d;
        }
        let last = self.n - 1;
        if t_ns >= self.t_ns[last] {
            d.q = self.q[last];
            return d;
        }
        // Segment k: t_ns[k] <= t < t_ns[k + 1] (binary search, n <= 65).
        let (mut lo, mut hi) = (0usize, last);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.t_ns[mid] <= t_ns {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let k = lo;
        let tau = (t_ns - self.t_ns[k]) as f64 * 1e-9;
        let h = (self.t_ns[k + 1] - self.t_ns[k]) as f64 * 1e-9;
        for i in 0..6 {
            let (p, v, a) = quintic(
                self.q[k][i],
                self.v[k][i],
                self.a[k][i],
                self.q[k + 1][i],
                self.v[k + 1][i],
                self.a[k + 1][i],
                h,
                tau,
            );
            d.q[i] = p;
            d.qd[i] = v;
            d.qdd[i] = a;
        }
        d
    }
}

/// The quintic with position, rate and acceleration `(p0, v0, a0)` at 0 and
/// `(p1, v1, a1)` at `h`, evaluated at `tau`: `(p, ṗ, p̈)`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn quintic(
    p0: f64,
    v0: f64,
    a0: f64,
    p1: f64,
    v1: f64,
    a1: f64,
    h: f64,
    tau: f64,
) -> (f64, f64, f64) {
    let dp = p1 - p0;
    let h2 = h * h;
    let h3 = h2 * h;
    let c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h2) / (2.0 * h3);
    let c4 =
        (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h2) / (2.0 * h3 * h);
    let c5 = (12.0 * dp - 6.0 * (v1 + v0) * h - (a0 - a1) * h2) / (2.0 * h3 * h2);
    let c2 = 0.5 * a0;
    let t = tau;
    let p = p0 + t * (v0 + t * (c2 + t * (c3 + t * (c4 + t * c5))));
    let v = v0 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)));
    let a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5));
    (p, v, a)
}

/// The rate at an interior position-only point: the harmonic mean of the
/// adjacent secant rates, 0 when they differ in sign or one is 0.
#[inline]
fn derived_rate(s_prev: f64, s_next: f64) -> f64 {
    if s_prev * s_next <= 0.0 {
        0.0
    } else {
        2.0 * s_prev * s_next / (s_prev + s_next)
    }
}

/// One accepted message waiting for its start time.
#[derive(Debug, Clone, Copy)]
struct Pending {
    start_ns: u64,
    msg: Trajectory,
}

/// Counters of the follower (for `ControllerStatus.v2` and the summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct TrajCounters {
    /// Messages accepted (spliced in).
    pub accepted: u64,
    /// Seq of the last accepted message, 0 = none.
    pub last_accepted_seq: u64,
    /// Seq of the last refused message, 0 = none.
    pub last_refused_seq: u64,
    /// `TRAJ_REFUSED_*` code of the last refusal, 0 = none.
    pub last_refusal: u32,
    /// Refused messages by reason (index `TRAJ_REFUSED_* − 1`).
    pub refused: [u64; TRAJ_REFUSAL_REASONS],
}

impl TrajCounters {
    /// Counts a refusal of `seq` for `reason`. Real-time safe.
    pub fn refuse(&mut self, seq: u64, reason: u32) {
        let i = (reason as usize).clamp(1, TRAJ_REFUSAL_REASONS) - 1;
        self.refused[i] += 1;
        self.last_refused_seq = seq;
        self.last_refusal = reason;
    }

    /// Total refusals.
    pub fn refused_total(&self) -> u64 {
        self.refused.iter().sum()
    }
}

/// Why a message was refused, in full: the `TRAJ_REFUSED_*` code (the
/// ABI's, in `ControllerStatus`) and what broke it — the point, the axis,
/// the value and the limit. `Copy` and fixed size: the loop keeps the last
/// one without allocating; [`std::fmt::Display`] words it (not real-time safe).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Refusal {
    /// `TRAJ_REFUSED_*`.
    pub code: u32,
    /// What was checked: `"position"`, `"rate qd"`, `"secant rate"`, ….
    pub what: &'static str,
    /// Index of the point in the message (0-based).
    pub point: u32,
    /// Axis index `0..6` (`x, y, theta_b, theta1, theta2, theta3`), or
    /// [`Refusal::NO_AXIS`].
    pub axis: u32,
    /// The offending value (SI units; seconds for times, the count for `n_points`).
    pub value: f64,
    /// The limit it broke (same unit).
    pub limit: f64,
    /// `time_from_start` of the point [s].
    pub t_s: f64,
}

/// Axis names in `q` order (as in `config/controller.toml`).
pub const AXIS_NAMES: [&str; 6] = ["x", "y", "theta_b", "theta1", "theta2", "theta3"];

impl Refusal {
    /// `axis` of a refusal that concerns no single axis.
    pub const NO_AXIS: u32 = u32::MAX;

    #[allow(clippy::too_many_arguments)]
    const fn new(
        code: u32,
        what: &'static str,
        point: usize,
        axis: u32,
        value: f64,
        limit: f64,
        t_ns: u64,
    ) -> Self {
        Self {
            code,
            what,
            point: point as u32,
            axis,
            value,
            limit,
            t_s: t_ns as f64 * 1e-9,
        }
    }
}

impl std::fmt::Display for Refusal {
    /// `point 3 (t = 1.500 s), axis theta2: secant rate 4.1 above the limit 3 (max_rate[5])`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = |axis: u32| if axis < 2 { "m" } else { "rad" };
        let axis = AXIS_NAMES.get(self.axis as usize).copied();
        match (self.code, axis) {
            (TRAJ_REFUSED_N_POINTS, _) => write!(
                f,
                "n_points = {} must be in 1..={} (with known flag bits only)",
                self.value, self.limit
            ),
            (TRAJ_REFUSED_TIMES, _) => write!(
                f,
                "point {}: time_from_start {:.6} s is not after point {}'s {:.6} s",
                self.point,
                self.value,
                self.point.saturating_sub(1),
                self.limit
            ),
            (TRAJ_REFUSED_PAST, _) => write!(
                f,
                "every point is in the past: the last (point {}) ends at trajectory time \
                 {:.3} s, before the controller's {:.3} s; start it later (a later start_time_ns)",
                self.point, self.value, self.limit
            ),
            (TRAJ_REFUSED_NON_FINITE, Some(name)) => write!(
                f,
                "point {} (t = {:.3} s), axis {name}: {} = {} is not finite",
                self.point, self.t_s, self.what, self.value
            ),
            (TRAJ_REFUSED_QUEUE_FULL, _) => {
                write!(f, "{} messages already wait for their start", self.limit)
            }
            (_, Some(name)) => {
                let (u, per) = (
                    unit(self.axis),
                    if self.what.contains("rate") { "/s" } else { "" },
                );
                write!(
                    f,
                    "point {} (t = {:.3} s), axis {name}: {} {:.6} {u}{per} {} {:.6} {u}{per} ({})",
                    self.point,
                    self.t_s,
                    self.what,
                    self.value,
                    if self.code == TRAJ_REFUSED_ENVELOPE && self.value < self.limit {
                        "below the limit"
                    } else {
                        "above the limit"
                    },
                    self.limit,
                    match self.code {
                        TRAJ_REFUSED_ENVELOPE if self.value < self.limit =>
                            format!("trajectory.position_min[{}]", self.axis),
                        TRAJ_REFUSED_ENVELOPE => format!("trajectory.position_max[{}]", self.axis),
                        TRAJ_REFUSED_RATE => format!("trajectory.max_rate[{}]", self.axis),
                        TRAJ_REFUSED_JUMP => format!(
                            "trajectory.max_jump[{}], from the desired state at the splice",
                            self.axis
                        ),
                        _ => String::new(),
                    }
                )
            }
            _ => write!(
                f,
                "{} (point {})",
                omm_shared::abi::refusal_reason_name(self.code),
                self.point
            ),
        }
    }
}

/// The receipt checks of a message at trajectory time `now_ns` against
/// `limits` (what [`Follower::offer`] checks): its absolute start on
/// success, the full [`Refusal`] otherwise. Real-time safe. The splice
/// checks (`max_jump`, the secant from the splice state) need the path in
/// force and are made when the message starts.
pub fn check_message(m: &Trajectory, l: &TrajLimits, now_ns: u64) -> Result<u64, Refusal> {
    let n = m.n_points as usize;
    if n == 0 || n > TRAJ_MAX_POINTS || m.flags & !(TRAJ_FLAG_QD | TRAJ_FLAG_QDD) != 0 {
        return Err(Refusal::new(
            TRAJ_REFUSED_N_POINTS,
            "n_points",
            0,
            Refusal::NO_AXIS,
            n as f64,
            TRAJ_MAX_POINTS as f64,
            0,
        ));
    }
    let has_qd = m.flags & TRAJ_FLAG_QD != 0;
    let has_qdd = m.flags & TRAJ_FLAG_QDD != 0;
    let t = |k: usize| m.time_from_start_ns[k];
    for k in 0..n {
        for i in 0..6 {
            for (what, v, on) in [
                ("position", m.q[k][i], true),
                ("rate qd", m.qd[k][i], has_qd),
                ("acceleration qdd", m.qdd[k][i], has_qdd),
            ] {
                if on && !v.is_finite() {
                    return Err(Refusal::new(
                        TRAJ_REFUSED_NON_FINITE,
                        what,
                        k,
                        i as u32,
                        v,
                        f64::MAX,
                        t(k),
                    ));
                }
            }
        }
    }
    for k in 1..n {
        if t(k) <= t(k - 1) {
            return Err(Refusal::new(
                TRAJ_REFUSED_TIMES,
                "time_from_start",
                k,
                Refusal::NO_AXIS,
                t(k) as f64 * 1e-9,
                t(k - 1) as f64 * 1e-9,
                t(k),
            ));
        }
    }
    for k in 0..n {
        for i in 0..6 {
            let q = m.q[k][i];
            if q < l.position_min[i] || q > l.position_max[i] {
                let lim = if q < l.position_min[i] {
                    l.position_min[i]
                } else {
                    l.position_max[i]
                };
                return Err(Refusal::new(
                    TRAJ_REFUSED_ENVELOPE,
                    "position",
                    k,
                    i as u32,
                    q,
                    lim,
                    t(k),
                ));
            }
            if has_qd && m.qd[k][i].abs() > l.max_rate[i] {
                return Err(Refusal::new(
                    TRAJ_REFUSED_RATE,
                    "|rate qd|",
                    k,
                    i as u32,
                    m.qd[k][i].abs(),
                    l.max_rate[i],
                    t(k),
                ));
            }
        }
    }
    for k in 1..n {
        let h = (t(k) - t(k - 1)) as f64 * 1e-9;
        for i in 0..6 {
            if (m.q[k][i] - m.q[k - 1][i]).abs() > l.max_rate[i] * h {
                return Err(Refusal::new(
                    TRAJ_REFUSED_RATE,
                    "secant rate from the point before",
                    k,
                    i as u32,
                    (m.q[k][i] - m.q[k - 1][i]).abs() / h,
                    l.max_rate[i],
                    t(k),
                ));
            }
        }
    }
    let start_ns = if m.start_time_ns == 0 {
        now_ns
    } else {
        m.start_time_ns
    };
    let end_ns = start_ns.saturating_add(t(n - 1));
    if end_ns < now_ns {
        return Err(Refusal::new(
            TRAJ_REFUSED_PAST,
            "end",
            n - 1,
            Refusal::NO_AXIS,
            end_ns as f64 * 1e-9,
            now_ns as f64 * 1e-9,
            t(n - 1),
        ));
    }
    Ok(start_ns)
}

/// The trajectory follower: the path in force, the messages waiting for
/// their start, and the counters.
#[derive(Debug, Clone)]
pub struct Follower {
    limits: TrajLimits,
    path: Path,
    scratch: Path,
    pending: Box<[Pending; MAX_PENDING]>,
    n_pending: usize,
    armed: bool,
    last_ns: u64,
    first_splice_ns: Option<u64>,
    counters: TrajCounters,
    last_refusal: Refusal,
}

impl Follower {
    /// Preallocates every buffer. Not real-time safe (allocates once).
    pub fn new(limits: TrajLimits) -> Self {
        let pending = Box::new(
            [Pending {
                start_ns: 0,
                msg: Trajectory::zeroed(),
            }; MAX_PENDING],
        );
        Self {
            limits,
            path: Path::empty(),
            scratch: Path::empty(),
            pending,
            n_pending: 0,
            armed: false,
            last_ns: 0,
            first_splice_ns: None,
            counters: TrajCounters::default(),
            last_refusal: Refusal::default(),
        }
    }

    /// The limits messages are checked against.
    pub fn limits(&self) -> &TrajLimits {
        &self.limits
    }

    /// True once [`Follower::hold_at`] was called.
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// Holds `q` from trajectory time `t_ns` on (the pose measured when the
    /// controller first armed). Real-time safe.
    pub fn hold_at(&mut self, q: &[f64; 6], t_ns: u64) {
        self.path = Path::empty();
        self.path.n = 1;
        self.path.t_ns[0] = t_ns;
        self.path.q[0] = *q;
        self.armed = true;
        self.last_ns = t_ns;
    }

    /// Counters so far.
    pub fn counters(&self) -> &TrajCounters {
        &self.counters
    }

    /// The last refusal in full (point, axis, value, limit); code 0 = none.
    pub fn last_refusal(&self) -> &Refusal {
        &self.last_refusal
    }

    /// Counts a refusal decided outside the follower (e.g. the controller
    /// follows its scenario). Real-time safe.
    pub fn refuse(&mut self, seq: u64, reason: u32) {
        self.counters.refuse(seq, reason);
        self.last_refusal = Refusal::new(reason, "", 0, Refusal::NO_AXIS, 0.0, 0.0, 0);
    }

    /// Seq of the message in force, 0 = none (holding the armed pose).
    pub fn active_seq(&self) -> u64 {
        self.path.seq
    }

    /// Trajectory time left until the last point at `now_ns` [ns].
    pub fn time_left_ns(&self, now_ns: u64) -> u64 {
        self.path.end_ns().saturating_sub(now_ns)
    }

    /// Trajectory time [ns] of the first splice, `None` before any.
    pub fn first_splice_ns(&self) -> Option<u64> {
        self.first_splice_ns
    }

    /// Accepted messages waiting for their start.
    pub fn pending(&self) -> usize {
        self.n_pending
    }

    /// Checks a received message at trajectory time `now_ns` and queues it
    /// for its start; `Err(TRAJ_REFUSED_*)` (counted) when refused, and
    /// then nothing changes. Real-time safe.
    pub fn offer(&mut self, msg: &Trajectory, now_ns: u64) -> Result<(), u32> {
        match self.check(msg, now_ns) {
            Ok(start_ns) => {
                // A new message supersedes those starting at or after its start.
                let mut k = 0;
                while k < self.n_pending {
                    if self.pending[k].start_ns >= start_ns {
                        self.remove_pending(k);
                    } else {
                        k += 1;
                    }
                }
                if self.n_pending == MAX_PENDING {
                    self.counters.refuse(msg.seq, TRAJ_REFUSED_QUEUE_FULL);
                    self.last_refusal = Refusal::new(
                        TRAJ_REFUSED_QUEUE_FULL,
                        "queue",
                        0,
                        Refusal::NO_AXIS,
                        MAX_PENDING as f64,
                        MAX_PENDING as f64,
                        0,
                    );
                    return Err(TRAJ_REFUSED_QUEUE_FULL);
                }
                self.pending[self.n_pending] = Pending {
                    start_ns,
                    msg: *msg,
                };
                self.n_pending += 1;
                Ok(())
            }
            Err(r) => {
                self.counters.refuse(msg.seq, r.code);
                self.last_refusal = r;
                Err(r.code)
            }
        }
    }

    fn remove_pending(&mut self, k: usize) {
        for j in k..self.n_pending - 1 {
            self.pending[j] = self.pending[j + 1];
        }
        self.n_pending -= 1;
    }

    /// The receipt checks ([`check_message`]); the absolute start time on success.
    fn check(&self, m: &Trajectory, now_ns: u64) -> Result<u64, Refusal> {
        check_message(m, &self.limits, now_ns)
    }

    /// Splices in every waiting message whose start is due at trajectory
    /// time `now_ns`. Real-time safe.
    pub fn advance(&mut self, now_ns: u64) {
        if !self.armed {
            return;
        }
        loop {
            // The earliest due message.
            let mut best: Option<usize> = None;
            for k in 0..self.n_pending {
                let s = self.pending[k].start_ns;
                if s <= now_ns && best.is_none_or(|b| s < self.pending[b].start_ns) {
                    best = Some(k);
                }
            }
            let Some(k) = best else { break };
            let p = self.pending[k];
            self.remove_pending(k);
            // Splice at the start when the path in force has not been used
            // past it, else now (a start already past).
            let at = if p.start_ns >= self.last_ns {
                p.start_ns
            } else {
                now_ns
            };
            match self.build(&p.msg, p.start_ns, at) {
                Ok(()) => {
                    core::mem::swap(&mut self.path, &mut self.scratch);
                    self.first_splice_ns.get_or_insert(at);
                    self.counters.accepted += 1;
                    self.counters.last_accepted_seq = p.msg.seq;
                }
                Err(r) => {
                    self.counters.refuse(p.msg.seq, r.code);
                    self.last_refusal = r;
                }
            }
        }
        self.last_ns = self.last_ns.max(now_ns);
    }

    /// Builds the path of `m` (absolute start `start_ns`) spliced at `at`
    /// into `scratch`; the path in force is untouched. Real-time safe.
    fn build(&mut self, m: &Trajectory, start_ns: u64, at: u64) -> Result<(), Refusal> {
        let n = m.n_points as usize;
        let has_qd = m.flags & TRAJ_FLAG_QD != 0;
        let has_qdd = m.flags & TRAJ_FLAG_QDD != 0;
        let splice = self.path.sample(at);
        let abs = |k: usize| start_ns.saturating_add(m.time_from_start_ns[k]);
        let first = (0..n).find(|&k| abs(k) >= at);
        let Some(first) = first else {
            return Err(Refusal::new(
                TRAJ_REFUSED_PAST,
                "end",
                n - 1,
                Refusal::NO_AXIS,
                abs(n - 1) as f64 * 1e-9,
                at as f64 * 1e-9,
                m.time_from_start_ns[n - 1],
            ));
        };
        let l = self.limits;
        let s = &mut self.scratch;
        s.seq = m.seq;
        s.t_ns[0] = at;
        s.q[0] = splice.q;
        s.v[0] = splice.qd;
        s.a[0] = splice.qdd;
        let mut j = 0usize;
        let mut from = first;
        if abs(first) == at {
            for i in 0..6 {
                if (m.q[first][i] - splice.q[i]).abs() > l.max_jump[i] {
                    return Err(Refusal::new(
                        TRAJ_REFUSED_JUMP,
                        "jump",
                        first,
                        i as u32,
                        (m.q[first][i] - splice.q[i]).abs(),
                        l.max_jump[i],
                        m.time_from_start_ns[first],
                    ));
                }
            }
            s.q[0] = m.q[first];
            if has_qd {
                s.v[0] = m.qd[first];
            }
            if has_qdd {
                s.a[0] = m.qdd[first];
            }
            from = first + 1;
        }
        for k in from..n {
            j += 1;
            s.t_ns[j] = abs(k);
            s.q[j] = m.q[k];
            s.v[j] = if has_qd { m.qd[k] } else { [0.0; 6] };
            s.a[j] = if has_qdd { m.qdd[k] } else { [0.0; 6] };
        }
        s.n = j + 1;
        // The secant from the splice state to the first point.
        if s.n > 1 {
            let h = (s.t_ns[1] - s.t_ns[0]) as f64 * 1e-9;
            for i in 0..6 {
                if (s.q[1][i] - s.q[0][i]).abs() > l.max_rate[i] * h {
                    return Err(Refusal::new(
                        TRAJ_REFUSED_RATE,
                        "secant rate from the desired state at the splice",
                        from.min(n - 1),
                        i as u32,
                        (s.q[1][i] - s.q[0][i]).abs() / h,
                        l.max_rate[i],
                        m.time_from_start_ns[from.min(n - 1)],
                    ));
                }
            }
        }
        // Derived rates at the interior points (knot 0 keeps the splice state).
        if !has_qd {
            for k in 1..s.n.saturating_sub(1) {
                let h0 = (s.t_ns[k] - s.t_ns[k - 1]) as f64 * 1e-9;
                let h1 = (s.t_ns[k + 1] - s.t_ns[k]) as f64 * 1e-9;
                for i in 0..6 {
                    let s0 = (s.q[k][i] - s.q[k - 1][i]) / h0;
                    let s1 = (s.q[k + 1][i] - s.q[k][i]) / h1;
                    s.v[k][i] = derived_rate(s0, s1);
                }
            }
        }
        // The last point is held: rate and acceleration 0.
        let last = s.n - 1;
        if last > 0 {
            s.v[last] = [0.0; 6];
            s.a[last] = [0.0; 6];
        }
        Ok(())
    }

    /// The desired state at trajectory time `t_ns` (after [`Follower::advance`]).
    /// Real-time safe.
    pub fn sample(&self, t_ns: u64) -> Desired {
        self.path.sample(t_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const MS: u64 = 1_000_000;

    fn limits() -> TrajLimits {
        TrajLimits {
            position_min: [-100.0; 6],
            position_max: [100.0; 6],
            max_rate: [5.0; 6],
            max_jump: [0.05; 6],
        }
    }

    fn msg(seq: u64, start: u64, pts: &[(u64, [f64; 6])]) -> Trajectory {
        let mut m = Trajectory::zeroed();
        m.seq = seq;
        m.start_time_ns = start;
        m.n_points = pts.len() as u32;
        for (k, (t, q)) in pts.iter().enumerate() {
            m.time_from_start_ns[k] = *t;
            m.q[k] = *q;
        }
        m
    }

    fn armed() -> Follower {
        let mut f = Follower::new(limits());
        f.hold_at(&[0.0; 6], 10 * S);
        f
    }

    fn q(x: f64) -> [f64; 6] {
        [x, -x, 0.5 * x, x, 0.2 * x, -0.3 * x]
    }

    #[test]
    fn quintic_meets_its_boundary_conditions() {
        let (p, v, a) = quintic(1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 0.7, 0.0);
        assert_eq!((p, v, a), (1.0, 2.0, 3.0));
        let (p, v, a) = quintic(1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 0.7, 0.7);
        assert!((p - 4.0).abs() < 1e-12 && (v + 1.0).abs() < 1e-12 && (a - 0.5).abs() < 1e-10);
    }

    #[test]
    fn holds_the_armed_pose_then_passes_every_waypoint_and_holds_the_last() {
        let mut f = Follower::new(limits());
        f.hold_at(&q(0.1), 10 * S);
        assert_eq!(f.sample(11 * S).q, q(0.1));
        let pts = [
            (S, q(1.0)),
            (2 * S, q(2.0)),
            (3 * S, q(1.5)),
            (4 * S, q(3.0)),
        ];
        f.offer(&msg(1, 12 * S, &pts), 11 * S).unwrap();
        f.advance(11 * S);
        assert_eq!(f.active_seq(), 0, "waits for its start");
        assert_eq!(f.pending(), 1);
        let mut t = 11 * S;
        let mut prev = f.sample(t);
        while t < 17 * S {
            t += MS;
            f.advance(t);
            let d = f.sample(t);
            for i in 0..6 {
                assert!((d.q[i] - prev.q[i]).abs() < 0.01, "q jumps at {t}");
                assert!((d.qd[i] - prev.qd[i]).abs() < 0.05, "qd jumps at {t}");
            }
            prev = d;
            for (tp, qp) in &pts {
                if t == 12 * S + tp {
                    assert_eq!(d.q, *qp, "waypoint at {t}");
                }
            }
        }
        assert_eq!(f.active_seq(), 1);
        assert_eq!(f.counters().accepted, 1);
        let end = f.sample(20 * S);
        assert_eq!(end.q, q(3.0));
        assert_eq!(end.qd, [0.0; 6]);
        assert_eq!(end.qdd, [0.0; 6]);
        assert_eq!(f.time_left_ns(15 * S), S);
    }

    #[test]
    fn a_splice_mid_motion_keeps_position_rate_and_acceleration_continuous() {
        let mut f = armed();
        let pts = [(S, q(1.0)), (2 * S, q(2.0)), (3 * S, q(3.0))];
        f.offer(&msg(1, 0, &pts), 10 * S).unwrap();
        f.advance(10 * S);
        let splice = 11 * S + 300 * MS;
        let before = f.sample(splice);
        let pts2 = [(500 * MS, q(1.0)), (1500 * MS, q(-1.0))];
        f.offer(&msg(2, splice, &pts2), 11 * S).unwrap();
        let mut t = 11 * S;
        while t < splice - MS {
            t += MS;
            f.advance(t);
        }
        let a = f.sample(t);
        t += MS;
        f.advance(t);
        assert_eq!(f.active_seq(), 2);
        let at = f.sample(splice);
        for i in 0..6 {
            assert!((at.q[i] - before.q[i]).abs() < 1e-12);
            assert!((at.qd[i] - before.qd[i]).abs() < 1e-12);
            assert!((at.qdd[i] - before.qdd[i]).abs() < 1e-9);
            assert!((at.q[i] - a.q[i]).abs() < 0.01);
        }
        assert_ne!(before.qd, [0.0; 6], "spliced mid-motion");
        assert_eq!(f.sample(splice + 1500 * MS).q, q(-1.0));
    }

    #[test]
    fn a_start_already_past_splices_now_and_drops_past_points() {
        let mut f = armed();
        f.advance(12 * S);
        let pts = [(S, q(0.1)), (3 * S, q(0.5)), (4 * S, q(0.6))];
        // Start 10 s: the first point (11 s) is past at 12 s.
        f.offer(&msg(1, 10 * S, &pts), 12 * S).unwrap();
        f.advance(12 * S);
        assert_eq!(f.active_seq(), 1);
        assert_eq!(f.sample(12 * S).q, [0.0; 6], "no jump at the splice");
        assert_eq!(f.sample(13 * S).q, q(0.5));
    }

    #[test]
    fn each_refusal_is_counted_and_changes_nothing() {
        let mut f = armed();
        let good = [(S, q(0.5)), (2 * S, q(1.0))];
        let now = 10 * S;
        let cases: Vec<(Trajectory, u32)> = vec![
            (
                {
                    let mut m = msg(1, 0, &good);
                    m.n_points = 0;
                    m
                },
                TRAJ_REFUSED_N_POINTS,
            ),
            (
                {
                    let mut m = msg(2, 0, &good);
                    m.n_points = 65;
                    m
                },
                TRAJ_REFUSED_N_POINTS,
            ),
            (
                {
                    let mut m = msg(3, 0, &good);
                    m.q[1][4] = f64::NAN;
                    m
                },
                TRAJ_REFUSED_NON_FINITE,
            ),
            (
                msg(4, 0, &[(2 * S, q(0.5)), (2 * S, q(1.0))]),
                TRAJ_REFUSED_TIMES,
            ),
            (
                msg(5, 0, &[(S, q(0.5)), (2 * S, q(200.0))]),
                TRAJ_REFUSED_ENVELOPE,
            ),
            (
                msg(6, 0, &[(S, q(0.5)), (S + MS, q(1.0))]),
                TRAJ_REFUSED_RATE,
            ),
            (msg(7, S, &good), TRAJ_REFUSED_PAST),
        ];
        for (m, r) in &cases {
            assert_eq!(f.offer(m, now), Err(*r), "seq {}", m.seq);
            assert_eq!(f.counters().last_refused_seq, m.seq);
        }
        // Jump and splice-rate refusals happen at the splice.
        f.offer(&msg(8, 0, &[(0, q(1.0)), (S, q(1.0))]), now)
            .unwrap();
        f.offer(&msg(9, now + S, &[(10 * MS, q(1.0))]), now)
            .unwrap();
        f.advance(now + S);
        let c = f.counters();
        assert_eq!(c.refused[(TRAJ_REFUSED_JUMP - 1) as usize], 1);
        assert_eq!(c.refused[(TRAJ_REFUSED_RATE - 1) as usize], 2);
        assert_eq!(c.refused[(TRAJ_REFUSED_N_POINTS - 1) as usize], 2);
        assert_eq!(c.refused_total(), 9);
        assert_eq!(c.accepted, 0);
        assert_eq!(f.active_seq(), 0);
        assert_eq!(f.sample(now + 5 * S).q, [0.0; 6], "still holding");
        // Within max_jump a first point at t = 0 is taken as is.
        f.offer(&msg(10, 0, &[(0, q(0.04)), (S, q(0.5))]), now + S)
            .unwrap();
        f.advance(now + S);
        assert_eq!(f.active_seq(), 10);
        assert_eq!(f.sample(now + S).q, q(0.04));
    }

    #[test]
    fn constant_speed_position_points_give_a_straight_line() {
        let mut f = armed();
        let pts: Vec<(u64, [f64; 6])> = (1..=5).map(|k| (k * S, q(0.5 * k as f64))).collect();
        f.offer(&msg(1, 0, &pts), 10 * S).unwrap();
        f.advance(10 * S);
        // Interior rate = secant rate.
        let d = f.sample(12 * S + 500 * MS);
        assert!((d.qd[0] - 0.5).abs() < 1e-9, "{:?}", d.qd);
        assert!((d.q[0] - 1.25).abs() < 1e-9);
    }
}
