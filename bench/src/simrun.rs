//! The in-process simulation of Section IV: controller and plant stepped
//! exactly as the two processes step them in lockstep mode (1 kHz, zero-order
//! hold of each command over one period), far faster than real time.
//!
//! The statistics and the logged rows use the plant's *true* state against
//! `q_d` at the true time, not the measured state the controller sees (they
//! are the same with ideal sensors; with the sensor models of
//! `[plant.sensors]` the measured one is quantised, noisy or late).

use omm_controller::{ArmLaw, ConfigError, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::scenario::{ControllerKind, Scenario};

pub use omm_shared::trajlog::{Row, Tracking, TrackingAcc};

/// The cost of the arm torque over `t ≥ settle_s`: per joint, the RMS of
/// `τ` and of its change from one period to the next, `Δτ[k] = τ[k] − τ[k−1]`
/// (a controller that wins on error by chattering the motors shows here).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct TorqueCost {
    /// RMS of `τ` per joint [N·m].
    pub tau_rms: [f64; 3],
    /// RMS of `Δτ` per period per joint [N·m].
    pub dtau_rms: [f64; 3],
}

/// Accumulates [`TorqueCost`].
#[derive(Debug, Clone, Copy, Default)]
pub struct TorqueAcc {
    settle_s: f64,
    prev: Option<[f64; 3]>,
    sum_tau: [f64; 3],
    sum_dtau: [f64; 3],
    n: u64,
    n_d: u64,
}

impl TorqueAcc {
    /// Statistics over `t ≥ settle_s`.
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            ..Self::default()
        }
    }

    /// Adds the torque commanded at `t`.
    pub fn add(&mut self, t: f64, tau: &[f64; 3]) {
        let prev = self.prev.replace(*tau);
        if t + 1e-12 < self.settle_s {
            return;
        }
        self.n += 1;
        for i in 0..3 {
            self.sum_tau[i] += tau[i] * tau[i];
        }
        if let Some(p) = prev {
            self.n_d += 1;
            for i in 0..3 {
                let d = tau[i] - p[i];
                self.sum_dtau[i] += d * d;
            }
        }
    }

    /// The statistics (zeros without samples).
    pub fn finish(&self) -> TorqueCost {
        let (n, nd) = (self.n.max(1) as f64, self.n_d.max(1) as f64);
        TorqueCost {
            tau_rms: core::array::from_fn(|i| (self.sum_tau[i] / n).sqrt()),
            dtau_rms: core::array::from_fn(|i| (self.sum_dtau[i] / nd).sqrt()),
        }
    }
}

/// What one run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimResult {
    /// Tracking error statistics.
    pub tracking: Tracking,
    /// Torque cost.
    pub torque: TorqueCost,
    /// `‖Ŵ‖_F` at the end (0 without a network).
    pub final_w_norm: f64,
    /// Largest `‖Ŵ‖_F` seen.
    pub max_w_norm: f64,
}

impl SimResult {
    /// Whether every figure is finite (a diverged run is not).
    pub fn is_finite(&self) -> bool {
        self.tracking
            .rms_after_settle
            .iter()
            .chain(&self.torque.dtau_rms)
            .all(|v| v.is_finite())
    }
}

/// Options of one in-process run.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    /// AHC, CTC or TDE.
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
    on_row: impl FnMut(&Row),
) -> Result<Tracking, ConfigError> {
    run_full(scenario, opts, on_row).map(|r| r.tracking)
}

/// [`run`], with the torque cost and the weight norm as well.
pub fn run_full(
    scenario: &Scenario,
    opts: &SimOptions,
    mut on_row: impl FnMut(&Row),
) -> Result<SimResult, ConfigError> {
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
    let mut torque = TorqueAcc::new(scenario.settle_s);
    let mut max_w: f64 = 0.0;
    let mut last_w = 0.0;
    let log_every = opts.log_every.max(1);
    for k in 0..=steps {
        let state = plant.state();
        let t = state.sim_time_ns as f64 * 1e-9;
        let cmd = law.update(&state, t);
        let d = law.diagnostics();
        let truth = plant.q();
        let des = scenario.trajectory.eval(plant.time_s());
        let error: [f64; 6] = core::array::from_fn(|i| des.q[i] - truth[i]);
        acc.add(t, &error);
        torque.add(t, &cmd.arm_torque);
        last_w = d.w_norm;
        max_w = max_w.max(d.w_norm);
        if !cmd.arm_torque.iter().all(|v| v.is_finite()) {
            // Diverged: the remaining periods would only add NaN.
            let mut tracking = acc.finish();
            tracking.rms_after_settle = [f64::NAN; 6];
            return Ok(SimResult {
                tracking,
                torque: TorqueCost {
                    tau_rms: [f64::NAN; 3],
                    dtau_rms: [f64::NAN; 3],
                },
                final_w_norm: f64::NAN,
                max_w_norm: f64::NAN,
            });
        }
        if k % log_every == 0 {
            on_row(&Row {
                t,
                q: truth,
                q_des: des.q,
                error,
                wheel_rate: cmd.wheel_rate,
                arm_torque: cmd.arm_torque,
                w_norm: d.w_norm,
            });
        }
        if k < steps {
            plant.step(&Actuation::from_command(&cmd));
        }
    }
    Ok(SimResult {
        tracking: acc.finish(),
        torque: torque.finish(),
        final_w_norm: last_w,
        max_w_norm: max_w,
    })
}
