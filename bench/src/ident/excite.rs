//! Exciting trajectories: a finite Fourier series per coordinate (platform
//! included),
//!
//! `q_i(t) = q0_i + Σ_{k=1..K} a_ik sin(k ω t) + b_ik (cos(k ω t) − 1)`,
//!
//! with `a_i1`, `b_i1` chosen so that `q̇(0) = q̈(0) = 0` (the motion starts,
//! and every period ends, at rest in `q0`, the pose the controller holds
//! before the first message), each coordinate scaled so that its peak rate
//! is a fixed fraction of `[trajectory] max_rate`, and the rest chosen by a
//! seeded random search that minimises the condition number of the
//! identification regressor (rod parameters + friction, columns scaled to
//! unit norm) over one period.

use super::regressor::Geometry;
use super::{condition, row, Param, COND_LIMIT};
use nalgebra::DMatrix;
use omm_shared::scenario::Trajectory;

/// Peak rate of each coordinate as a fraction of `max_rate`: the arm
/// joints 0.8, the platform 0.4 (x, y, θb).
pub const RATE_FRACTION: [f64; 6] = [0.8, 0.8, 0.8, 0.8, 0.8, 0.8];

/// A Fourier trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Fourier {
    /// Fundamental ω = 2π / period [rad/s].
    pub omega: f64,
    /// Start (and end of each period) `q0`.
    pub q0: [f64; 6],
    /// `a[i][k]`, `b[i][k]` for harmonic k + 1.
    pub a: [Vec<f64>; 6],
    /// See `a`.
    pub b: [Vec<f64>; 6],
}

impl Fourier {
    /// `q`, `q̇`, `q̈` at `t`.
    pub fn eval(&self, t: f64) -> ([f64; 6], [f64; 6], [f64; 6]) {
        let mut q = self.q0;
        let mut qd = [0.0; 6];
        let mut qdd = [0.0; 6];
        for i in 0..6 {
            for k in 0..self.a[i].len() {
                let w = (k + 1) as f64 * self.omega;
                let (s, c) = (w * t).sin_cos();
                let (a, b) = (self.a[i][k], self.b[i][k]);
                q[i] += a * s + b * (c - 1.0);
                qd[i] += w * (a * c - b * s);
                qdd[i] += -w * w * (a * s + b * c);
            }
        }
        (q, qd, qdd)
    }

    /// Sets the first harmonic so that `q̇(0) = q̈(0) = 0`.
    fn constrain(&mut self) {
        for i in 0..6 {
            let (mut sa, mut sb) = (0.0, 0.0);
            for k in 1..self.a[i].len() {
                let h = (k + 1) as f64;
                sa += h * self.a[i][k];
                sb += h * h * self.b[i][k];
            }
            self.a[i][0] = -sa;
            self.b[i][0] = -sb;
        }
    }

    /// Scales each coordinate to its peak rate `cap[i]`, and down further
    /// if its range would leave `[lo, hi]`.
    fn scale(&mut self, cap: &[f64; 6], lo: &[f64; 6], hi: &[f64; 6]) {
        let period = 2.0 * std::f64::consts::PI / self.omega;
        let n = 400;
        let mut vmax = [0.0f64; 6];
        let mut qmin = [f64::INFINITY; 6];
        let mut qmax = [f64::NEG_INFINITY; 6];
        for s in 0..n {
            let (q, qd, _) = self.eval(period * s as f64 / n as f64);
            for i in 0..6 {
                vmax[i] = vmax[i].max(qd[i].abs());
                qmin[i] = qmin[i].min(q[i] - self.q0[i]);
                qmax[i] = qmax[i].max(q[i] - self.q0[i]);
            }
        }
        for i in 0..6 {
            if vmax[i] <= 0.0 {
                continue;
            }
            let mut f = cap[i] / vmax[i];
            if qmax[i] > 0.0 {
                f = f.min(0.95 * (hi[i] - self.q0[i]) / qmax[i]);
            }
            if qmin[i] < 0.0 {
                f = f.min(0.95 * (lo[i] - self.q0[i]) / qmin[i]);
            }
            for k in 0..self.a[i].len() {
                self.a[i][k] *= f;
                self.b[i][k] *= f;
            }
        }
    }
}

/// A small seeded generator (SplitMix64 + Box–Muller).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// Seeded.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1].
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }
    /// Standard normal.
    pub fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Condition number of the rod + friction regressor over `n` samples of
