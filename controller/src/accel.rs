//! The one `q̈2` estimator every law that needs an arm acceleration uses
//! (AHC's network input, TDE's `q̈2(t−L)`, and AHC-TDE, which reads TDE's):
//! the backward difference of the last two measured rates over the state's
//! time step, optionally through a first-order low-pass filter.
//!
//! Each law keeps its own cut-off (`controller.rbf.accel_filter_hz`,
//! `controller.tde.accel_filter_hz`) because the paper's AHC reads a 30 Hz
//! estimate and TDE the raw difference, but the code, and so what a tuning
//! run can choose from, is the same for all of them: no controller wins on a
//! better estimator alone.
//!
//! Real-time safe: fixed-size state, no allocation, no lock.

use nalgebra::Vector3;

/// Filtered backward difference of `q̇2`.
#[derive(Debug, Clone)]
pub struct AccelEstimator {
    /// Cut-off [Hz]; 0 = the raw difference.
    cutoff_hz: f64,
    prev_qd: Vector3<f64>,
    est: Vector3<f64>,
    have_prev: bool,
}

impl AccelEstimator {
    /// An estimator with no history; `cutoff_hz = 0` gives the raw difference.
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            cutoff_hz,
            prev_qd: Vector3::zeros(),
            est: Vector3::zeros(),
            have_prev: false,
        }
    }

    /// Forgets the history (estimate 0, next rate starts afresh).
    pub fn reset(&mut self) {
        self.est = Vector3::zeros();
        self.have_prev = false;
    }

    /// Feeds the rates `qd` measured `dt` [s] after the previous ones and
    /// returns the estimate. `dt ≤ 0` (the same state again) changes
    /// nothing; the first call only stores the rates.
    #[inline]
    pub fn update(&mut self, qd: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        if self.have_prev && dt <= 0.0 {
            return self.est;
        }
        if self.have_prev {
            let raw = (qd - self.prev_qd) / dt;
            if self.cutoff_hz > 0.0 {
                let tau = 1.0 / (2.0 * core::f64::consts::PI * self.cutoff_hz);
                self.est += dt / (tau + dt) * (raw - self.est);
            } else {
                self.est = raw;
            }
        }
        self.prev_qd = *qd;
        self.have_prev = true;
        self.est
    }

    /// Whether a previous rate is stored (an estimate exists).
    pub fn has_history(&self) -> bool {
        self.have_prev
    }

    /// The last estimate.
    pub fn estimate(&self) -> &Vector3<f64> {
        &self.est
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_difference_and_filter() {
        let mut a = AccelEstimator::new(0.0);
        a.update(&Vector3::new(1.0, 0.0, 0.0), 1e-3);
        let e = a.update(&Vector3::new(1.002, 0.0, -0.001), 1e-3);
        assert!((e - Vector3::new(2.0, 0.0, -1.0)).norm() < 1e-9);
        // Repeated state: unchanged.
        assert_eq!(a.update(&Vector3::zeros(), 0.0), e);
        // Filtered: a step of raw acceleration 1 reaches 1 − exp(−t/τ).
        let mut f = AccelEstimator::new(10.0);
        let mut qd = 0.0;
        f.update(&Vector3::zeros(), 1e-3);
        let mut est = 0.0;
        for _ in 0..1000 {
            qd += 1e-3;
            est = f.update(&Vector3::new(qd, qd, qd), 1e-3)[0];
        }
        assert!((est - 1.0).abs() < 1e-6, "{est}");
    }
}
