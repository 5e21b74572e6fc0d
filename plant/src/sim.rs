//! The simulated *actual* robot (TABLE I AV, unmodeled friction `Δ2`,
//! disturbance `d2`), the embedded default plant.
//!
//! # Model
//!
//! State: `q`, `q̇` (6 each) and the drive angles `ζ = [φ1, η1, φ2, η2, φ3, η3]`.
//!
//! * **Platform through its wheel servos.** The six wheel servos receive the
//!   commanded rates `u1`. The platform velocity they can realise without
//!   slip is the least-squares one, `v = J0⁺(β, η) u1` (eq. 4), evaluated at
//!   the current geometry. Two servo models:
//!   - `first_order` (default): `q̈1 = ω_s (J0⁺ u1 − q̇1)` per axis, with
//!     `ω_s = 2π · servo_bandwidth_hz` (default 20 Hz) — stiff velocity
//!     servos of finite bandwidth that absorb the arm's reaction;
//!   - `ideal`: at each new command `q̇1` jumps to `J0⁺ u1` and is held for
//!     the period; the arm receives the matching impulse
//!     (`M21 Δq̇1 + M22 Δq̇2 = 0`, finite arm torques).
//!
//!   The wheels roll without slipping: `ζ̇ = J0(β, η) q̇1` (eq. 1) is
//!   integrated for the rolling and steering angles and reported as the
//!   measured wheel rates.
//! * **Arm**, second row of eq. (12) with the actual parameters:
//!   `M22 q̈2 = τ2 − [C q̇]arm − G2 − Δ2(q̇2) − d2(t) − M21 q̈1`.
//! * Integration: classic RK4 with `substeps` steps inside each command hold
//!   (zero-order hold of the command over one period). One step per 1 ms
//!   period is the default. With `coulomb = "events"` (default) the arm's
//!   stick–slip switches are located inside the step and each piece is
//!   integrated on a smooth branch of `Δ2`; `"fixed_step"` evaluates
//!   `sgn(θ̇)` at every stage (the former scheme, bit for bit). The test
//!   `one_rk4_step_matches_a_fine_integration` compares one step with 256
//!   substeps (and `bench/tests/sim_paper.rs` does, for AHC and CTC).
//!
//! # Sensors and actuators (`[plant.sensors]`, `[plant.actuators]`)
//!
//! Ideal by default (the paper). After every period the plant samples:
//!
//! * arm joints and wheel angles through encoders of `counts_per_rev`: the
//!   reported angle is `floor(θ / step) · step`, `step = 2π / counts` (a
//!   counter's truncation);
//! * rates either ideal plus Gaussian noise, or (`rate = "difference"`) the
//!   backward difference of the last two reported angles over one period;
//! * the platform pose `[x, y, θb]` plus Gaussian noise, its rates plus
//!   Gaussian noise;
//! * a measurement delay of `delay_periods`: [`SimPlant::measure`] reports
//!   the sample taken that many periods ago (stamped with the current time,
//!   as a controller that does not know about the delay sees it).
//!
//! Commands pass through an actuation delay of `delay_periods` (the plant
//! applies the command it received that many periods earlier; the safe state
//! before the first one), then saturate: each arm torque to
//! `±arm_torque_limit_i`, each wheel rate to `±wheel_rate_limit`.
//! Viscous friction `b θ̇` sits in `[plant.friction]` beside the Coulomb term.
//!
//! Safe state (no command, `Hold`, stale): `u1 = 0`, `τ2 = 0`.

use nalgebra::{SVector, Vector3, Vector6};
use omm_shared::abi::{Command, PlantState, MODE_RUN, STATUS_SAFE_STATE, STATUS_SIMULATED};
use omm_shared::dynamics::{arm_block, coupling_block, Model, ModelData};
use omm_shared::kinematics::{
    wheel_jacobian, wheel_jacobian_pinv, wheel_jacobian_sin_cos, WheelJacobian,
};
use omm_shared::linalg::solve_spd3;
use omm_shared::params::WheelParams;
use omm_shared::scenario::{
    ActuatorSpec, ArmFriction, CoulombScheme, Disturbance, InitialState, PlantSpec, RateSensing,
    ScenarioError, SensorSpec, ServoModel,
};
use rand_core::{Rng, SeedableRng};
use rand_xorshift::XorShiftRng;

/// Slots of the delay lines: the longest delay plus the newest entry.
const DELAY_SLOTS: usize = SensorSpec::MAX_DELAY + 1;

/// One sensor sample: what [`SimPlant::measure`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Sample {
    q: [f64; 6],
    qd: [f64; 6],
    wheel: [f64; 6],
    wheel_rate: [f64; 6],
}

/// `floor(v / step) · step` (exact when `step = 0`).
#[inline]
fn quantise(v: f64, step: f64) -> f64 {
    if step > 0.0 {
        (v / step).floor() * step
    } else {
        v
    }
}

/// Gaussian noise source (Box–Muller over a xorshift generator).
#[derive(Debug, Clone)]
struct Noise {
    rng: XorShiftRng,
    spare: Option<f64>,
}

impl Noise {
    fn new(seed: u64) -> Self {
        Self {
            rng: XorShiftRng::seed_from_u64(seed),
            spare: None,
        }
    }

