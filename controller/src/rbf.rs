//! The RBF network of Section III.B.2, eqs. (17)–(25), and its learning law.
//!
//! Input `z = [q2, q̇2, q̈2]` (9 values), normalised per component,
//! `z̃_k = z_k / s_k`. Hidden node `j`: `φ_j = exp(−‖z̃ − c_j‖² / (2 σ²))`
//! (eq. 19 with the vector `z` in place of eq. (18)'s misprinted sum).
//! Output `ρ̂ = Ŵ φ` (eq. 25), `Ŵ` is `3 × n`.
//!
//! Learning law, sign corrected (`docs/paper-corrections.md`): with
//! `x = [e2, ė2]` and `ẋ = A x + B (ρ̂ − ρ)`, the Lyapunov function (32)
//! decreases for `Ŵ̇ = −Bᵀ P x φᵀ Λ⁻¹`; here `Λ⁻¹ = γ I`. Optional, off by
//! default: σ-modification (`− σ_m Ŵ`) and projection onto `‖Ŵ‖_F ≤ w_max`
//! (Assumption 2).
//!
//! Storage: every buffer is allocated once in [`Rbf::new`] (the node count is
//! a configuration value) and never resized: [`Rbf::output`] and
//! [`Rbf::learn`] are real-time safe (no allocation, no lock).

use nalgebra::Vector3;
use omm_shared::scenario::{CentreLayout, RbfSpec};

/// The first nine primes: the Halton bases of the nine inputs.
const HALTON_BASES: [u64; INPUTS] = [2, 3, 5, 7, 11, 13, 17, 19, 23];

/// Element `index` (≥ 1) of the van der Corput sequence in `base`, in [0, 1).
fn van_der_corput(mut index: u64, base: u64) -> f64 {
    let (mut v, mut f) = (0.0, 1.0 / base as f64);
    while index > 0 {
        v += (index % base) as f64 * f;
        index /= base;
        f /= base as f64;
    }
    v
}

/// Input dimension: `q2, q̇2, q̈2`.
pub const INPUTS: usize = 9;

/// The network and its weights.
#[derive(Debug, Clone)]
pub struct Rbf {
    centres: Box<[[f64; INPUTS]]>,
    inv_scale: [f64; INPUTS],
    inv_two_sigma_sq: f64,
    gamma: f64,
    dead_zone: f64,
    sigma_mod: f64,
    w_max: f64,
    normalise: bool,
    /// `Ŵ` stored node-major: `w[j]` is column `j` (3 outputs).
    w: Box<[[f64; 3]]>,
    /// `φ` of the last [`Rbf::output`] call.
    phi: Box<[f64]>,
}

impl Rbf {
    /// Builds the network of `spec` with zero weights (`Ŵ(0) = 0`, Section IV).
    /// Centres, in normalised units:
    /// * `diagonal`: `c_j = (−span + 2·span·j/(n−1)) · [1, …, 1]` (one node at
    ///   the origin when `n = 1`);
    /// * `halton`: node 0 at the origin, node `j ≥ 1` at
    ///   `span · (2 h_k(j) − 1)` on axis `k`, `h_k` the van der Corput
    ///   sequence in the `k`-th prime base — a low-discrepancy fill of the box.
    ///
    /// Not real-time safe: allocates the buffers.
    pub fn new(spec: &RbfSpec) -> Self {
        let n = spec.nodes.max(1);
        let span = spec.centre_span;
        let centres = (0..n)
            .map(|j| match spec.centres {
                CentreLayout::Diagonal => {
                    let v = if n == 1 {
                        0.0
                    } else {
                        -span + 2.0 * span * j as f64 / (n - 1) as f64
                    };
                    [v; INPUTS]
                }
                CentreLayout::Halton if j == 0 => [0.0; INPUTS],
                CentreLayout::Halton => core::array::from_fn(|k| {
                    span * (2.0 * van_der_corput(j as u64, HALTON_BASES[k]) - 1.0)
                }),
            })
            .collect::<Vec<_>>()
            .into_boxed_slice();
        Self {
            centres,
            inv_scale: core::array::from_fn(|k| 1.0 / spec.input_scale[k]),
            inv_two_sigma_sq: 1.0 / (2.0 * spec.width * spec.width),
            gamma: spec.gamma,
            dead_zone: spec.dead_zone,
            sigma_mod: spec.sigma_mod,
            w_max: spec.w_max,
            normalise: spec.normalise,
            w: vec![[0.0; 3]; n].into_boxed_slice(),
            phi: vec![0.0; n].into_boxed_slice(),
        }
    }

