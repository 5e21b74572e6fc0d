//! The in-process simulation of Section IV: controller and plant stepped
//! exactly as the two processes step them in lockstep mode (1 kHz, zero-order
//! hold of each command over one period), far faster than real time.

use omm_controller::{ArmLaw, ConfigError, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::scenario::{ControllerKind, Scenario};

/// One logged sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time [s].
    pub t: f64,
    /// Actual `q`.
    pub q: [f64; 6],
    /// Desired `q_d`.
    pub q_des: [f64; 6],
    /// `q_d − q`.
    pub error: [f64; 6],
    /// Commanded wheel rates.
    pub wheel_rate: [f64; 6],
    /// Commanded arm torques.
    pub arm_torque: [f64; 3],
    /// `‖Ŵ‖_F` (0 for CTC).
    pub w_norm: f64,
}

/// Tracking statistics over `t ≥ settle_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tracking {
    /// RMS of each error component.
    pub rms_after_settle: [f64; 6],
    /// Max |error| of each component.
    pub max_after_settle: [f64; 6],
    /// Window start [s].
    pub settle_s: f64,
    /// Samples in the window.
    pub samples: u64,
}

/// Accumulates [`Tracking`] statistics.
#[derive(Debug, Clone, Copy, Default)]
pub struct TrackingAcc {
    sum_sq: [f64; 6],
    max: [f64; 6],
    n: u64,
    settle_s: f64,
}

impl TrackingAcc {
    /// Statistics over `t ≥ settle_s`.
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            ..Self::default()
        }
    }

    /// Adds a sample at time `t`.
    pub fn add(&mut self, t: f64, error: &[f64; 6]) {
        if t + 1e-12 < self.settle_s {
            return;
        }
        self.n += 1;
        for i in 0..6 {
            self.sum_sq[i] += error[i] * error[i];
            self.max[i] = self.max[i].max(error[i].abs());
        }
    }

    /// The statistics (zeros when no sample fell in the window).
    pub fn finish(&self) -> Tracking {
        let n = self.n.max(1) as f64;
        Tracking {
            rms_after_settle: core::array::from_fn(|i| (self.sum_sq[i] / n).sqrt()),
            max_after_settle: self.max,
            settle_s: self.settle_s,
            samples: self.n,
        }
    }
}

/// Options of one in-process run.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    /// AHC or CTC.
    pub kind: ControllerKind,
    /// Simulated duration [s].
    pub duration_s: f64,
    /// Learning-law sign: −1 corrected, +1 as printed in eq. (30).
    pub learning_sign: f64,
    /// Log every `log_every`-th period (1 = every ms).
    pub log_every: u64,
}

/// Runs `scenario` and calls `on_row` for every logged period; returns the
/// tracking statistics.
pub fn run(
    scenario: &Scenario,
    opts: &SimOptions,
    mut on_row: impl FnMut(&Row),
) -> Result<Tracking, ConfigError> {
    let mut cfg = LawConfig::new(
        opts.kind,
        &scenario.controller,
        &scenario.trajectory,
        scenario.period_s,
    )?;
    cfg.learning_sign = opts.learning_sign;
    let mut law = ArmLaw::new(cfg)?;
    let mut plant = SimPlant::new(&scenario.plant, &scenario.initial, scenario.period_s)?;
    let steps = (opts.duration_s / scenario.period_s).round() as u64;
    let mut acc = TrackingAcc::new(scenario.settle_s);
    let log_every = opts.log_every.max(1);
    for k in 0..=steps {
        let state = plant.state();
        let t = state.sim_time_ns as f64 * 1e-9;
        let cmd = law.update(&state, t);
        let d = law.diagnostics();
        acc.add(t, &d.error);
        if k % log_every == 0 {
            on_row(&Row {
                t,
                q: state.q,
                q_des: d.desired.q,
                error: d.error,
                wheel_rate: cmd.wheel_rate,
                arm_torque: cmd.arm_torque,
                w_norm: d.w_norm,
            });
        }
        if k < steps {
            plant.step(&Actuation::from_command(&cmd));
        }
    }
    Ok(acc.finish())
}