    /// A uniform sample in (0, 1].
    fn uniform(&mut self) -> f64 {
        ((self.rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// `N(0, std²)`; no draw when `std = 0` (ideal sensors stay deterministic).
    fn gauss(&mut self, std: f64) -> f64 {
        if std == 0.0 {
            return 0.0;
        }
        if let Some(z) = self.spare.take() {
            return std * z;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * core::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        std * r * c
    }
}

/// Integrator state: `q (6), q̇ (6), ζ (6)`.
type X = SVector<f64, 18>;

/// `(sin, cos)` of the angles the derivative needs: `θb`, `η1..3` (wheel
/// Jacobian) and the model's angle terms `ψ0..3` (arm rows).
type Trig = [(f64, f64); 8];

/// The event scheme carries [`Trig`] from stage to stage and from period
/// to period by the addition formulas, and recomputes it with `sin_cos`
/// every this many periods (the test `carried_trig_stays_within_1e_14`).
const TRIG_RESYNC_PERIODS: u64 = 64;

/// Largest angle increment carried by the addition formulas [rad]; a
/// larger one (a violent transient) recomputes with `sin_cos`.
const TRIG_CARRY_MAX: f64 = 0.0625;

/// `(sin δ, cos δ)` for `|δ| ≤ TRIG_CARRY_MAX` by their Taylor polynomials
/// (the first omitted terms, `δ¹¹/11!` and `δ¹²/12!`, are below 10⁻²⁰).
#[inline]
fn small_sin_cos(d: f64) -> (f64, f64) {
    const S: [f64; 4] = [-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362_880.0];
    const C: [f64; 5] = [
        -0.5,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
    ];
    let d2 = d * d;
    let s = d + d * d2 * (S[0] + d2 * (S[1] + d2 * (S[2] + d2 * S[3])));
    let c = 1.0 + d2 * (C[0] + d2 * (C[1] + d2 * (C[2] + d2 * (C[3] + d2 * C[4]))));
    (s, c)
}

/// `exp(−x)` for `|x| ≤ TRIG_CARRY_MAX` by its Taylor polynomial (the first
/// omitted term, `x¹¹/11!`, is below 10⁻²⁰).
#[inline]
fn small_exp_neg(x: f64) -> f64 {
    const E: [f64; 10] = [
        -1.0,
        1.0 / 2.0,
        -1.0 / 6.0,
        1.0 / 24.0,
        -1.0 / 120.0,
        1.0 / 720.0,
        -1.0 / 5040.0,
        1.0 / 40_320.0,
        -1.0 / 362_880.0,
        1.0 / 3_628_800.0,
    ];
    let mut acc = E[9];
    for &c in E[..9].iter().rev() {
        acc = c + x * acc;
    }
    1.0 + x * acc
}

/// The increments of the [`Trig`] angles for a state increment `d`.
#[inline]
fn angle_increments(d: &X) -> [f64; 8] {
    let p1 = d[2] + d[3];
    let p2 = p1 + d[4];
    [d[2], d[13], d[15], d[17], d[2], p1, p2, p2 + d[5]]
}

/// What the plant applies during one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Wheel-rate command `u1` [rad/s].
    pub wheel_rate: [f64; 6],
    /// Arm torque `τ2` [N·m].
    pub arm_torque: [f64; 3],
}

impl Actuation {
    /// The safe state: wheels to zero rate, no arm torque.
    pub const SAFE: Self = Self {
        wheel_rate: [0.0; 6],
        arm_torque: [0.0; 3],
    };

    /// The actuation a command asks for (`Hold` ⇒ safe).
    pub fn from_command(cmd: &Command) -> Self {
        if cmd.mode == MODE_RUN {
            Self {
                wheel_rate: cmd.wheel_rate,
                arm_torque: cmd.arm_torque,
            }
        } else {
            Self::SAFE
        }
    }
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimPlant {
    model: Model,
    wheels: WheelParams,
    friction: ArmFriction,
    disturbance: Disturbance,
    servo: ServoModel,
    omega_s: f64,
    substeps: usize,
    coulomb: CoulombScheme,
    /// Joints with a Coulomb term (`scale·gain_i > 0`).
    has_coulomb: [bool; 3],
    /// Breakaway torque `scale·gain_i·(offset_i + 1)` [N·m].
    breakaway: [f64; 3],
    /// Friction mode of each arm joint (event scheme): `+1`/`−1` slipping
    /// on that branch of `Δ2`, `0` stuck. Always `+1` without a Coulomb term.
    modes: [f64; 3],
    /// [`Trig`] of `x` (event scheme).
    trig: Trig,
    /// `(θ̇_i, exp(−|θ̇_i|))` at the start of the current step (event
    /// scheme): the stages' `exp` by `exp(−|θ̇0|) · exp(−m (θ̇ − θ̇0))`.
    exp_base: [(f64, f64); 3],
    /// The last two disturbance evaluations `(t, d2(t))` (two stages of
    /// each RK4 step share the midpoint).
    dist_memo: [(f64, [f64; 3]); 2],
    /// Mode switches located so far, and periods that had one.
    events: u64,
    event_periods: u64,
    period_s: f64,
    x: X,
    time_s: f64,
    steps: u64,
    data: ModelData,
    last_actuation: Actuation,
    sensors: SensorSpec,
    actuators: ActuatorSpec,
    arm_step: f64,
    wheel_step: f64,
    noise: Noise,
    /// Sensor samples, newest at `head`.
    samples: [Sample; DELAY_SLOTS],
    /// Commands received, newest at `head`.
    commands: [Actuation; DELAY_SLOTS],
    head: usize,
}

impl SimPlant {
    /// The plant of a scenario's `[plant]` and `[initial]` sections.
    pub fn new(
        spec: &PlantSpec,
        initial: &InitialState,
        period_s: f64,
    ) -> Result<Self, ScenarioError> {
        let params = spec.params.resolve("plant.params")?;
        let mut x = X::zeros();
        for i in 0..6 {
            x[i] = initial.q[i];
            x[6 + i] = initial.qd[i];
        }
        for i in 0..3 {
            x[12 + 2 * i + 1] = initial.eta[i];
        }
        let step_of = |counts: u64| {
            if counts == 0 {
                0.0
            } else {
                2.0 * core::f64::consts::PI / counts as f64
            }
        };
        let mut plant = Self {
            model: Model::new(&params),
            wheels: params.wheels,
            friction: spec.friction,
            disturbance: spec.disturbance,
            servo: spec.servo,
            omega_s: 2.0 * core::f64::consts::PI * spec.servo_bandwidth_hz,
            substeps: spec.substeps,
            coulomb: spec.coulomb,
            has_coulomb: core::array::from_fn(|i| {
                spec.friction.scale * spec.friction.gain[i] > 0.0
            }),
            breakaway: core::array::from_fn(|i| {
                spec.friction.scale * spec.friction.gain[i] * (spec.friction.offset[i] + 1.0)
            }),
            modes: [1.0; 3],
            trig: [(0.0, 1.0); 8],
            exp_base: [(0.0, 1.0); 3],
            dist_memo: [(f64::NAN, [0.0; 3]); 2],
            events: 0,
            event_periods: 0,
            period_s,
            x,
            time_s: 0.0,
            steps: 0,
            data: ModelData::new(),
            last_actuation: Actuation::SAFE,
            sensors: spec.sensors,
            actuators: spec.actuators,
            arm_step: step_of(spec.sensors.arm_counts_per_rev),
            wheel_step: step_of(spec.sensors.wheel_counts_per_rev),
            noise: Noise::new(spec.sensors.seed),
            samples: [Sample::default(); DELAY_SLOTS],
            commands: [Actuation::SAFE; DELAY_SLOTS],
            head: 0,
        };
        // Before the first period every delayed slot holds the initial
        // sample, whose rates are the true ones (no previous angle to
        // difference against).
        plant.modes_from_rates(true);
        plant.trig = plant.trig_of(&plant.x);
        let first = plant.sample(None);
        plant.samples = [first; DELAY_SLOTS];
        Ok(plant)
    }

    /// The true wheel rates `ζ̇ = J0 q̇1`.
    fn true_wheel_rates(&self) -> [f64; 6] {
        let j0 = match self.coulomb {
            // The carried sin/cos of the current state.
            CoulombScheme::Events => wheel_jacobian_sin_cos(
                &self.wheels,
                self.trig[0],
                &[self.trig[1], self.trig[2], self.trig[3]],
            ),
            CoulombScheme::FixedStep => self.j0(&self.x),
        };
        (j0 * Vector3::new(self.x[6], self.x[7], self.x[8])).into()
    }

    /// One sensor sample of the current state; `prev` is the previous
    /// sample (for the differenced rates).
    fn sample(&mut self, prev: Option<&Sample>) -> Sample {
        let se = self.sensors;
        let true_wr = self.true_wheel_rates();
        let mut out = Sample::default();
        for i in 0..3 {
            out.q[i] = self.x[i] + self.noise.gauss(se.pose_noise[i]);
            out.qd[i] = self.x[6 + i] + self.noise.gauss(se.platform_rate_noise[i]);
        }
        for i in 3..6 {
            out.q[i] = quantise(self.x[i], self.arm_step);
        }
        for i in 0..6 {
            out.wheel[i] = quantise(self.x[12 + i], self.wheel_step);
        }
        match (se.rate, prev) {
            (RateSensing::Difference, Some(p)) => {
                let inv = 1.0 / self.period_s;
                for i in 3..6 {
                    out.qd[i] = (out.q[i] - p.q[i]) * inv;
                }
                for i in 0..6 {
                    out.wheel_rate[i] = (out.wheel[i] - p.wheel[i]) * inv;
                }
            }
            (RateSensing::Difference, None) => {
                for i in 3..6 {
                    out.qd[i] = self.x[6 + i];
                }
                out.wheel_rate = true_wr;
            }
            (RateSensing::Ideal, _) => {
                for i in 3..6 {
                    out.qd[i] = self.x[6 + i] + self.noise.gauss(se.arm_rate_noise);
                }
                for i in 0..6 {
                    out.wheel_rate[i] = true_wr[i] + self.noise.gauss(se.wheel_rate_noise);
                }
            }
        }
        out
    }

    /// The slot `back` entries before the newest.
    #[inline]
    fn slot(&self, back: usize) -> usize {
        (self.head + DELAY_SLOTS - back) % DELAY_SLOTS
    }

    /// Simulated time [s].
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Periods simulated so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The plant's model (actual parameters).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// `q` now.
    pub fn q(&self) -> [f64; 6] {
        core::array::from_fn(|i| self.x[i])
    }

    /// `q̇` now.
    pub fn qd(&self) -> [f64; 6] {
        core::array::from_fn(|i| self.x[6 + i])
    }

    fn j0(&self, x: &X) -> WheelJacobian {
        wheel_jacobian(&self.wheels, x[2], &[x[13], x[15], x[17]])
    }

    /// Fills the measured part of a state sample: `sim_time_ns`, `q`, `q̇`,
    /// `ζ`, `ζ̇` and the simulated flag (seq, stamps and the other status
    /// bits are the runtime's). Through the sensor models: quantised,
    /// differenced or noisy, and delayed as `[plant.sensors]` says (exact
    /// with the default, ideal sensors).
    pub fn measure(&self, out: &mut PlantState) {
        out.sim_time_ns = (self.time_s * 1e9).round() as u64;
        let s = &self.samples[self.slot(self.sensors.delay_periods)];
        out.q = s.q;
        out.qd = s.qd;
        out.wheel = s.wheel;
        out.wheel_rate = s.wheel_rate;
        out.status |= STATUS_SIMULATED;
    }

    /// The actuation that acts now after the actuation delay and the
    /// saturations (needs the newest command at `head`).
    fn applied(&self) -> Actuation {
        let a = &self.actuators;
        let mut u = self.commands[self.slot(a.delay_periods)];
        for i in 0..3 {
            let lim = a.arm_torque_limit[i];
            if lim > 0.0 {
                u.arm_torque[i] = u.arm_torque[i].clamp(-lim, lim);
            }
        }
        if a.wheel_rate_limit > 0.0 {
            for v in u.wheel_rate.iter_mut() {
                *v = v.clamp(-a.wheel_rate_limit, a.wheel_rate_limit);
            }
        }
        u
    }

    /// The actuation applied during the last period (after delay and
    /// saturation).
    pub fn last_applied(&self) -> &Actuation {
        &self.last_actuation
    }

    /// A full sample with `seq = steps + 1` (for in-process use).
    pub fn state(&self) -> PlantState {
        let mut s = PlantState::zeroed();
        s.seq = self.steps + 1;
        self.measure(&mut s);
        if self.last_actuation == Actuation::SAFE {
            s.status |= STATUS_SAFE_STATE;
        }
        s
    }

    /// Friction modes from the signs of the current arm rates: slipping
    /// that way, stuck at exactly zero (`all`), or only joints whose rate
    /// left zero or changed sign (`!all`, after the ideal servo's impulse).
    fn modes_from_rates(&mut self, all: bool) {
        for i in 0..3 {
            if !self.has_coulomb[i] {
                self.modes[i] = 1.0;
                continue;
            }
            let w = self.x[9 + i];
            if w > 0.0 {
                self.modes[i] = 1.0;
            } else if w < 0.0 {
                self.modes[i] = -1.0;
            } else if all {
                self.modes[i] = 0.0;
            }
        }
    }

    /// Mode switches located so far (event scheme).
    pub fn events(&self) -> u64 {
        self.events
    }

    /// Periods in which at least one mode switch was located.
    pub fn event_periods(&self) -> u64 {
        self.event_periods
    }

    /// [`Trig`] of a state by `sin_cos`.
    fn trig_of(&self, x: &X) -> Trig {
        let psi = self.model.angle_terms(&Vector6::from_fn(|i, _| x[i]));
        [
            x[2].sin_cos(),
            x[13].sin_cos(),
            x[15].sin_cos(),
            x[17].sin_cos(),
            psi[0].sin_cos(),
            psi[1].sin_cos(),
            psi[2].sin_cos(),
            psi[3].sin_cos(),
        ]
    }

    /// [`Trig`] of `x + d` from that of `x` by the addition formulas
    /// (`sin_cos` of `x_new = x + d` when an increment is large).
    #[inline]
    fn carry(&self, trig: &Trig, x_new: &X, d: &X) -> Trig {
        let inc = angle_increments(d);
        if inc.iter().all(|v| v.abs() <= TRIG_CARRY_MAX) {
            core::array::from_fn(|k| {
                let (s0, c0) = trig[k];
                let (sd, cd) = small_sin_cos(inc[k]);
                (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
            })
        } else {
            self.trig_of(x_new)
        }
    }

    /// Time derivative of the integrator state under `u` at time `t`.
    ///
    /// `fixed`: the former scheme, `Δ2` with `sgn(θ̇)` of this stage.
    /// Otherwise the friction of `self.modes`: a slipping joint on its
    /// branch (continued smoothly past zero), a stuck joint held with
    /// `θ̈_i = 0` and its holding torque written to `hold[i]`.
    #[allow(clippy::too_many_arguments)]
    fn deriv(
        &mut self,
        t: f64,
        x: &X,
        trig: &Trig,
        u: &Actuation,
        hold_platform: bool,
        fixed: bool,
        hold: &mut [f64; 3],
    ) -> X {
        let qd = Vector6::from_fn(|i, _| x[6 + i]);
        let qd1 = Vector3::new(qd[0], qd[1], qd[2]);
        let j0 = wheel_jacobian_sin_cos(&self.wheels, trig[0], &[trig[1], trig[2], trig[3]]);
        let qdd1 = if hold_platform {
            Vector3::zeros()
        } else {
            // J0⁺ u1 by the normal equations (J0ᵀJ0) v = J0ᵀ u1, eq. (3).
            let target = solve_spd3(
                &j0.tr_mul(&j0),
                &j0.tr_mul(&SVector::<f64, 6>::from(u.wheel_rate)),
            )
            .unwrap_or_else(Vector3::zeros);
            self.omega_s * (target - qd1)
        };
        let (rows, bias) = self.model.arm_rows_sin_cos_mut(
            &[trig[4], trig[5], trig[6], trig[7]],
            &qd,
            &mut self.data,
        );
        let m21 = rows.fixed_view::<3, 3>(0, 0);
        let mut m22 = rows.fixed_view::<3, 3>(0, 3).into_owned();
        let w = [qd[3], qd[4], qd[5]];
        let fr = if fixed {
            self.friction.torque(&w)
        } else {
            core::array::from_fn(|i| {
                let m = self.modes[i];
                let v = m * w[i];
                let (w0, e0) = self.exp_base[i];
                let d = w[i] - w0;
                // exp(−v) from the step's start value when it applies.
                let e = if v >= 0.0 && m * w0 >= 0.0 && d.abs() <= TRIG_CARRY_MAX {
                    e0 * small_exp_neg(m * d)
                } else {
                    branch_exp(v)
                };
                let f = &self.friction;
                f.scale * f.gain[i] * m * (f.offset[i] + e) + f.viscous[i] * w[i]
            })
        };
        let di = if fixed {
            self.disturbance.torque(t)
        } else if self.dist_memo[0].0 == t {
            self.dist_memo[0].1
        } else if self.dist_memo[1].0 == t {
            self.dist_memo[1].1
        } else {
            let d = self.disturbance.torque(t);
            self.dist_memo = [(t, d), self.dist_memo[0]];
            d
        };
        if fixed {
            // The former expression, term for term (bit-identical results).
            let rhs =
                Vector3::from_fn(|i, _| u.arm_torque[i] - bias[i] - fr[i] - di[i]) - m21 * qdd1;
            let qdd2 = solve_spd3(&m22, &rhs).unwrap_or_else(Vector3::zeros);
            return self.assemble(x, &j0, &qdd1, &qdd2);
        }
        let r = Vector3::from_fn(|i, _| u.arm_torque[i] - bias[i] - di[i]) - m21 * qdd1;
        let mut rhs = Vector3::from_fn(|i, _| r[i] - fr[i]);
        let stuck = self.modes.contains(&0.0);
        let m22_full = m22;
        if stuck {
            // θ̈_i = 0 for a stuck joint: its row and column leave the
            // system (replaced by the identity, which keeps it SPD).
            for i in 0..3 {
                if self.modes[i] == 0.0 {
                    for k in 0..3 {
                        m22[(i, k)] = 0.0;
                        m22[(k, i)] = 0.0;
                    }
                    m22[(i, i)] = 1.0;
                    rhs[i] = 0.0;
                }
            }
        }
        let qdd2 = solve_spd3(&m22, &rhs).unwrap_or_else(Vector3::zeros);
        if stuck {
            for i in 0..3 {
                if self.modes[i] == 0.0 {
                    hold[i] = r[i] - (m22_full.row(i) * qdd2)[0];
                }
            }
        }
        self.assemble(x, &j0, &qdd1, &qdd2)
    }

    /// `ẋ` from the accelerations: `[q̇, q̈1, q̈2, J0 q̇1]`.
    #[inline]
    fn assemble(&self, x: &X, j0: &WheelJacobian, qdd1: &Vector3<f64>, qdd2: &Vector3<f64>) -> X {
        let zd = j0 * Vector3::new(x[6], x[7], x[8]);
        let mut dx = X::zeros();
        for i in 0..6 {
            dx[i] = x[6 + i];
            dx[12 + i] = zd[i];
        }
        for i in 0..3 {
            dx[6 + i] = qdd1[i];
            dx[9 + i] = qdd2[i];
        }
        dx
    }

    /// Advances one period: `cmd` enters the actuation delay line, the
    /// command due now (after the delay, saturated) is held over the period
    /// (zero-order hold), and the sensors take a new sample.
    ///
    /// Real-time safe: no allocation.
    pub fn step(&mut self, cmd: &Actuation) {
        let prev_head = self.head;
        self.head = (self.head + 1) % DELAY_SLOTS;
        self.commands[self.head] = *cmd;
        let u = self.applied();
        self.integrate(&u);
        let prev = self.samples[prev_head];
        let next = self.sample(Some(&prev));
        self.samples[self.head] = next;
    }

    /// `n` classic RK4 steps over one period from `x0` under `u` into
    /// `self.x`, `sgn(θ̇)` at every stage (the `fixed_step` scheme).
    fn rk4(&mut self, x0: &X, u: &Actuation, ideal: bool, n: usize) {
        let h = self.period_s / n as f64;
        let mut x = *x0;
        let mut hold = [0.0; 3];
        for k in 0..n {
            let t = self.time_s + k as f64 * h;
            // sin_cos at every stage (bit-identical to the former scheme).
            let mut at = |p: &mut Self, t: f64, x: &X| {
                let trig = p.trig_of(x);
                p.deriv(t, x, &trig, u, ideal, true, &mut hold)
            };
            let k1 = at(self, t, &x);
            let k2 = at(self, t + 0.5 * h, &(x + 0.5 * h * k1));
            let k3 = at(self, t + 0.5 * h, &(x + 0.5 * h * k2));
            let k4 = at(self, t + h, &(x + h * k3));
            x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        self.x = x;
    }

    /// Releases stuck joints whose holding torque (in `hold`, from the
    /// derivative `k1` just evaluated at `x`) exceeds breakaway, one at a
    /// time (the largest excess first, as releasing one changes the
    /// others' holding torques), re-evaluating `k1`. Returns whether a mode
    /// changed.
    #[allow(clippy::too_many_arguments)]
    fn release_stuck(
        &mut self,
        t: f64,
        x: &X,
        trig: &Trig,
        u: &Actuation,
        ideal: bool,
        k1: &mut X,
        hold: &mut [f64; 3],
    ) -> bool {
        let mut changed = false;
        for _ in 0..3 {
            let mut worst = None;
            let mut excess = 1.0;
            for i in 0..3 {
                if self.modes[i] == 0.0 {
                    let e = hold[i].abs() / self.breakaway[i];
                    if e > excess {
                        excess = e;
                        worst = Some(i);
                    }
                }
            }
            let Some(i) = worst else { break };
            self.modes[i] = hold[i].signum();
            changed = true;
            *k1 = self.deriv(t, x, trig, u, ideal, false, hold);
        }
        changed
    }

    /// One RK4 step of length `h` from `x` (with [`Trig`] `trig`) with the
    /// modes fixed; `k1` is given. Returns the new state, its [`Trig`] and
    /// `k4`, and the holding torques at the midpoint (from `k3`) and the end
    /// (from `k4`) into `holds`.
    #[allow(clippy::too_many_arguments)]
    fn rk4_modes(
        &mut self,
        t: f64,
        x: &X,
        trig: &Trig,
        k1: &X,
        h: f64,
        u: &Actuation,
        ideal: bool,
        holds: &mut [[f64; 3]; 2],
    ) -> (X, Trig, X) {
        let mut scratch = [0.0; 3];
        let d = 0.5 * h * k1;
        let xs = x + d;
        let ts = self.carry(trig, &xs, &d);
        let k2 = self.deriv(t + 0.5 * h, &xs, &ts, u, ideal, false, &mut scratch);
        let d = 0.5 * h * k2;
        let xs = x + d;
        let ts = self.carry(trig, &xs, &d);
        let k3 = self.deriv(t + 0.5 * h, &xs, &ts, u, ideal, false, &mut holds[0]);
        let d = h * k3;
        let xs = x + d;
        let ts = self.carry(trig, &xs, &d);
        let k4 = self.deriv(t + h, &xs, &ts, u, ideal, false, &mut holds[1]);
        let d = h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        let x1 = x + d;
        // The increment the stored state really took (exact for the
        // angles), so that the carried values follow its rounding.
        let t1 = self.carry(trig, &x1, &(x1 - x));
        (x1, t1, k4)
    }

    /// One step of length `h_total` from `self.x` in the event scheme.
    /// Returns whether a mode switched.
    fn event_step(&mut self, t0: f64, h_total: f64, u: &Actuation, ideal: bool) -> bool {
        /// Beyond this many switches in one step the rest is taken with the
        /// modes fixed (a guard against chattering; never reached in the
        /// scenarios measured).
        const MAX_EVENTS: usize = 8;
        let mut x = self.x;
        let mut trig = self.trig;
        let mut done = 0.0;
        let mut n_events = 0usize;
        let mut hold0 = [0.0; 3];
        loop {
            let t = t0 + done;
            let h = h_total - done;
            // A slipping rate on the wrong side of zero (from the tiny
            // residual of a located event): it slips the way it moves.
            for i in 0..3 {
                if self.has_coulomb[i] && self.modes[i] != 0.0 && self.modes[i] * x[9 + i] < 0.0 {
                    self.modes[i] = -self.modes[i];
                }
            }
            for i in 0..3 {
                let w = x[9 + i];
                self.exp_base[i] = (w, (-w.abs()).exp());
            }
            let mut k1 = self.deriv(t, &x, &trig, u, ideal, false, &mut hold0);
            if n_events < MAX_EVENTS
                && self.release_stuck(t, &x, &trig, u, ideal, &mut k1, &mut hold0)
            {
                n_events += 1;
            }
            let mut holds = [[0.0; 3]; 2];
            let (x1, trig1, k4) = self.rk4_modes(t, &x, &trig, &k1, h, u, ideal, &mut holds);
            if n_events >= MAX_EVENTS {
                x = x1;
                trig = trig1;
                break;
            }
            // The earliest event in the step, as a fraction of it.
            let mut first: Option<(f64, usize, f64)> = None;
            let mut slip_poly = [[0.0; 4]; 3];
            for i in 0..3 {
                if !self.has_coulomb[i] {
                    continue;
                }
                let m = self.modes[i];
                let hit = if m != 0.0 {
                    // Slipping: does the rate reach zero? Cubic Hermite of
                    // m·θ̇_i (positive at the start) over the step.
                    let (w0, w1) = (m * x[9 + i], m * x1[9 + i]);
                    if w1 > 0.0 {
                        None
                    } else {
                        let (a0, a1) = (m * k1[9 + i] * h, m * k4[9 + i] * h);
                        let c = [
                            w0,
                            a0,
                            -3.0 * w0 - 2.0 * a0 + 3.0 * w1 - a1,
                            2.0 * w0 + a0 - 2.0 * w1 + a1,
                        ];
                        slip_poly[i] = c;
                        Some((earliest_root(&c), 0.0))
                    }
                } else {
                    // Stuck: does the holding torque reach ±breakaway?
                    // Quadratic through the start, midpoint and end.
                    let (f0, fm, f1) = (hold0[i], holds[0][i], holds[1][i]);
                    let fb = self.breakaway[i];
                    if fm.abs() <= fb && f1.abs() <= fb && {
                        // No interior extremum beyond the level either.
                        let (b, a) = (-3.0 * f0 + 4.0 * fm - f1, 2.0 * f0 - 4.0 * fm + 2.0 * f1);
                        let s = if a != 0.0 { -b / (2.0 * a) } else { -1.0 };
                        !(0.0..1.0).contains(&s) || (f0 + s * (b + s * a)).abs() <= fb
                    } {
                        None
                    } else {
                        let b = -3.0 * f0 + 4.0 * fm - f1;
                        let a = 2.0 * f0 - 4.0 * fm + 2.0 * f1;
                        let up = earliest_root(&[fb - f0, -b, -a, 0.0]);
                        let down = earliest_root(&[fb + f0, b, a, 0.0]);
                        Some(if up <= down { (up, 1.0) } else { (down, -1.0) })
                    }
                };
                if let Some((s, dir)) = hit {
                    if first.is_none_or(|(s0, _, _)| s < s0) {
                        first = Some((s, i, dir));
                    }
                }
            }
            let Some((s, i, dir)) = first else {
                x = x1;
                trig = trig1;
                break;
            };
            n_events += 1;
            if s >= 1.0 {
                // At the very end of the step: take it, then switch.
                x = x1;
                trig = trig1;
            } else {
                let mut tau = s * h;
                let mut scratch = [[0.0; 3]; 2];
                let (mut xe, mut te, _) =
                    self.rk4_modes(t, &x, &trig, &k1, tau, u, ideal, &mut scratch);
                if self.modes[i] != 0.0 {
                    // Newton on the rate (slope from the interpolant):
                    // the located zero to a residual far below the step's
                    // own error, so that the stop costs no accuracy.
                    let (m, c) = (self.modes[i], slip_poly[i]);
                    let tol = 1e-12 * (1.0 + x[9 + i].abs());
                    for _ in 0..3 {
                        let r = m * xe[9 + i];
                        let sn = tau / h;
                        let slope = (c[1] + sn * (2.0 * c[2] + sn * 3.0 * c[3])) / h;
                        if r.abs() <= tol || slope >= 0.0 {
                            break;
                        }
                        tau = (tau - r / slope).clamp(0.0, h);
                        (xe, te, _) =
                            self.rk4_modes(t, &x, &trig, &k1, tau, u, ideal, &mut scratch);
                    }
                }
                x = xe;
                trig = te;
                done += tau;
            }
            if self.modes[i] != 0.0 {
                // The rate reached zero: the joint sticks (released at the
                // next evaluation if holding it needs more than breakaway).
                x[9 + i] = 0.0;
                self.modes[i] = 0.0;
            } else {
                self.modes[i] = dir;
            }
            if s >= 1.0 || done >= h_total {
                break;
            }
        }
        self.x = x;
        self.trig = trig;
        self.events += n_events as u64;
        n_events > 0
    }

    /// Integrates one period under `u`.
    fn integrate(&mut self, u: &Actuation) {
        let ideal = self.servo == ServoModel::Ideal;
        if ideal {
            // Platform rate jumps to J0⁺ u1; the arm takes the impulse.
            let j0 = self.j0(&self.x);
            let target = wheel_jacobian_pinv(&j0)
                .map(|p| p * SVector::<f64, 6>::from(u.wheel_rate))
                .unwrap_or_else(Vector3::zeros);
            let dv1 = target - Vector3::new(self.x[6], self.x[7], self.x[8]);
            let q = Vector6::from_fn(|i, _| self.x[i]);
            self.model.mass_matrix_mut(&q, &mut self.data);
            let m22 = arm_block(&self.data.m);
            let m21 = coupling_block(&self.data.m);
            let dv2 = m22
                .cholesky()
                .map(|c| -c.solve(&(m21 * dv1)))
                .unwrap_or_else(Vector3::zeros);
            for i in 0..3 {
                self.x[6 + i] = target[i];
                self.x[9 + i] += dv2[i];
            }
            // Bounded friction cannot hold against an impulse: every joint
            // the impulse moved slips the way it moves.
            self.modes_from_rates(false);
        }
        match self.coulomb {
            CoulombScheme::FixedStep => {
                let x0 = self.x;
                self.rk4(&x0, u, ideal, self.substeps);
            }
            CoulombScheme::Events => {
                if self.steps % TRIG_RESYNC_PERIODS == 0 {
                    self.trig = self.trig_of(&self.x);
                }
                let h = self.period_s / self.substeps as f64;
                let mut any = false;
                for k in 0..self.substeps {
                    any |= self.event_step(self.time_s + k as f64 * h, h, u, ideal);
                }
                self.event_periods += any as u64;
            }
        }
        self.steps += 1;
        self.time_s = self.steps as f64 * self.period_s;
        self.last_actuation = *u;
    }
}

/// `exp(−v)` for `v ≥ 0`, continued smoothly and boundedly for `v < 0`
/// (where an RK4 stage of a slipping joint may look past zero before its
/// step is retaken): the cubic Taylor polynomial `1 − v + v²/2 − v³/6`
/// (C³ at 0) down to `v = −1`, then its tangent, held constant from −2.
#[inline]
fn branch_exp(v: f64) -> f64 {
    if v >= 0.0 {
        (-v).exp()
    } else if v >= -1.0 {
        1.0 - v * (1.0 - v * (0.5 - v * (1.0 / 6.0)))
    } else if v >= -2.0 {
        8.0 / 3.0 - 2.5 * (v + 1.0)
    } else {
        31.0 / 6.0
    }
}

/// The earliest root in `(0, 1]` of `c0 + c1 s + c2 s² + c3 s³` with
/// `c0 > 0` (1 when there is none: the caller found a sign change or a
/// level reached at the end). Monotone pieces between the critical
/// points, then bisection to full precision.
fn earliest_root(c: &[f64; 4]) -> f64 {
    let p = |s: f64| c[0] + s * (c[1] + s * (c[2] + s * c[3]));
    // Critical points: c1 + 2 c2 s + 3 c3 s² = 0.
    let mut cuts = [1.0f64; 3];
    let (qa, qb, qc) = (3.0 * c[3], 2.0 * c[2], c[1]);
    if qa != 0.0 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let r = disc.sqrt();
            cuts[0] = (-qb - r) / (2.0 * qa);
            cuts[1] = (-qb + r) / (2.0 * qa);
        }
    } else if qb != 0.0 {
        cuts[0] = -qc / qb;
    }
    for v in cuts.iter_mut() {
        if !(*v > 0.0 && *v < 1.0) {
            *v = 1.0;
        }
    }
    cuts.sort_by(f64::total_cmp);
    let mut lo = 0.0;
    for &hi in &cuts {
        if p(hi) <= 0.0 {
            let (mut a, mut b) = (lo, hi);
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if m <= a || m >= b {
                    break;
                }
                if p(m) > 0.0 {
                    a = m;
                } else {
                    b = m;
                }
            }
            return b;
        }
        lo = hi;
    }
    1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;
    use omm_shared::scenario::Scenario;

    fn plant(servo: ServoModel) -> SimPlant {
        let mut s = Scenario::paper();
        s.plant.servo = servo;
        SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap()
    }

    #[test]
    fn wheel_rates_are_consistent_with_platform_motion() {
        let mut p = plant(ServoModel::FirstOrder);
        let u = Actuation {
            wheel_rate: [5.0, 1.0, -3.0, 0.5, 2.0, -1.0],
            arm_torque: [0.0; 3],
        };
        for _ in 0..500 {
            p.step(&u);
        }
        let s = p.state();
        let eta = [s.wheel[1], s.wheel[3], s.wheel[5]];
        let j0 = wheel_jacobian(&p.wheels, s.q[2], &eta);
        let v = Vector3::new(s.qd[0], s.qd[1], s.qd[2]);
        let zd = j0 * v;
        for i in 0..6 {
            assert!((zd[i] - s.wheel_rate[i]).abs() < 1e-9);
        }
        // The platform settled on the least-squares velocity of the command.
        let target = wheel_jacobian_pinv(&j0).unwrap() * SVector::<f64, 6>::from(u.wheel_rate);
        assert!(
            (target - v).norm() < 0.05 * (1.0 + target.norm()),
            "{target} vs {v}"
        );
    }

    #[test]
    fn safe_state_stops_the_platform() {
        let mut p = plant(ServoModel::FirstOrder);
        for _ in 0..2000 {
            p.step(&Actuation::SAFE);
        }
        let qd = p.qd();
        assert!(qd[0].abs() + qd[1].abs() + qd[2].abs() < 1e-9);
        assert!(p.state().status & STATUS_SAFE_STATE != 0);
        assert!(p.state().status & STATUS_SIMULATED != 0);
    }

    #[test]
    fn frictionless_arm_on_a_held_platform_conserves_its_energy() {
        // Ideal servos hold q̇1 = 0 exactly, so the arm is a 3-link arm on a
        // fixed base: with no friction, disturbance or torque its energy
        // ½ q̇2ᵀ M22 q̇2 is conserved.
        let mut s = Scenario::paper();
        s.plant.servo = ServoModel::Ideal;
        s.plant.friction = ArmFriction::none();
        s.plant.disturbance = Disturbance::none();
        s.initial.qd = [0.0, 0.0, 0.0, 1.0, -2.0, 3.0];
        let mut p = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
        let energy = |p: &SimPlant| {
            let q = Vector6::from(p.q());
            let qd = Vector6::from(p.qd());
            p.model().kinetic_energy(&q, &qd)
        };
        let e0 = energy(&p);
        let q0 = p.q();
        for _ in 0..1000 {
            p.step(&Actuation::SAFE);
        }
        let e1 = energy(&p);
        assert!((e1 - e0).abs() < 1e-6 * e0, "{e0} -> {e1}");
        let (q, qd) = (p.q(), p.qd());
        for i in 0..3 {
            assert_eq!(q[i], q0[i]);
            assert_eq!(qd[i], 0.0);
        }
        assert!((q[3] - q0[3]).abs() > 0.1, "the arm did move");
    }

    fn sensed(s: &Scenario) -> SimPlant {
        SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap()
    }

    const PUSH: Actuation = Actuation {
        wheel_rate: [5.0, 1.0, -3.0, 0.5, 2.0, -1.0],
        arm_torque: [4.0, -3.0, 1.0],
    };

    #[test]
    fn encoders_report_multiples_of_their_step_below_the_true_angle() {
        let mut s = Scenario::paper();
        s.plant.sensors.arm_counts_per_rev = 1 << 16;
        s.plant.sensors.wheel_counts_per_rev = 1 << 10;
        let mut p = sensed(&s);
        let (arm, wheel) = (2.0 * PI / 65536.0, 2.0 * PI / 1024.0);
        for k in 0..300 {
            p.step(&PUSH);
            let m = p.state();
            for i in 3..6 {
                let n = m.q[i] / arm;
                assert!((n - n.round()).abs() < 1e-6, "k={k} θ{}: {n}", i - 2);
                let d = p.q()[i] - m.q[i];
                assert!((0.0..arm).contains(&d), "k={k}: {d}");
            }
            for i in 0..6 {
                let d = p.x[12 + i] - m.wheel[i];
                assert!((0.0..wheel).contains(&d), "wheel {i}: {d}");
            }
            // The platform pose is not an encoder: exact without pose noise.
            assert_eq!(&m.q[..3], &p.q()[..3]);
            // Rates stay ideal unless differenced.
            assert_eq!(m.qd, p.qd());
        }
    }

    #[test]
    fn differenced_rates_are_the_backward_difference_of_reported_angles() {
        let mut s = Scenario::paper();
        s.plant.sensors.arm_counts_per_rev = 1 << 16;
        s.plant.sensors.wheel_counts_per_rev = 1 << 16;
        s.plant.sensors.rate = RateSensing::Difference;
        let mut p = sensed(&s);
        let mut prev = p.state();
        for _ in 0..200 {
            p.step(&PUSH);
            let m = p.state();
            for i in 3..6 {
                let expect = (m.q[i] - prev.q[i]) / s.period_s;
                assert!((m.qd[i] - expect).abs() < 1e-9);
            }
            for i in 0..6 {
                let expect = (m.wheel[i] - prev.wheel[i]) / s.period_s;
                assert!((m.wheel_rate[i] - expect).abs() < 1e-9);
            }
            prev = m;
        }
        // One count of rate is step/period: 2π/65536 per ms ≈ 0.096 rad/s.
        let quantum = 2.0 * PI / 65536.0 / s.period_s;
        let n = prev.qd[3] / quantum;
        assert!((n - n.round()).abs() < 1e-6, "{n}");
    }

    #[test]
    fn measurement_delay_reports_the_state_of_n_periods_ago() {
        let mut s = Scenario::paper();
        let mut ideal = sensed(&s);
        s.plant.sensors.delay_periods = 3;
        let mut late = sensed(&s);
        let mut history = vec![ideal.state()];
        for k in 1..50usize {
            ideal.step(&PUSH);
            late.step(&PUSH);
            history.push(ideal.state());
            let m = late.state();
            let then = &history[k.saturating_sub(3)];
            assert_eq!(m.q, then.q, "k={k}");
            assert_eq!(m.qd, then.qd);
            assert_eq!(m.wheel_rate, then.wheel_rate);
            // Stamped now: the controller is not told about the delay.
            assert_eq!(m.sim_time_ns, history[k].sim_time_ns);
        }
    }

    #[test]
    fn actuation_delay_applies_each_command_n_periods_later() {
        let mut s = Scenario::paper();
        let mut ideal = sensed(&s);
        s.plant.actuators.delay_periods = 2;
        let mut late = sensed(&s);
        let cmd = |k: usize| Actuation {
            wheel_rate: [k as f64 * 0.1; 6],
            arm_torque: [(k as f64 * 0.3).sin(), 1.0, -(k as f64) * 0.01],
        };
        // The delayed plant gets cmd(k) at period k; the ideal one gets
        // cmd(k − 2) (the safe state for k < 2).
        for k in 0..100 {
            late.step(&cmd(k));
            ideal.step(&if k >= 2 { cmd(k - 2) } else { Actuation::SAFE });
            assert_eq!(late.last_applied(), ideal.last_applied(), "k={k}");
            assert_eq!(late.q(), ideal.q(), "k={k}");
        }
    }

    #[test]
    fn saturation_clamps_arm_torque_and_each_wheel_rate() {
        let mut s = Scenario::paper();
        let mut ideal = sensed(&s);
        s.plant.actuators.arm_torque_limit = [2.0, 0.0, 0.5];
        s.plant.actuators.wheel_rate_limit = 1.5;
        let mut limited = sensed(&s);
        let clamped = Actuation {
            wheel_rate: [1.5, 1.0, -1.5, 0.5, 1.5, -1.0],
            arm_torque: [2.0, -3.0, 0.5],
        };
        for _ in 0..100 {
            limited.step(&PUSH);
            ideal.step(&clamped);
            assert_eq!(limited.last_applied(), &clamped);
            assert_eq!(limited.q(), ideal.q());
        }
    }

    #[test]
    fn rate_and_pose_noise_have_the_configured_spread() {
        let mut s = Scenario::paper();
        s.plant.sensors.arm_rate_noise = 0.2;
        s.plant.sensors.pose_noise = [0.01, 0.0, 0.001];
        let mut p = sensed(&s);
        let n = 4000;
        let (mut sum_sq_rate, mut sum_sq_x, mut sum_sq_th) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            p.step(&Actuation::SAFE);
            let m = p.state();
            sum_sq_rate += (m.qd[4] - p.qd()[4]).powi(2);
            sum_sq_x += (m.q[0] - p.q()[0]).powi(2);
            sum_sq_th += (m.q[2] - p.q()[2]).powi(2);
            assert_eq!(m.q[1], p.q()[1], "no noise on y");
        }
        let std = |ss: f64| (ss / n as f64).sqrt();
        assert!(
            (std(sum_sq_rate) / 0.2 - 1.0).abs() < 0.05,
            "{}",
            std(sum_sq_rate)
        );
        assert!((std(sum_sq_x) / 0.01 - 1.0).abs() < 0.05);
        assert!((std(sum_sq_th) / 0.001 - 1.0).abs() < 0.05);
    }

    #[test]
    fn viscous_friction_adds_b_times_the_rate() {
        let mut f = ArmFriction::none();
        f.viscous = [0.5, 0.0, 2.0];
        assert_eq!(f.torque(&[2.0, 3.0, -1.0]), [1.0, 0.0, -2.0]);
        let paper = ArmFriction::paper().torque(&[0.7, -0.2, 0.1]);
        f = ArmFriction::paper();
        f.viscous = [1.0; 3];
        let both = f.torque(&[0.7, -0.2, 0.1]);
        for (i, w) in [0.7, -0.2, 0.1].iter().enumerate() {
            assert!((both[i] - paper[i] - w).abs() < 1e-15);
        }
    }

    /// The true arm angles of a CTC closed loop on `s` with `substeps`, and
    /// the RMS arm tracking error over `t ≥ s.settle_s`.
    fn closed_loop_arm(s: &Scenario, substeps: usize, seconds: f64) -> (Vec<[f64; 3]>, [f64; 3]) {
        let mut s = s.clone();
        s.plant.substeps = substeps;
        let mut p = sensed(&s);
        let model = Model::new(&omm_shared::RobotParams::nominal());
        let mut data = ModelData::new();
        let mut out = Vec::new();
        let (mut sum_sq, mut n) = ([0.0; 3], 0usize);
        for _ in 0..(seconds / s.period_s) as usize {
            // CTC of eq. (14) with the nominal model, inline (the controller
            // crate depends on this one, not the other way round).
            let st = p.state();
            let t = st.sim_time_ns as f64 * 1e-9;
            let d = s.trajectory.eval(t);
            let (q, qd) = (Vector6::from(st.q), Vector6::from(st.qd));
            model.mass_and_bias_mut(&q, &qd, &mut data);
            let e = Vector6::from(d.q) - q;
            let ed = Vector6::from(d.qd) - qd;
            let a = Vector6::from_fn(|i, _| {
                d.qdd[i]
                    + if i < 3 {
                        5.0 * ed[i]
                    } else {
                        8.0 * ed[i] + 19.0 * e[i]
                    }
            });
            let tau = (data.m * a + data.bias).fixed_rows::<3>(3).into_owned();
            let j0 = wheel_jacobian(&p.wheels, q[2], &[st.wheel[1], st.wheel[3], st.wheel[5]]);
            let v1 = Vector3::from_fn(|i, _| d.qd[i] + 5.0 * e[i]);
            p.step(&Actuation {
                wheel_rate: (j0 * v1).into(),
                arm_torque: tau.into(),
            });
            out.push([p.q()[3], p.q()[4], p.q()[5]]);
            if p.time_s() >= s.settle_s {
                let d = s.trajectory.eval(p.time_s());
                for i in 0..3 {
                    sum_sq[i] += (d.q[3 + i] - p.q()[3 + i]).powi(2);
                }
                n += 1;
            }
        }
        (out, sum_sq.map(|v| (v / n as f64).sqrt()))
    }

    fn with_scheme(s: &Scenario, coulomb: CoulombScheme, substeps: usize) -> Scenario {
        let mut s = s.clone();
        s.plant.coulomb = coulomb;
        s.plant.substeps = substeps;
        s
    }

    #[test]
    fn one_rk4_step_matches_a_fine_integration() {
        // The default (one RK4 step per 1 ms period) against 256 substeps,
        // over 20 s of the paper scenario's CTC closed loop.
        //
        // Smooth dynamics (d2 kept, no Coulomb term): RK4 is fourth order.
        // The largest difference falls in the start-up transient, when the
        // platform servo accelerates at ~4000 m/s² against an arm 1 rad off
        // its trajectory; after settling it is tiny.
        let mut smooth = Scenario::paper();
        smooth.plant.friction = ArmFriction::none();
        let (coarse, _) = closed_loop_arm(&smooth, 1, 20.0);
        let (fine, _) = closed_loop_arm(&smooth, 256, 20.0);
        let diff = |from: usize| {
            coarse[from..]
                .iter()
                .zip(&fine[from..])
                .flat_map(|(c, f)| (0..3).map(move |i| (c[i] - f[i]).abs()))
                .fold(0.0, f64::max)
        };
        assert!(
            diff(0) < 2e-3,
            "smooth: largest arm-angle difference {} rad",
            diff(0)
        );
        assert!(
            diff(10_000) < 1e-5,
            "smooth, t ≥ 10 s: {} rad",
            diff(10_000)
        );
        // With the paper's Coulomb term (under CTC an arm rate changes sign
        // in almost every period: stick-slip chatter), the event scheme
        // keeps the RMS tracking error of one step per period within 1e-4
        // (relative) of 256 steps.
        let paper = Scenario::paper();
        let (_, rms_coarse) = closed_loop_arm(&paper, 1, 20.0);
        let (_, rms_fine) = closed_loop_arm(&paper, 256, 20.0);
        for i in 0..3 {
            let rel = (rms_coarse[i] / rms_fine[i] - 1.0).abs();
            assert!(
                rel < 1e-4,
                "events, θ{}: RMS {} vs {} (fine)",
                i + 1,
                rms_coarse[i],
                rms_fine[i]
            );
        }
        // The former scheme (sgn(θ̇) at every stage) is first order across
        // each switch: within 10% only, against both fine integrations.
        let fixed = with_scheme(&paper, CoulombScheme::FixedStep, 1);
        let (_, rms_fixed) = closed_loop_arm(&fixed, 1, 20.0);
        let fixed_fine = with_scheme(&paper, CoulombScheme::FixedStep, 256);
        let (_, rms_fixed_fine) = closed_loop_arm(&fixed_fine, 256, 20.0);
        for i in 0..3 {
            for reference in [rms_fine[i], rms_fixed_fine[i]] {
                let rel = (rms_fixed[i] / reference - 1.0).abs();
                assert!(
                    rel < 0.10,
                    "fixed, θ{}: {} vs {reference}",
                    i + 1,
                    rms_fixed[i]
                );
            }
            // And it is far further off than the event scheme.
            assert!(
                (rms_fixed[i] / rms_fine[i] - 1.0).abs()
                    > 10.0 * (rms_coarse[i] / rms_fine[i] - 1.0).abs(),
                "θ{}: fixed {} vs events {} (fine {})",
                i + 1,
                rms_fixed[i],
                rms_coarse[i],
                rms_fine[i]
            );
            // The two fine integrations agree with each other.
            let rel = (rms_fixed_fine[i] / rms_fine[i] - 1.0).abs();
            assert!(
                rel < 0.01,
                "θ{}: {} vs {}",
                i + 1,
                rms_fixed_fine[i],
                rms_fine[i]
            );
        }
    }

    /// The paper plant on a still platform, at rest, without disturbance.
    fn resting(coulomb: CoulombScheme, substeps: usize) -> Scenario {
        let mut s = Scenario::paper();
        s.plant.disturbance = Disturbance::none();
        s.initial.qd = [0.0; 6];
        with_scheme(&s, coulomb, substeps)
    }

    #[test]
    fn a_torque_below_breakaway_holds_the_arm_exactly_still() {
        let f = ArmFriction::paper();
        let level: [f64; 3] = core::array::from_fn(|i| f.scale * f.gain[i] * (f.offset[i] + 1.0));
        for (l, want) in level.iter().zip([3.75, 1.95, 1.2]) {
            assert!((l - want).abs() < 1e-12, "{level:?}");
        }
        let u = Actuation {
            wheel_rate: [0.0; 6],
            arm_torque: [0.9 * level[0], -0.9 * level[1], 0.9 * level[2]],
        };
        let mut p = sensed(&resting(CoulombScheme::Events, 1));
        let q0 = p.q();
        for _ in 0..5000 {
            p.step(&u);
            assert_eq!(p.q(), q0);
            assert_eq!(p.qd(), [0.0; 6]);
        }
        assert_eq!(p.event_periods(), 0);
        // The former scheme creeps: sgn(0) = 0 at the first stage lets the
        // torque accelerate the arm, and the rate then chatters about zero.
        let mut p = sensed(&resting(CoulombScheme::FixedStep, 1));
        for _ in 0..5000 {
            p.step(&u);
        }
        let drift = (0..3)
            .map(|i| (p.q()[3 + i] - q0[3 + i]).abs())
            .fold(0.0, f64::max);
        assert!(drift > 1e-4, "fixed step: drift {drift} rad");
    }

    #[test]
    fn a_stuck_joint_breaks_away_when_its_load_reaches_the_level() {
        // Joint 3 at rest under d3 = 2.4 sin t and no torque: the holding
        // torque is −d3, which reaches the breakaway level 1.2 N·m at
        // t* = asin(0.5) = π/6, inside period 523.
        let mut s = resting(CoulombScheme::Events, 1);
        s.plant.disturbance.amplitude = [0.0, 0.0, 2.4];
        s.plant.disturbance.omega = 1.0;
        let t_star = PI / 6.0;
        let k_star = (t_star / s.period_s) as usize;
        assert_eq!(k_star, 523);
        let mut p = sensed(&s);
        let mut fine = sensed(&with_scheme(&s, CoulombScheme::Events, 64));
        let q0 = p.q();
        let mut worst: f64 = 0.0;
        for k in 0..700 {
            p.step(&Actuation::SAFE);
            fine.step(&Actuation::SAFE);
            if k < k_star {
                assert_eq!(p.q(), q0, "k={k}");
                assert_eq!(p.qd(), [0.0; 6], "k={k}");
            } else {
                // Slipping backwards (the holding torque −d3 is negative).
                assert!(p.qd()[5] < 0.0, "k={k}: {:?}", p.qd());
            }
            // At the located time: the rate at the end of each period as
            // the 64-step integration has it.
            let e = (p.qd()[5] - fine.qd()[5]).abs();
            worst = worst.max(e);
        }
        eprintln!("breakaway: rate, 1 event step vs 64: {worst:e} rad/s");
        assert!(worst < 1e-7, "{worst}");
        // Joint 3's breakaway, then joint 2's (its reaction to joint 3).
        assert_eq!(p.events(), 2);
        assert_eq!(fine.events(), 2);
    }

    /// Open-loop torques that make every arm joint slip, stop, stick and
    /// break away repeatedly; the arm angles of each period.
    fn stick_slip_run(s: &Scenario) -> (Vec<[f64; 3]>, u64) {
        let mut p = sensed(s);
        let mut out = Vec::new();
        for k in 0..1500 {
            let t = k as f64 * s.period_s;
            let w = 2.0 * PI * 1.5 * t;
            p.step(&Actuation {
                wheel_rate: [0.0; 6],
                arm_torque: [6.0 * w.sin(), 3.5 * (1.3 * w).cos(), 2.0 * (0.7 * w).sin()],
            });
            out.push([p.q()[3], p.q()[4], p.q()[5]]);
        }
        (out, p.events())
    }

    #[test]
    fn one_event_step_matches_64_through_slips_stops_and_breakaways() {
        let base = resting(CoulombScheme::Events, 1);
        let max_diff = |a: &[[f64; 3]], b: &[[f64; 3]]| {
            a.iter()
                .zip(b)
                .flat_map(|(x, y)| (0..3).map(move |i| (x[i] - y[i]).abs()))
                .fold(0.0, f64::max)
        };
        let (one, events) = stick_slip_run(&base);
        let (fine, fine_events) = stick_slip_run(&with_scheme(&base, CoulombScheme::Events, 64));
        let (fixed, _) = stick_slip_run(&with_scheme(&base, CoulombScheme::FixedStep, 1));
        assert!(events >= 12, "{events} events");
        assert_eq!(events, fine_events);
        let (d_events, d_fixed) = (max_diff(&one, &fine), max_diff(&fixed, &fine));
        assert!(d_events < 1e-5, "1 event step vs 64: {d_events} rad");
        assert!(
            d_fixed > 1e4 * d_events,
            "1 fixed step vs 64 event steps: {d_fixed} rad"
        );
        // Fourth order through all the switches: each halving of the step
        // divides the difference by about 2⁴.
        let e: Vec<f64> = [2usize, 4, 8]
            .iter()
            .map(|&n| {
                max_diff(
                    &stick_slip_run(&with_scheme(&base, CoulombScheme::Events, n)).0,
                    &fine,
                )
            })
            .collect();
        eprintln!("1 fixed step {d_fixed:e}, event steps 1/2/4/8 vs 64: {d_events:e} {e:?}");
        assert!(
            e[0] / e[1] > 10.0 && e[1] / e[2] > 10.0,
            "{d_events:e} {e:?}"
        );
        // The motion is a real one (each joint moved).
        for i in 0..3 {
            let span = one.iter().map(|q| q[i]).fold(f64::NEG_INFINITY, f64::max)
                - one.iter().map(|q| q[i]).fold(f64::INFINITY, f64::min);
            assert!(span > 0.05, "θ{}: span {span}", i + 1);
        }
    }

    #[test]
    fn the_branch_beyond_zero_is_smooth_and_bounded() {
        // exp(−v) and its continuation agree in value and three derivatives
        // at 0 (the fourth jumps from 1 to 0).
        let h = 1e-3;
        let d = |f: &dyn Fn(f64) -> f64, n: usize| -> f64 {
            // n-th one-sided derivative at 0 by finite differences.
            match n {
                1 => (f(h) - f(0.0)) / h,
                2 => (f(2.0 * h) - 2.0 * f(h) + f(0.0)) / (h * h),
                _ => (f(3.0 * h) - 3.0 * f(2.0 * h) + 3.0 * f(h) - f(0.0)) / (h * h * h),
            }
        };
        let right = |v: f64| branch_exp(v);
        let left = |v: f64| branch_exp(-v);
        assert_eq!(branch_exp(0.0), 1.0);
        for n in 1..=3 {
            // Left derivatives mirror: (−1)ⁿ times d/d(−v).
            let (r, l) = (
                d(&right, n),
                if n % 2 == 1 {
                    -d(&left, n)
                } else {
                    d(&left, n)
                },
            );
            assert!((r - l).abs() < 2e-2, "derivative {n}: {r} vs {l}");
        }
        // Continuous at the joins, monotone and bounded beyond.
        for v in [-1.0f64, -2.0] {
            assert!((branch_exp(v - 1e-12) - branch_exp(v + 1e-12)).abs() < 1e-10);
        }
        let mut prev = branch_exp(0.0);
        for k in 1..1000 {
            let v = -0.01 * k as f64;
            let e = branch_exp(v);
            assert!(e >= prev && e <= 31.0 / 6.0 + 1e-12, "v={v}: {e}");
            prev = e;
        }
        assert_eq!(branch_exp(-1e300), 31.0 / 6.0);
        assert!(branch_exp(f64::MAX).is_finite());
    }

    #[test]
    fn carried_trig_stays_within_1e_14() {
        for d in (-1000..=1000).map(|k| k as f64 * TRIG_CARRY_MAX / 1000.0) {
            let (s, c) = small_sin_cos(d);
            let (s0, c0) = d.sin_cos();
            assert!((s - s0).abs() <= 2e-17 && (c - c0).abs() <= 1.2e-16, "{d}");
            let e = small_exp_neg(d);
            assert!((e - (-d).exp()).abs() <= 2.3e-16, "{d}");
        }
        // Platform and arm driven hard from the paper's initial state (the
        // start-up transient included): the carried values against sin_cos
        // of the state after every period.
        let mut p = sensed(&Scenario::paper());
        let mut worst: f64 = 0.0;
        let mut largest: f64 = 0.0;
        for k in 0..20_000 {
            let w = 2.0 * PI * 0.5 * k as f64 * 1e-3;
            p.step(&Actuation {
                wheel_rate: PUSH.wheel_rate,
                arm_torque: [6.0 * w.sin(), 3.5 * (1.3 * w).cos(), 2.0 * (0.7 * w).sin()],
            });
            // Relative to the angle: sin_cos of a stored angle of 300 rad
            // is itself uncertain by its rounding, ulp(300) = 5.7e-14.
            let exact = p.trig_of(&p.x);
            let psi = p.model.angle_terms(&Vector6::from(p.q()));
            let angles = [
                p.x[2], p.x[13], p.x[15], p.x[17], psi[0], psi[1], psi[2], psi[3],
            ];
            for ((a, b), v) in p.trig.iter().zip(&exact).zip(angles) {
                let e = (a.0 - b.0).abs().max((a.1 - b.1).abs());
                worst = worst.max(e / v.abs().max(1.0));
                largest = largest.max(v.abs());
            }
        }
        eprintln!(
            "carried trig: worst {worst:e} (relative to max(1, |angle|)), largest angle {largest}"
        );
        assert!(largest > 100.0, "angles far from zero were carried too");
        assert!(worst < 1e-14, "{worst}");
        assert!(worst > 0.0, "the values were carried, not recomputed");
    }

    #[test]
    fn earliest_root_finds_the_first_of_several() {
        // (s − 0.2)(s − 0.5)(s − 0.9), negated so that it is positive at 0.
        let c = [0.09, -(0.1 + 0.18 + 0.45), 1.6, -1.0];
        assert!((earliest_root(&c) - 0.2).abs() < 1e-15);
        // A quadratic touching down late, and none at all.
        assert!((earliest_root(&[0.25, -1.0, 1.0, 0.0]) - 0.5).abs() < 1e-7);
        assert_eq!(earliest_root(&[1.0, 0.0, 0.0, 0.0]), 1.0);
    }

    #[test]
    fn friction_brings_the_free_arm_to_rest() {
        let mut s = Scenario::paper();
        s.plant.disturbance = Disturbance::none();
        s.initial.qd = [0.0, 0.0, 0.0, 1.0, -1.0, 1.0];
        let mut p = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
        for _ in 0..3000 {
            p.step(&Actuation::SAFE);
        }
        let qd = p.qd();
        assert!(qd[3].abs() + qd[4].abs() + qd[5].abs() < 0.05, "{qd:?}");
    }
}
