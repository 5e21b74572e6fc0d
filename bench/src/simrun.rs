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
        let truth = plant.q();
        let des = scenario.trajectory.eval(plant.time_s());
        let error: [f64; 6] = core::array::from_fn(|i| des.q[i] - truth[i]);
        acc.add(t, &error);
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
    Ok(acc.finish())
}