    /// Node count `n`.
    pub fn nodes(&self) -> usize {
        self.w.len()
    }

    /// `φ(z)` into the internal buffer and `ρ̂ = Ŵ φ`, eqs. (19), (25).
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn output(&mut self, z: &[f64; INPUTS]) -> Vector3<f64> {
        let mut zn = [0.0; INPUTS];
        for k in 0..INPUTS {
            zn[k] = z[k] * self.inv_scale[k];
        }
        let mut sum = 0.0;
        for (j, c) in self.centres.iter().enumerate() {
            let mut d2 = 0.0;
            for k in 0..INPUTS {
                let d = zn[k] - c[k];
                d2 += d * d;
            }
            let phi = (-d2 * self.inv_two_sigma_sq).exp();
            self.phi[j] = phi;
            sum += phi;
        }
        if self.normalise {
            // Partition of unity; far from every centre (sum underflows)
            // the output is 0 rather than NaN.
            let k = if sum > 1e-300 { 1.0 / sum } else { 0.0 };
            for p in self.phi.iter_mut() {
                *p *= k;
            }
        }
        let mut y = Vector3::zeros();
        for (w, phi) in self.w.iter().zip(self.phi.iter()) {
            y[0] += w[0] * phi;
            y[1] += w[1] * phi;
            y[2] += w[2] * phi;
        }
        y
    }

    /// One explicit-Euler step of the learning law over `dt` [s], with
    /// `s = Bᵀ P x` and the `φ` of the last [`Rbf::output`]:
    /// `Ŵ ← Ŵ + dt (−γ s φᵀ − σ_m Ŵ)`, then the optional projection.
    /// `sign = −1` is the corrected law; `+1` reproduces eq. (30) as printed
    /// (only for the regression test that shows it diverges). With a dead
    /// zone `δ > 0`, `γ` is scaled by `max(0, 1 − δ/‖s‖)`: no adaptation on
    /// signals the size of sensor noise, the full rate on large errors.
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn learn(&mut self, s: &Vector3<f64>, dt: f64, sign: f64) {
        let mut g = sign * self.gamma * dt;
        if self.dead_zone > 0.0 {
            let n = s.norm();
            g *= if n > self.dead_zone {
                1.0 - self.dead_zone / n
            } else {
                0.0
            };
        }
        let leak = 1.0 - self.sigma_mod * dt;
        let mut norm_sq = 0.0;
        for (w, phi) in self.w.iter_mut().zip(self.phi.iter()) {
            for i in 0..3 {
                w[i] = leak * w[i] + g * s[i] * phi;
                norm_sq += w[i] * w[i];
            }
        }
        if self.w_max > 0.0 && norm_sq > self.w_max * self.w_max {
            let k = self.w_max / norm_sq.sqrt();
            for w in self.w.iter_mut() {
                for v in w.iter_mut() {
                    *v *= k;
                }
            }
        }
    }

