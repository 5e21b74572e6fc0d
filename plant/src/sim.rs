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
//!   period is the default; the test `one_rk4_step_matches_a_fine_integration`
//!   compares it with 256 substeps.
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
use omm_shared::kinematics::{wheel_jacobian, wheel_jacobian_pinv, WheelJacobian};
use omm_shared::linalg::solve_spd3;
use omm_shared::params::WheelParams;
use omm_shared::scenario::{
    ActuatorSpec, ArmFriction, Disturbance, InitialState, PlantSpec, RateSensing, ScenarioError,
    SensorSpec, ServoModel,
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
        let first = plant.sample(None);
        plant.samples = [first; DELAY_SLOTS];
        Ok(plant)
    }

    /// The true wheel rates `ζ̇ = J0 q̇1`.
    fn true_wheel_rates(&self) -> [f64; 6] {
        (self.j0(&self.x) * Vector3::new(self.x[6], self.x[7], self.x[8])).into()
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

    /// Time derivative of the integrator state under `u` at time `t`.
    fn deriv(&mut self, t: f64, x: &X, u: &Actuation, hold_platform: bool) -> X {
        let q = Vector6::from_fn(|i, _| x[i]);
        let qd = Vector6::from_fn(|i, _| x[6 + i]);
        let qd1 = Vector3::new(qd[0], qd[1], qd[2]);
        let j0 = self.j0(x);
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
        let (rows, bias) = self.model.arm_rows_mut(&q, &qd, &mut self.data);
        let m21 = rows.fixed_view::<3, 3>(0, 0);
        let m22 = rows.fixed_view::<3, 3>(0, 3).into_owned();
        let fr = self.friction.torque(&[qd[3], qd[4], qd[5]]);
        let di = self.disturbance.torque(t);
        let rhs = Vector3::from_fn(|i, _| u.arm_torque[i] - bias[i] - fr[i] - di[i]) - m21 * qdd1;
        let qdd2 = solve_spd3(&m22, &rhs).unwrap_or_else(Vector3::zeros);
        let zd = j0 * qd1;
        let mut dx = X::zeros();
        for i in 0..6 {
            dx[i] = qd[i];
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

    /// `n` classic RK4 steps over one period from `x0` under `u` into `self.x`.
    fn rk4(&mut self, x0: &X, u: &Actuation, ideal: bool, n: usize) {
        let h = self.period_s / n as f64;
        let mut x = *x0;
        for k in 0..n {
            let t = self.time_s + k as f64 * h;
            let k1 = self.deriv(t, &x, u, ideal);
            let k2 = self.deriv(t + 0.5 * h, &(x + 0.5 * h * k1), u, ideal);
            let k3 = self.deriv(t + 0.5 * h, &(x + 0.5 * h * k2), u, ideal);
            let k4 = self.deriv(t + h, &(x + h * k3), u, ideal);
            x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        self.x = x;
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
        }
        let x0 = self.x;
        self.rk4(&x0, u, ideal, self.substeps);
        self.steps += 1;
        self.time_s = self.steps as f64 * self.period_s;
        self.last_actuation = *u;
    }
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

    #[test]
    fn one_rk4_step_matches_a_fine_integration() {
        // The default (one RK4 step per 1 ms period) against 256 substeps,
        // over 20 s of the paper scenario's CTC closed loop.
        //
        // Smooth dynamics (d2 kept, no Coulomb term): RK4 is fourth order
        // (measured: 4 substeps are 4⁴ times closer than 1). The largest
        // difference falls in the start-up transient, when the platform
        // servo accelerates at ~4000 m/s² against an arm 1 rad off its
        // trajectory; after settling it is tiny.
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
        // With the paper's Coulomb term, sgn(θ̇) switches inside steps (under
        // CTC an arm rate changes sign in almost every period: stick-slip
        // chatter), and every fixed-step method drops to first order there.
        // What the simulator reports — the RMS tracking error after settling
        // — agrees within 10% (measured 6% on θ1; the former default of 4
        // substeps is first order there too).
        let paper = Scenario::paper();
        let (_, rms_coarse) = closed_loop_arm(&paper, 1, 20.0);
        let (_, rms_fine) = closed_loop_arm(&paper, 256, 20.0);
        for i in 0..3 {
            let rel = (rms_coarse[i] / rms_fine[i] - 1.0).abs();
            assert!(
                rel < 0.10,
                "θ{}: RMS {} vs {} (fine)",
                i + 1,
                rms_coarse[i],
                rms_fine[i]
            );
        }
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
