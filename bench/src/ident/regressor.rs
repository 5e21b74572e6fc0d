//! The arm's dynamics in regressor form `Y(q, q̇, q̈) θ = τ2`, derived here
//! independently of `omm_shared::dynamics` (Newton–Euler moments about each
//! joint), and its reduction to the identifiable base parameters.
//!
//! # Standard parameters
//!
//! Link `b` (1..3) of the planar arm carries, in its own frame (x along the
//! link, joint `b` at the origin): its mass `m_b`, its first moment
//! `h_b = m_b c_b = [hx_b, hy_b]` and its inertia `ZZ_b` about joint `b`'s
//! (vertical) axis. All axes are vertical, so there is no gravity. The
//! torque arm joint `j` needs is the moment about joint `j`'s point `p_j` of
//! the inertial forces of the links it moves (`b ≥ j`):
//!
//! `τ_j = Σ_{b ≥ j} (r_b − p_j) × m_b a_b + Ic_b φ̈_b`,
//!
//! with `r_b = p_b + R(φ_b) c_b` the centre of mass, `a_b` its acceleration
//! and `φ_b` the absolute angle. Expanding `a_b = a(p_b) + R(φ_b)(φ̈_b k×c_b −
//! φ̇_b² c_b)` gives, term by term linear in the standard parameters,
//!
//! `τ_j = Σ_{b ≥ j} m_b (p_b − p_j) × a(p_b)
//!        + (p_b − p_j) × R(φ_b)(φ̈_b k×h_b − φ̇_b² h_b) + (R(φ_b) h_b) × a(p_b)
//!        + ZZ_b φ̈_b`,
//!
//! where `ZZ_b = Ic_b + m_b |c_b|²`. The joint points follow the platform:
//! `p_1 = [x, y] + R(θb) a` (the mount), `p_(b+1) = p_b + l_b u(φ_b)`.
//!
//! # Base parameters
//!
//! Twelve standard parameters, nine base parameters. The mass of link 3
//! acts only as a point mass at the tip of link 2 (`p_3`, at `(l2, 0)` in
//! link 2's frame), so its column is `l2² Y[ZZ2] + l2 Y[hx2] + Y[m2]`; the
//! mass of links 2 and 3 likewise sits at the tip of link 1
//! (`Y[m2] = l1² Y[ZZ1] + l1 Y[hx1] + Y[m1]`); the total arm mass sits
//! on joint 1's axis, where it exerts no moment on any arm joint (its column
//! is zero: it loads only the platform). Hence
//!
//! | base parameter | = |
//! |---|---|
//! | `ZZ1R` | `ZZ1 + (m2 + m3) l1²` |
//! | `MX1R` | `hx1 + (m2 + m3) l1` |
//! | `MY1` | `hy1` |
//! | `ZZ2R` | `ZZ2 + m3 l2²` |
//! | `MX2R` | `hx2 + m3 l2` |
//! | `MY2` | `hy2` |
//! | `ZZ3`, `MX3`, `MY3` | `ZZ3`, `hx3`, `hy3` |
//!
//! `MX1R` and `MY1` enter only through the acceleration of joint 1's point
//! (the platform's translation, or its rotation with an offset mount): on a
//! fixed base they drop out too, leaving the classic seven of a planar 3R
//! arm without gravity.
//!
//! # The model's parameters
//!
//! `omm_shared::dynamics` models each link as a uniform rod: centre of mass
//! at `l_b/2` on the link (`hx_b = m_b l_b/2`, `hy_b = 0`), inertia
//! `ZZ_b = I_b` (TABLE I's inertia about the proximal joint). Its six
//! parameters `[m1, m2, m3, I1, I2, I3]` map linearly onto the base
//! parameters ([`rod_to_base`]), and the map has full rank (triangular:
//! `MX3 → m3`, `MX2R → m2`, `MX1R → m1`, `ZZ_bR → I_b`), so all six are
//! identifiable when `MX1R` is excited, i.e. when the platform accelerates.
//! The platform's own mass and inertia, and the arm's total mass, appear in
//! no arm row.

use nalgebra::{SMatrix, Vector2};
use omm_shared::RobotParams;