/// `f(t)` on `[0, span)`, rows with `|θ̇| < min_rate` left out.
pub fn cond_of(
    g: &Geometry,
    span: f64,
    n: usize,
    min_rate: f64,
    f: impl Fn(f64) -> ([f64; 6], [f64; 6], [f64; 6]),
) -> f64 {
    let np = Param::Rod.n();
    let mut data = Vec::with_capacity(3 * n * np);
    let mut r = vec![0.0; np];
    let mut rows = 0;
    for s in 0..n {
        let (q, qd, qdd) = f(span * s as f64 / n as f64);
        for j in 0..3 {
            if qd[3 + j].abs() < min_rate {
                continue;
            }
            row(Param::Rod, g, &q, &qd, &qdd, j, &mut r);
            data.extend_from_slice(&r);
            rows += 1;
        }
    }
    if rows < np {
        return f64::INFINITY;
    }
    condition(&DMatrix::from_row_slice(rows, np, &data), COND_LIMIT).0
}

/// Limits the design keeps to (from `[trajectory]` of the controller config).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// `position_min`.
    pub lo: [f64; 6],
    /// `position_max`.
    pub hi: [f64; 6],
    /// `max_rate`.
    pub max_rate: [f64; 6],
}

/// The optimised design and its condition number.
pub fn design(
    g: &Geometry,
    q0: [f64; 6],
    period: f64,
    harmonics: usize,
    seed: u64,
    lim: &Limits,
    iterations: usize,
) -> (Fourier, f64) {
    let cap: [f64; 6] = core::array::from_fn(|i| RATE_FRACTION[i] * lim.max_rate[i]);
    let mut rng = Rng::new(seed);
    let eval = |f: &Fourier| {
        cond_of(g, period, 200, super::FitOptions::default().min_rate, |t| {
            f.eval(t)
        })
    };
    let fresh = |rng: &mut Rng| {
        let mut f = Fourier {
            omega: 2.0 * std::f64::consts::PI / period,
            q0,
            a: core::array::from_fn(|_| {
                (0..harmonics)
                    .map(|k| rng.gauss() / (k + 1) as f64)
                    .collect()
            }),
            b: core::array::from_fn(|_| {
                (0..harmonics)
                    .map(|k| rng.gauss() / (k + 1) as f64)
                    .collect()
            }),
        };
        f.constrain();
        f.scale(&cap, &lim.lo, &lim.hi);
        f
    };
    let mut best = fresh(&mut rng);
    let mut best_c = eval(&best);
    // A few random starts, then a (1+1) search with an adaptive step.
    for _ in 0..8 {
        let f = fresh(&mut rng);
        let c = eval(&f);
        if c < best_c {
            best = f;
            best_c = c;
        }
    }
    let mut step = 0.3;
    for _ in 0..iterations {
        let mut f = best.clone();
        let i = (rng.next_u64() % 6) as usize;
        for k in 1..harmonics {
            let size = (f.a[i][k].abs() + f.b[i][k].abs()).max(1e-3);
            f.a[i][k] += step * size * rng.gauss();
            f.b[i][k] += step * size * rng.gauss();
        }
        f.constrain();
        f.scale(&cap, &lim.lo, &lim.hi);
        let c = eval(&f);
        if c < best_c {
            best = f;
            best_c = c;
            step = (step * 1.5).min(1.0);
        } else {
            step = (step * 0.97).max(0.01);
        }
    }
    (best, best_c)
}

/// The same condition number for the paper's sinusoids (Section IV) over `span` seconds.
pub fn paper_cond(g: &Geometry, span: f64) -> f64 {
    let tr = Trajectory::paper();
    let n = ((span * 20.0) as usize).max(200);
    cond_of(g, span, n, super::FitOptions::default().min_rate, |t| {
        let d = tr.eval(t);
        (d.q, d.qd, d.qdd)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use omm_shared::RobotParams;

    #[test]
    fn starts_and_ends_each_period_at_rest_within_the_rate_caps() {
        let g = Geometry::of(&RobotParams::nominal());
        let lim = Limits {
            lo: [-100.0; 6],
            hi: [100.0; 6],
            max_rate: [2.0, 2.0, 2.0, 3.0, 3.0, 3.0],
        };
        let q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
        let (f, c) = design(&g, q0, 10.0, 4, 1, &lim, 50);
        assert!(c.is_finite() && c > 1.0);
        for t in [0.0, 10.0, 20.0] {
            let (q, qd, qdd) = f.eval(t);
            for i in 0..6 {
                assert!((q[i] - q0[i]).abs() < 1e-9);
                assert!(qd[i].abs() < 1e-9 && qdd[i].abs() < 1e-9, "{t} {i}");
            }
        }
        for s in 0..1000 {
            let (_, qd, _) = f.eval(s as f64 * 0.01);
            for i in 0..6 {
                assert!(qd[i].abs() <= RATE_FRACTION[i] * lim.max_rate[i] * 1.01);
            }
        }
        // The paper's sinusoids: one frequency for every joint, far worse.
        assert!(paper_cond(&g, 60.0) > 10.0 * c);
    }
}