    /// Frobenius norm `‖Ŵ‖_F`.
    pub fn weight_norm(&self) -> f64 {
        self.w
            .iter()
            .map(|w| w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            .sum::<f64>()
            .sqrt()
    }

    /// Resets `Ŵ` to zero.
    pub fn reset(&mut self) {
        for w in self.w.iter_mut() {
            *w = [0.0; 3];
        }
    }

    /// Test hook: a NaN weight, so the next output is non-finite.
    #[cfg(test)]
    pub(crate) fn poison_for_test(&mut self) {
        self.w[0] = [f64::NAN; 3];
    }

    /// `φ` of the last evaluation.
    pub fn phi(&self) -> &[f64] {
        &self.phi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_is_one_at_a_centre_and_decays_with_distance() {
        let spec = RbfSpec {
            nodes: 3,
            ..RbfSpec::default()
        };
        let mut rbf = Rbf::new(&spec);
        // Centre 1 is the origin.
        rbf.output(&[0.0; INPUTS]);
        assert!((rbf.phi()[1] - 1.0).abs() < 1e-15);
        // Centres 0 and 2 at ∓1 on every normalised axis: ‖z̃ − c‖² = 9.
        let expect = (-9.0 / (2.0 * spec.width * spec.width)).exp();
        assert!((rbf.phi()[0] - expect).abs() < 1e-15);
        assert!((rbf.phi()[2] - expect).abs() < 1e-15);
    }

    #[test]
    fn learning_moves_the_output_against_s() {
        // With the corrected sign, a positive s (e.g. e2 > 0 ⇒ q2 lags) must
        // lower ρ̂ along that axis: ρ̂ ← ρ̂ − γ dt ‖φ‖² s.
        let mut rbf = Rbf::new(&RbfSpec::default());
        let z = [0.1; INPUTS];
        assert_eq!(rbf.output(&z), Vector3::zeros());
        let s = Vector3::new(1.0, -2.0, 0.0);
        rbf.learn(&s, 1e-3, -1.0);
        let y = rbf.output(&z);
        let phi2: f64 = rbf.phi().iter().map(|p| p * p).sum();
        let expect = -RbfSpec::default().gamma * 1e-3 * phi2 * s;
        assert!((y - expect).norm() < 1e-12, "{y} vs {expect}");
    }

    #[test]
    fn projection_bounds_the_weight_norm() {
        let spec = RbfSpec {
            w_max: 0.5,
            ..RbfSpec::default()
        };
        let mut rbf = Rbf::new(&spec);
        rbf.output(&[0.0; INPUTS]);
        for _ in 0..1000 {
            rbf.learn(&Vector3::new(10.0, 10.0, 10.0), 1e-3, -1.0);
        }
        assert!((rbf.weight_norm() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn halton_centres_fill_the_box_off_the_diagonal() {
        let spec = RbfSpec {
            nodes: 16,
            centres: CentreLayout::Halton,
            ..RbfSpec::default()
        };
        let rbf = Rbf::new(&spec);
        assert_eq!(rbf.centres[0], [0.0; INPUTS]);
        // Node 1: h_k(1) = 1/base_k, so c = 2/base − 1 per axis.
        for k in 0..INPUTS {
            let expect = 2.0 / HALTON_BASES[k] as f64 - 1.0;
            assert!((rbf.centres[1][k] - expect).abs() < 1e-15);
        }
        // Every centre inside the box, and no centre on the diagonal.
        for c in rbf.centres.iter().skip(1) {
            assert!(c.iter().all(|v| v.abs() <= 1.0));
            assert!(c.iter().any(|v| (v - c[0]).abs() > 1e-3), "{c:?}");
        }
    }

    #[test]
    fn dead_zone_stops_learning_on_small_signals_only() {
        let spec = RbfSpec {
            dead_zone: 1.0,
            ..RbfSpec::default()
        };
        let mut rbf = Rbf::new(&spec);
        rbf.output(&[0.0; INPUTS]);
        rbf.learn(&Vector3::new(0.9, 0.0, 0.0), 1e-3, -1.0);
        assert_eq!(rbf.weight_norm(), 0.0);
        // ‖s‖ = 4: γ scaled by 1 − 1/4.
        let mut plain = Rbf::new(&RbfSpec::default());
        plain.output(&[0.0; INPUTS]);
        plain.learn(&Vector3::new(4.0, 0.0, 0.0), 1e-3, -1.0);
        rbf.learn(&Vector3::new(4.0, 0.0, 0.0), 1e-3, -1.0);
        assert!((rbf.weight_norm() - 0.75 * plain.weight_norm()).abs() < 1e-12);
    }

    #[test]
    fn normalised_nodes_sum_to_one_anywhere() {
        let spec = RbfSpec {
            nodes: 16,
            centres: CentreLayout::Halton,
            normalise: true,
            ..RbfSpec::default()
        };
        let mut rbf = Rbf::new(&spec);
        for z in [[0.0; INPUTS], [5.0; INPUTS], [-6.0; INPUTS]] {
            rbf.output(&z);
            let s: f64 = rbf.phi().iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "{s}");
        }
        // Far beyond every centre the sum underflows: φ = 0, not NaN.
        rbf.output(&[1e6; INPUTS]);
        assert!(rbf.phi().iter().all(|p| *p == 0.0));
    }

    #[test]
    fn sigma_modification_leaks_weights_to_zero() {
        let spec = RbfSpec {
            sigma_mod: 10.0,
            ..RbfSpec::default()
        };
        let mut rbf = Rbf::new(&spec);
        rbf.output(&[0.0; INPUTS]);
        rbf.learn(&Vector3::new(1.0, 0.0, 0.0), 1e-3, -1.0);
        let n0 = rbf.weight_norm();
        for _ in 0..1000 {
            rbf.learn(&Vector3::zeros(), 1e-3, -1.0);
        }
        assert!(rbf.weight_norm() < n0 * (-9.0f64).exp());
    }
}