/// Standard parameters per link `[ZZ_b, hx_b, hy_b, m_b]`, links 1..3.
pub const N_STD: usize = 12;
/// Base parameters of the arm rows.
pub const N_BASE: usize = 9;
/// The rod model's parameters `[m1, m2, m3, I1, I2, I3]`.
pub const N_ROD: usize = 6;
/// Friction parameters per joint `[Fc, Fs, Fv]`.
pub const N_FRIC: usize = 3;

/// Names of the base parameters.
pub const BASE_NAMES: [&str; N_BASE] = [
    "ZZ1R", "MX1R", "MY1", "ZZ2R", "MX2R", "MY2", "ZZ3", "MX3", "MY3",
];

/// Names of the rod model's parameters (the fields of the params TOML).
pub const ROD_NAMES: [&str; N_ROD] = [
    "link1.mass",
    "link2.mass",
    "link3.mass",
    "link1.inertia",
    "link2.inertia",
    "link3.inertia",
];

/// The kinematic data the regressor needs (known, not identified).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Link lengths [m].
    pub l: [f64; 3],
    /// Mount of joint 1 in the platform frame [m].
    pub mount: [f64; 2],
}

impl Geometry {
    /// The geometry of a parameter set.
    pub fn of(p: &RobotParams) -> Self {
        Self {
            l: [p.link1.length, p.link2.length, p.link3.length],
            mount: p.mount,
        }
    }
}

#[inline]
fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn u(phi: f64) -> Vector2<f64> {
    Vector2::new(phi.cos(), phi.sin())
}

#[inline]
fn up(phi: f64) -> Vector2<f64> {
    Vector2::new(-phi.sin(), phi.cos())
}

/// The standard-parameter regressor (3 × 12): row `j` is arm joint `j`,
/// column `4 b + k` is parameter `k` of `[ZZ, hx, hy, m]` of link `b`.
pub fn regressor_std(
    g: &Geometry,
    q: &[f64; 6],
    qd: &[f64; 6],
    qdd: &[f64; 6],
) -> SMatrix<f64, 3, N_STD> {
    let mut phi = [0.0; 3];
    let mut phid = [0.0; 3];
    let mut phidd = [0.0; 3];
    let (mut a, mut ad, mut add) = (q[2], qd[2], qdd[2]);
    for b in 0..3 {
        a += q[3 + b];
        ad += qd[3 + b];
        add += qdd[3 + b];
        phi[b] = a;
        phid[b] = ad;
        phidd[b] = add;
    }
    // Joint points and their accelerations.
    let mnt = Vector2::new(g.mount[0], g.mount[1]);
    let (sb, cb) = q[2].sin_cos();
    let rot = |v: &Vector2<f64>| Vector2::new(cb * v[0] - sb * v[1], sb * v[0] + cb * v[1]);
    let ra = rot(&mnt);
    let k_a = Vector2::new(-ra[1], ra[0]);
    let mut p = [Vector2::zeros(); 3];
    let mut acc = [Vector2::zeros(); 3];
    p[0] = Vector2::new(q[0], q[1]) + ra;
    acc[0] = Vector2::new(qdd[0], qdd[1]) + qdd[2] * k_a - qd[2] * qd[2] * ra;
    for b in 0..2 {
        p[b + 1] = p[b] + g.l[b] * u(phi[b]);
        acc[b + 1] = acc[b] + g.l[b] * (phidd[b] * up(phi[b]) - phid[b] * phid[b] * u(phi[b]));
    }
    let mut y = SMatrix::<f64, 3, N_STD>::zeros();
    for j in 0..3 {
        for b in j..3 {
            let d = p[b] - p[j];
            let (ub, ubp) = (u(phi[b]), up(phi[b]));
            // R(φ)(φ̈ k×h − φ̇² h) for h = e_x and h = e_y.
            let vx = -phid[b] * phid[b] * ub + phidd[b] * ubp;
            let vy = -phidd[b] * ub - phid[b] * phid[b] * ubp;
            y[(j, 4 * b)] = phidd[b];
            y[(j, 4 * b + 1)] = cross(&d, &vx) + cross(&ub, &acc[b]);
            y[(j, 4 * b + 2)] = cross(&d, &vy) + cross(&ubp, &acc[b]);
            y[(j, 4 * b + 3)] = cross(&d, &acc[b]);
        }
    }
    y
}

