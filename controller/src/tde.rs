//! Time-delay estimation control (TDE), the stronger baseline
//! (`--controller tde`).
//!
//! The arm's dynamics `M(q) q̈ + N(q, q̇, t) = τ` are rewritten with a
//! constant diagonal `M̄` as `M̄ q̈ + H = τ`, `H = (M − M̄) q̈ + N`. Everything
//! unknown is lumped into `H`, and `H` is estimated from one period ago,
//! `Ĥ = τ(t−L) − M̄ q̈(t−L)`. Imposing `q̈ = q̈d + kd ė + kp e` gives
//!
//! `τ = M̄ (q̈2d + kd2 ė2 + kp2 e2) + τ(t−L) − M̄ q̈2(t−L)`,
//!
//! with `L` one control period: `τ(t−L)` is the previous command after the
//! controller's own torque limit (so the estimate does not wind up while
//! saturated), and `q̈2(t−L)` is the backward difference of the last two
//! measured `q̇2` over the state's time step, optionally through a
//! first-order filter (`controller.tde.accel_filter_hz`). No model is used
//! beyond `M̄`; the platform's reaction on the arm is part of `H` too.
//!
//! The closed loop is stable when `‖I − M⁻¹ M̄‖ < 1` over the workspace
//! (roughly `0 < M̄_ii < 2 M_ii`): `M̄` must stay below twice the smallest
//! arm inertia. Noise in `q̈(t−L)` enters the torque multiplied by `M̄`.
//!
//! Real-time safe: fixed-size state, no allocation, no lock.

use crate::accel::AccelEstimator;
use nalgebra::Vector3;
use omm_shared::scenario::TdeSpec;

/// The TDE state: the previous torque, and the shared `q̈2` estimator
/// ([`crate::accel`]).
#[derive(Debug, Clone)]
pub struct Tde {
    mbar: Vector3<f64>,
    accel: AccelEstimator,
    prev_tau: Vector3<f64>,
    last_out: Vector3<f64>,
}

impl Tde {
    /// A controller with no history (`τ(t−L) = 0`, `q̈(t−L) = 0`).
    pub fn new(spec: &TdeSpec) -> Self {
        Self {
            mbar: Vector3::from(spec.mbar),
            accel: AccelEstimator::new(spec.accel_filter_hz),
            prev_tau: Vector3::zeros(),
            last_out: Vector3::zeros(),
        }
    }

    /// Forgets the history (after a Hold): the next step starts as on the
    /// first cycle.
    pub fn reset(&mut self) {
        self.prev_tau = Vector3::zeros();
        self.accel.reset();
    }

    /// `M̄` (diagonal).
    pub fn mbar(&self) -> &Vector3<f64> {
        &self.mbar
    }

    /// The `q̈2(t−L)` estimate of the last step.
    pub fn qdd2_est(&self) -> &Vector3<f64> {
        self.accel.estimate()
    }

    /// The TDE torque for the outer-loop acceleration `v = q̈2d + kd2 ė2 +
    /// kp2 e2`, from the measured arm rates `qd2`, `dt` [s] after the
    /// previous state. `dt = 0` (the same state again) returns the previous
    /// torque and changes nothing.
    pub fn torque(&mut self, v: &Vector3<f64>, qd2: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        let had = self.accel.has_history();
        if had && dt <= 0.0 {
            return self.last_out;
        }
        let qdd = self.accel.update(qd2, dt);
        let h = if had {
            self.prev_tau - self.mbar.component_mul(&qdd)
        } else {
            Vector3::zeros()
        };
        self.last_out = self.mbar.component_mul(v) + h;
        self.last_out
    }

    /// Records the torque actually commanded this step (after the
    /// controller's limits): it is `τ(t−L)` of the next step.
    pub fn record(&mut self, tau: &Vector3<f64>) {
        self.prev_tau = *tau;
        self.last_out = *tau;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> TdeSpec {
        TdeSpec {
            mbar: [0.2, 0.1, 0.02],
            accel_filter_hz: 0.0,
        }
    }

    #[test]
    fn torque_is_the_time_delay_estimate_formula() {
        let mut t = Tde::new(&spec());
        let v0 = Vector3::new(1.0, 2.0, 3.0);
        // First step: no history, τ = M̄ v.
        let tau0 = t.torque(&v0, &Vector3::new(0.5, 0.0, -0.5), 1e-3);
        assert!((tau0 - Vector3::new(0.2, 0.2, 0.06)).norm() < 1e-15);
        let applied = Vector3::new(0.15, 0.2, 0.06);
        t.record(&applied);
        // Second step: τ = M̄ v + τ(t−L) − M̄ (q̇ − q̇(t−L))/L.
        let qd = Vector3::new(0.501, 0.002, -0.5);
        let v1 = Vector3::new(-1.0, 0.0, 4.0);
        let tau1 = t.torque(&v1, &qd, 1e-3);
        let qdd = Vector3::new(1.0, 2.0, 0.0);
        let mbar = Vector3::new(0.2, 0.1, 0.02);
        let expect = mbar.component_mul(&v1) + applied - mbar.component_mul(&qdd);
        assert!((tau1 - expect).norm() < 1e-9, "{tau1} vs {expect}");
        // A repeated state (dt = 0) returns the same torque, no new estimate.
        t.record(&tau1);
        let again = t.torque(&v0, &Vector3::zeros(), 0.0);
        assert_eq!(again, tau1);
        assert!((t.qdd2_est() - qdd).norm() < 1e-9);
    }

    #[test]
    fn on_a_known_plant_tde_cancels_an_unknown_constant_load() {
        // Scalar plant m q̈ = τ − d with m = 0.3, d = 2 (unknown to TDE).
        // With v = 0 the law drives q̈ to 0 within a few periods.
        let (m, d, dt) = (0.3, 2.0, 1e-3);
        let mut t = Tde::new(&TdeSpec {
            mbar: [0.2, 0.2, 0.2],
            accel_filter_hz: 0.0,
        });
        let mut qd = 0.0;
        let mut acc = 0.0;
        for _ in 0..200 {
            let tau = t.torque(&Vector3::zeros(), &Vector3::new(qd, qd, qd), dt)[0];
            t.record(&Vector3::new(tau, tau, tau));
            acc = (tau - d) / m;
            qd += acc * dt;
        }
        assert!(acc.abs() < 1e-6, "residual acceleration {acc}");
    }
}