/// The base-parameter regressor (3 × 9), columns [`BASE_NAMES`]: the `ZZ`,
/// `hx`, `hy` columns of [`regressor_std`] (the mass columns are their
/// combinations, see the module documentation).
pub fn regressor_base(
    g: &Geometry,
    q: &[f64; 6],
    qd: &[f64; 6],
    qdd: &[f64; 6],
) -> SMatrix<f64, 3, N_BASE> {
    let s = regressor_std(g, q, qd, qdd);
    let mut y = SMatrix::<f64, 3, N_BASE>::zeros();
    for b in 0..3 {
        for k in 0..3 {
            y.set_column(3 * b + k, &s.column(4 * b + k));
        }
    }
    y
}

/// Base parameters of standard ones (`[ZZ, hx, hy, m]` per link).
pub fn std_to_base(g: &Geometry, s: &[f64; N_STD]) -> [f64; N_BASE] {
    let m = [s[3], s[7], s[11]];
    let l = g.l;
    [
        s[0] + (m[1] + m[2]) * l[0] * l[0],
        s[1] + (m[1] + m[2]) * l[0],
        s[2],
        s[4] + m[2] * l[1] * l[1],
        s[5] + m[2] * l[1],
        s[6],
        s[8],
        s[9],
        s[10],
    ]
}

/// `θ_base = P θ_rod` for the uniform-rod model, `θ_rod = [m1, m2, m3, I1, I2, I3]`.
pub fn rod_to_base(g: &Geometry) -> SMatrix<f64, N_BASE, N_ROD> {
    let l = g.l;
    let mut p = SMatrix::<f64, N_BASE, N_ROD>::zeros();
    // ZZ1R = I1 + (m2 + m3) l1²
    p[(0, 3)] = 1.0;
    p[(0, 1)] = l[0] * l[0];
    p[(0, 2)] = l[0] * l[0];
    // MX1R = m1 l1/2 + (m2 + m3) l1
    p[(1, 0)] = 0.5 * l[0];
    p[(1, 1)] = l[0];
    p[(1, 2)] = l[0];
    // ZZ2R = I2 + m3 l2²
    p[(3, 4)] = 1.0;
    p[(3, 2)] = l[1] * l[1];
    // MX2R = m2 l2/2 + m3 l2
    p[(4, 1)] = 0.5 * l[1];
    p[(4, 2)] = l[1];
    // ZZ3 = I3, MX3 = m3 l3/2
    p[(6, 5)] = 1.0;
    p[(7, 2)] = 0.5 * l[2];
    p
}

/// `θ_rod` of a parameter set.
pub fn rod_params(p: &RobotParams) -> [f64; N_ROD] {
    [
        p.link1.mass,
        p.link2.mass,
        p.link3.mass,
        p.link1.inertia,
        p.link2.inertia,
        p.link3.inertia,
    ]
}

/// The rod model's regressor (3 × 6): `Y_base P`.
pub fn regressor_rod(
    g: &Geometry,
    q: &[f64; 6],
    qd: &[f64; 6],
    qdd: &[f64; 6],
) -> SMatrix<f64, 3, N_ROD> {
    regressor_base(g, q, qd, qdd) * rod_to_base(g)
}

/// The friction regressor of one joint in the plant's form
/// `Δ2 = Fc sgn(θ̇) + Fs sgn(θ̇) e^(−|θ̇|) + Fv θ̇` (`[plant.friction]`:
/// `Fc = scale·gain·offset`, `Fs = scale·gain`, `Fv = viscous`).
#[inline]
pub fn friction_row(w: f64) -> [f64; N_FRIC] {
    let s = if w > 0.0 {
        1.0
    } else if w < 0.0 {
        -1.0
    } else {
        0.0
    };
    [s, s * (-w.abs()).exp(), w]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use omm_shared::{Model, ModelData};

    /// A small deterministic generator for the random states.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
        fn vec6(&mut self, s: f64) -> [f64; 6] {
            core::array::from_fn(|_| s * self.next())
        }
    }

    fn params_with_mount(mount: [f64; 2]) -> RobotParams {
        let mut p = RobotParams::actual();
        p.mount = mount;
        p
    }

    /// The independent check: `Y θ` (Newton–Euler moments here) equals the
    /// arm rows of `M q̈ + C q̇` of `omm_shared::dynamics` (Christoffel
    /// symbols of the Lagrangian), on random states, for the base, the
    /// standard and the rod parameterisation.
    #[test]
    fn y_theta_is_the_arm_rows_of_m_qdd_plus_c_qd() {
        let mut r = Lcg(7);
        for mount in [[0.0, 0.0], [0.12, -0.05]] {
            let p = params_with_mount(mount);
            let g = Geometry::of(&p);
            let model = Model::new(&p);
            let mut d = ModelData::new();
            let rod = rod_params(&p);
            let base = rod_to_base(&g) * nalgebra::SVector::<f64, N_ROD>::from(rod);
            let lk = p.links();
            let std: [f64; N_STD] = core::array::from_fn(|i| {
                let (b, k) = (i / 4, i % 4);
                [
                    lk[b].inertia,
                    lk[b].mass * lk[b].length / 2.0,
                    0.0,
                    lk[b].mass,
                ][k]
            });
            let base2 = std_to_base(&g, &std);
            for i in 0..N_BASE {
                assert!((base[i] - base2[i]).abs() < 1e-12);
            }
            for _ in 0..200 {
                let q = r.vec6(3.0);
                let qd = r.vec6(2.0);
                let qdd = r.vec6(5.0);
                model.compute(&Vector6::from(q), &Vector6::from(qd), &mut d);
                let tau = d.m * Vector6::from(qdd) + d.c * Vector6::from(qd);
                let yb = regressor_base(&g, &q, &qd, &qdd) * base;
                let yr =
                    regressor_rod(&g, &q, &qd, &qdd) * nalgebra::SVector::<f64, N_ROD>::from(rod);
                let ys =
                    regressor_std(&g, &q, &qd, &qdd) * nalgebra::SVector::<f64, N_STD>::from(std);
                for j in 0..3 {
                    let t = tau[3 + j];
                    let tol = 1e-10 * (1.0 + t.abs());
                    assert!((yb[j] - t).abs() < tol, "base row {j}: {} vs {t}", yb[j]);
                    assert!((yr[j] - t).abs() < tol, "rod row {j}: {} vs {t}", yr[j]);
                    assert!((ys[j] - t).abs() < tol, "std row {j}: {} vs {t}", ys[j]);
                }
            }
        }
    }

    /// The regrouping of the base parameters: the mass columns are the
    /// stated combinations (m3 = l2² ZZ2 + l2 hx2 + m2, m2 = l1² ZZ1 + l1
    /// hx1 + m1, m1 = 0).
    #[test]
    fn mass_columns_are_the_regrouped_combinations() {
        let mut r = Lcg(11);
        let g = Geometry::of(&params_with_mount([0.1, 0.07]));
        for _ in 0..100 {
            let (q, qd, qdd) = (r.vec6(3.0), r.vec6(2.0), r.vec6(5.0));
            let y = regressor_std(&g, &q, &qd, &qdd);
            for j in 0..3 {
                // A point mass at the tip of link 2 is also a mass of link 2.
                let m3 = g.l[1] * g.l[1] * y[(j, 4)] + g.l[1] * y[(j, 5)] + y[(j, 7)];
                let m2 = g.l[0] * g.l[0] * y[(j, 0)] + g.l[0] * y[(j, 1)];
                assert!((y[(j, 11)] - m3).abs() < 1e-10 * (1.0 + m3.abs()));
                assert!((y[(j, 7)] - m2).abs() < 1e-10 * (1.0 + m2.abs()));
                assert!(y[(j, 3)].abs() < 1e-12);
            }
        }
    }

    /// On a fixed base (no platform motion, mount at C) MX1R and MY1 drop out.
    #[test]
    fn fixed_base_loses_the_first_moments_of_link_1() {
        let mut r = Lcg(3);
        let g = Geometry::of(&RobotParams::actual());
        for _ in 0..50 {
            let mut q = r.vec6(3.0);
            let mut qd = r.vec6(2.0);
            let mut qdd = r.vec6(5.0);
            for i in 0..3 {
                q[i] = 0.0;
                qd[i] = 0.0;
                qdd[i] = 0.0;
            }
            let y = regressor_base(&g, &q, &qd, &qdd);
            for j in 0..3 {
                assert!(y[(j, 1)].abs() < 1e-12 && y[(j, 2)].abs() < 1e-12);
            }
        }
    }
}
