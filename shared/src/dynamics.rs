//! The unified 6-DOF dynamic model of Section II.B, eq. (5):
//! `M(q) q̈ + C(q, q̇) q̇ + G(q) = τ`, with `q = [x, y, θb, θ1, θ2, θ3]`.
//!
//! # Derivation
//!
//! Bodies: the platform (uniform disk, mass `m0`, inertia `I0` about C, centre
//! of mass at C) and three links (uniform rods, centre of mass at `l/2`,
//! inertia `I_com = I_joint − m l²/4`). The arm's first joint sits at the
//! mount offset `a` (platform frame) from C. With `u(ψ) = [cos ψ, sin ψ]`,
//! `u⊥(ψ) = [−sin ψ, cos ψ]` and the absolute angles
//! `ψ0 = θb + atan2(a_y, a_x)` (mount), `φ1 = θb + θ1`, `φ2 = φ1 + θ2`,
//! `φ3 = φ2 + θ3`, every link's centre of mass is
//!
//! `p_b = [x, y] + Σ_t L_bt u(ψ_t)`, `t = 0..3` over `(ψ0, φ1, φ2, φ3)`,
//!
//! with `L_b = (|a|, l1/2, 0, 0)`, `(|a|, l1, l2/2, 0)`, `(|a|, l1, l2, l3/2)`.
//! Angle `ψ_t` depends on the angular coordinate `k` (`θb, θ1, θ2, θ3` =
//! `0..3`) with coefficient 1 when `k ≤ t`, else 0. Hence the linear velocity
//! Jacobian (2×6) has columns `e_x`, `e_y` and, for angular coordinate `k`,
//! `Σ_{t ≥ k} L_bt u⊥(ψ_t)`; its derivative with respect to angular
//! coordinate `i` is `−Σ_{t ≥ max(i,k)} L_bt u(ψ_t)`. The angular velocity of
//! link `b` is `θ̇b + θ̇1 + … + θ̇b`, a constant Jacobian `Jω`.
//!
//! `M(q) = Σ_b m_b Jvbᵀ Jvb + I_b Jωbᵀ Jωb` (platform included),
//! `∂M/∂q_i = Σ_b m_b (∂Jvbᵀ/∂q_i Jvb + Jvbᵀ ∂Jvb/∂q_i)` (zero for x, y),
//! and `C` from the Christoffel symbols of the first kind,
//! `C_kj = Σ_i ½ (∂M_kj/∂q_i + ∂M_ki/∂q_j − ∂M_ij/∂q_k) q̇_i`,
//! which makes `Ṁ − 2C` skew-symmetric (Property 4). All joint axes are
//! vertical, so `G(q) = 0`; it stays in the API.
//!
//! The tests check Properties 2–4 (with `Ṁ` by finite differences), an
//! independent Newton–Euler form of the bias (`Σ m Jvᵀ J̇v q̇`), and energy and
//! momentum conservation of zero-torque motion.
//!
//! Allocation: none. [`Model`] holds the parameters; [`ModelData`] is the
//! preallocated work space reused by every evaluation (the 1 kHz loop keeps
//! one).

use crate::params::RobotParams;
use nalgebra::{Matrix6, SMatrix, Vector2, Vector6};

/// 2×6 linear-velocity Jacobian of a body's centre of mass.
type Jv = SMatrix<f64, 2, 6>;

/// Number of generalised coordinates.
pub const NQ: usize = 6;

/// Model parameters of the unified model, derived once from [`RobotParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    params: RobotParams,
    m0: f64,
    i0: f64,
    /// Link masses.
    m: [f64; 3],
    /// Link inertias about their centres of mass.
    ic: [f64; 3],
    /// `L_bt`: lever of angle term `t` in the centre of mass of link `b`.
    lever: [[f64; 4]; 3],
    /// Mount angle offset `atan2(a_y, a_x)` in the platform frame.
    mount_angle: f64,
    /// The configuration-independent part of `M`: platform mass and inertia
    /// plus `Σ_b I_b Jωbᵀ Jωb` (every `Jω` is constant).
    m_const: Matrix6<f64>,
}

/// Work space and results of one model evaluation. Build once with
/// [`ModelData::new`], reuse in the loop.
#[derive(Debug, Clone)]
pub struct ModelData {
    /// Inertia matrix `M(q)`.
    pub m: Matrix6<f64>,
    /// Coriolis and centripetal matrix `C(q, q̇)`.
    pub c: Matrix6<f64>,
    /// Gravity vector `G(q)` (zero: planar robot).
    pub g: Vector6<f64>,
    /// Bias `C(q, q̇) q̇ + G(q)`.
    pub bias: Vector6<f64>,
    /// `∂M/∂θb, ∂M/∂θ1, ∂M/∂θ2, ∂M/∂θ3` (those by x and y vanish).
    pub dm: [Matrix6<f64>; 4],
    /// Linear-velocity Jacobians of the three link centres of mass.
    jv: [Jv; 3],
    /// `u(ψ_t)` and `u⊥(ψ_t)` for the four angle terms.
    u: [Vector2<f64>; 4],
    up: [Vector2<f64>; 4],
}

impl Default for ModelData {
    fn default() -> Self {
        Self::new()
    }
}

impl ModelData {
    /// Zeroed work space.
    pub fn new() -> Self {
        Self {
            m: Matrix6::zeros(),
            c: Matrix6::zeros(),
            g: Vector6::zeros(),
            bias: Vector6::zeros(),
            dm: [Matrix6::zeros(); 4],
            jv: [Jv::zeros(); 3],
            u: [Vector2::zeros(); 4],
            up: [Vector2::zeros(); 4],
        }
    }
}

impl Model {
    /// The model of a robot with the given (already validated) parameters.
    pub fn new(params: &RobotParams) -> Self {
        let l = [
            params.link1.length,
            params.link2.length,
            params.link3.length,
        ];
        let a = (params.mount[0].powi(2) + params.mount[1].powi(2)).sqrt();
        let links = params.links();
        Self {
            params: *params,
            m0: params.platform.mass,
            i0: params.platform.inertia,
            m: [links[0].mass, links[1].mass, links[2].mass],
            ic: [
                links[0].inertia_com(),
                links[1].inertia_com(),
                links[2].inertia_com(),
            ],
            lever: [
                [a, 0.5 * l[0], 0.0, 0.0],
                [a, l[0], 0.5 * l[1], 0.0],
                [a, l[0], l[1], 0.5 * l[2]],
            ],
            mount_angle: params.mount[1].atan2(params.mount[0]),
            m_const: Matrix6::zeros(),
        }
        .with_constant_inertia()
    }

    fn with_constant_inertia(mut self) -> Self {
        let mut m = Matrix6::zeros();
        m[(0, 0)] = self.m0;
        m[(1, 1)] = self.m0;
        m[(2, 2)] = self.i0;
        for b in 0..3 {
            for r in 2..6 {
                for c in 2..6 {
                    m[(r, c)] += self.ic[b] * Self::j_omega(b, r) * Self::j_omega(b, c);
                }
            }
        }
        self.m_const = m;
        self
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &RobotParams {
        &self.params
    }

    /// Total mass [kg].
    pub fn total_mass(&self) -> f64 {
        self.m0 + self.m.iter().sum::<f64>()
    }

    /// Fills `u(ψ_t)`, `u⊥(ψ_t)` and the link Jacobians.
    fn kinematics(&self, q: &Vector6<f64>, d: &mut ModelData) {
        let psi = self.angle_terms(q);
        self.kinematics_sin_cos(
            &[
                psi[0].sin_cos(),
                psi[1].sin_cos(),
                psi[2].sin_cos(),
                psi[3].sin_cos(),
            ],
            d,
        );
    }

    /// The angle terms `ψ = [θb + atan2(a_y, a_x), θb + θ1, θb + θ1 + θ2,
    /// θb + θ1 + θ2 + θ3]` whose sines and cosines the model needs.
    #[inline]
    pub fn angle_terms(&self, q: &Vector6<f64>) -> [f64; 4] {
        [
            q[2] + self.mount_angle,
            q[2] + q[3],
            q[2] + q[3] + q[4],
            q[2] + q[3] + q[4] + q[5],
        ]
    }

    /// [`Model::kinematics`] from `(sin ψ_t, cos ψ_t)` of [`Model::angle_terms`].
    fn kinematics_sin_cos(&self, sc: &[(f64, f64); 4], d: &mut ModelData) {
        for t in 0..4 {
            let (s, c) = sc[t];
            d.u[t] = Vector2::new(c, s);
            d.up[t] = Vector2::new(-s, c);
        }
        for b in 0..3 {
            let jv = &mut d.jv[b];
            *jv = Jv::zeros();
            jv[(0, 0)] = 1.0;
            jv[(1, 1)] = 1.0;
            for k in 0..4 {
                let mut col = Vector2::zeros();
                for t in k..4 {
                    col += self.lever[b][t] * d.up[t];
                }
                jv[(0, 2 + k)] = col[0];
                jv[(1, 2 + k)] = col[1];
            }
        }
    }

    /// `Jω` of link `b` (0-based): ones on θb and θ1..θ(b+1).
    #[inline]
    fn j_omega(b: usize, k: usize) -> f64 {
        // k is a generalised-coordinate index 0..6.
        if k == 2 || (k >= 3 && k - 3 <= b) {
            1.0
        } else {
            0.0
        }
    }

    /// Inertia matrix `M(q)` into `d.m` (and the link Jacobians into `d`).
    ///
    /// Real-time safe: no allocation.
    pub fn mass_matrix_mut(&self, q: &Vector6<f64>, d: &mut ModelData) {
        self.kinematics(q, d);
        let mut m = self.m_const;
        for b in 0..3 {
            let jv = &d.jv[b];
            m += self.m[b] * jv.transpose() * jv;
        }
        d.m = m;
    }

    /// `M(q)`, `∂M/∂q`, `C(q, q̇)`, `G(q)` and the bias `C q̇ + G` into `d`.
    ///
    /// Real-time safe: no allocation.
    pub fn compute(&self, q: &Vector6<f64>, qd: &Vector6<f64>, d: &mut ModelData) {
        self.mass_matrix_mut(q, d);
        // ∂Jv_b/∂q_(2+i), column 2+k: −Σ_{t ≥ max(i,k)} L_bt u(ψ_t).
        for i in 0..4 {
            let mut dmi = Matrix6::zeros();
            for b in 0..3 {
                let mut djv = Jv::zeros();
                for k in 0..4 {
                    let mut col = Vector2::zeros();
                    for t in i.max(k)..4 {
                        col -= self.lever[b][t] * d.u[t];
                    }
                    djv[(0, 2 + k)] = col[0];
                    djv[(1, 2 + k)] = col[1];
                }
                let prod = djv.transpose() * d.jv[b];
                dmi += self.m[b] * (prod + prod.transpose());
            }
            d.dm[i] = dmi;
        }
        // Christoffel symbols: C_kj = Σ_i ½ (∂_i M_kj + ∂_j M_ki − ∂_k M_ij) q̇_i.
        // Only the angular coordinates (2..6) have a non-zero ∂M. With
        // v_i = ∂M/∂q_i q̇ the three sums are Ṁ = Σ_i ∂M/∂q_i q̇_i, the matrix
        // whose column j is v_j, and the one whose row k is v_kᵀ:
        // C = ½ (Ṁ + [· v_j ·] − [· v_kᵀ ·]).
        let mut c = Matrix6::zeros();
        for i in 0..4 {
            c += d.dm[i] * qd[2 + i];
        }
        for i in 0..4 {
            let v = d.dm[i] * qd;
            for r in 0..NQ {
                c[(r, 2 + i)] += v[r];
                c[(2 + i, r)] -= v[r];
            }
        }
        let c = 0.5 * c;
        d.c = c;
        d.g = self.gravity(q);
        d.bias = d.c * qd + d.g;
    }

    /// `J̇vb q̇ = −Σ_t L_bt ψ̇_t² u(ψ_t)` for each link: the centre-of-mass
    /// acceleration due to the rates alone (needs [`Model::kinematics`] first).
    fn velocity_accelerations(&self, qd: &Vector6<f64>, d: &ModelData) -> [Vector2<f64>; 3] {
        let psid = [
            qd[2],
            qd[2] + qd[3],
            qd[2] + qd[3] + qd[4],
            qd[2] + qd[3] + qd[4] + qd[5],
        ];
        core::array::from_fn(|b| {
            let mut acc = Vector2::zeros();
            for t in 0..4 {
                acc -= self.lever[b][t] * psid[t] * psid[t] * d.u[t];
            }
            acc
        })
    }

    /// `M(q)` into `d.m` and the bias `C(q, q̇) q̇ + G(q)` into `d.bias`, the
    /// latter in the Newton–Euler form `Σ_b m_b Jvbᵀ (J̇vb q̇)` (equal to the
    /// Christoffel form because every `Jω` is constant; the test
    /// `christoffel_bias_matches_newton_euler` checks it). About an order of
    /// magnitude cheaper than [`Model::compute`]; `d.c` and `d.dm` are not
    /// touched. Used by the control law (`omm_controller::law`), which needs
    /// the full `M` (its `M21` and `M22` blocks) and the arm rows of the bias.
    ///
    /// Real-time safe: no allocation.
    pub fn mass_and_bias_mut(&self, q: &Vector6<f64>, qd: &Vector6<f64>, d: &mut ModelData) {
        self.mass_matrix_mut(q, d);
        let acc = self.velocity_accelerations(qd, d);
        let mut out = Vector6::zeros();
        for b in 0..3 {
            out += self.m[b] * d.jv[b].transpose() * acc[b];
        }
        d.g = self.gravity(q);
        d.bias = out + d.g;
    }

    /// The arm rows (3..6) of `M(q)` and of the bias `C q̇ + G` — all that the
    /// simulator's arm equation needs — with the bias in the Newton–Euler
    /// form `Σ_b m_b Jvbᵀ (J̇vb q̇)` (equal to the Christoffel form because
    /// every `Jω` is constant; [`Model::velocity_product_newton_euler`] and
    /// its test check that), an order of magnitude cheaper than
    /// [`Model::compute`]. Returns
    /// `([M21 M22], [C q̇ + G]arm)`.
    ///
    /// Real-time safe: no allocation.
    pub fn arm_rows_mut(
        &self,
        q: &Vector6<f64>,
        qd: &Vector6<f64>,
        d: &mut ModelData,
    ) -> (SMatrix<f64, 3, 6>, nalgebra::Vector3<f64>) {
        self.kinematics(q, d);
        self.arm_rows_of_kinematics(qd, d)
    }

    /// [`Model::arm_rows_mut`] from `(sin ψ_t, cos ψ_t)` of the angle terms
    /// [`Model::angle_terms`] (for a caller that has them already; the same
    /// result as `arm_rows_mut` given the same values).
    ///
    /// Real-time safe: no allocation.
    pub fn arm_rows_sin_cos_mut(
        &self,
        sc: &[(f64, f64); 4],
        qd: &Vector6<f64>,
        d: &mut ModelData,
    ) -> (SMatrix<f64, 3, 6>, nalgebra::Vector3<f64>) {
        self.kinematics_sin_cos(sc, d);
        self.arm_rows_of_kinematics(qd, d)
    }

    fn arm_rows_of_kinematics(
        &self,
        qd: &Vector6<f64>,
        d: &mut ModelData,
    ) -> (SMatrix<f64, 3, 6>, nalgebra::Vector3<f64>) {
        let acc = self.velocity_accelerations(qd, d);
        let mut rows = self.m_const.fixed_view::<3, 6>(3, 0).into_owned();
        let mut bias = nalgebra::Vector3::zeros();
        for b in 0..3 {
            let jv = &d.jv[b];
            let jv_arm = jv.fixed_view::<2, 3>(0, 3);
            rows += self.m[b] * jv_arm.transpose() * jv;
            bias += self.m[b] * jv_arm.transpose() * acc[b];
        }
        (rows, bias)
    }

    /// Gravity vector `G(q)`: zero, all joint axes are vertical.
    #[inline]
    pub fn gravity(&self, _q: &Vector6<f64>) -> Vector6<f64> {
        Vector6::zeros()
    }

    /// `M(q)` (convenience; allocates nothing, but builds a work space on the stack).
    pub fn mass_matrix(&self, q: &Vector6<f64>) -> Matrix6<f64> {
        let mut d = ModelData::new();
        self.mass_matrix_mut(q, &mut d);
        d.m
    }

    /// `C(q, q̇)` (convenience).
    pub fn coriolis(&self, q: &Vector6<f64>, qd: &Vector6<f64>) -> Matrix6<f64> {
        let mut d = ModelData::new();
        self.compute(q, qd, &mut d);
        d.c
    }

    /// Kinetic energy `½ q̇ᵀ M q̇` [J].
    pub fn kinetic_energy(&self, q: &Vector6<f64>, qd: &Vector6<f64>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }

    /// Linear momentum of the whole system `Σ m_b v_b` [kg·m/s].
    pub fn linear_momentum(&self, q: &Vector6<f64>, qd: &Vector6<f64>) -> Vector2<f64> {
        let mut d = ModelData::new();
        self.kinematics(q, &mut d);
        let mut p = self.m0 * Vector2::new(qd[0], qd[1]);
        for b in 0..3 {
            p += self.m[b] * (d.jv[b] * qd);
        }
        p
    }

    /// Angular momentum about the world origin [kg·m²/s].
    pub fn angular_momentum(&self, q: &Vector6<f64>, qd: &Vector6<f64>) -> f64 {
        let mut d = ModelData::new();
        self.kinematics(q, &mut d);
        let cross = |r: Vector2<f64>, v: Vector2<f64>| r[0] * v[1] - r[1] * v[0];
        let c = Vector2::new(q[0], q[1]);
        let mut h = self.m0 * cross(c, Vector2::new(qd[0], qd[1])) + self.i0 * qd[2];
        for b in 0..3 {
            let mut p = c;
            for t in 0..4 {
                p += self.lever[b][t] * d.u[t];
            }
            let v = d.jv[b] * qd;
            let w: f64 = (0..NQ).map(|k| Self::j_omega(b, k) * qd[k]).sum();
            h += self.m[b] * cross(p, v) + self.ic[b] * w;
        }
        h
    }

    /// Independent (Newton–Euler) form of the velocity-product vector,
    /// `Σ_b m_b Jvbᵀ (J̇vb q̇)` with `J̇vb q̇ = −Σ_t L_bt ψ̇_t² u(ψ_t)`; equal to
    /// `C(q, q̇) q̇` because every `Jω` is constant. Used to cross-check the
    /// Christoffel form.
    pub fn velocity_product_newton_euler(
        &self,
        q: &Vector6<f64>,
        qd: &Vector6<f64>,
    ) -> Vector6<f64> {
        let mut d = ModelData::new();
        self.kinematics(q, &mut d);
        let acc = self.velocity_accelerations(qd, &d);
        let mut out = Vector6::zeros();
        for b in 0..3 {
            out += self.m[b] * d.jv[b].transpose() * acc[b];
        }
        out
    }

    /// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − G)` (Cholesky; `None` if M is
    /// not positive definite, which Property 2 excludes).
    pub fn forward_dynamics(
        &self,
        q: &Vector6<f64>,
        qd: &Vector6<f64>,
        tau: &Vector6<f64>,
        d: &mut ModelData,
    ) -> Option<Vector6<f64>> {
        self.compute(q, qd, d);
        let chol = d.m.cholesky()?;
        Some(chol.solve(&(tau - d.bias)))
    }
}

/// The arm block `M22` (rows and columns 3..6) of a 6×6 matrix.
#[inline]
pub fn arm_block(m: &Matrix6<f64>) -> nalgebra::Matrix3<f64> {
    m.fixed_view::<3, 3>(3, 3).into_owned()
}

/// The coupling block `M21` (rows 3..6, columns 0..3) of a 6×6 matrix.
#[inline]
pub fn coupling_block(m: &Matrix6<f64>) -> nalgebra::Matrix3<f64> {
    m.fixed_view::<3, 3>(3, 0).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn models() -> [Model; 3] {
        let mut mounted = RobotParams::actual();
        mounted.mount = [0.1, -0.05];
        [
            Model::new(&RobotParams::nominal()),
            Model::new(&RobotParams::actual()),
            Model::new(&mounted),
        ]
    }

    fn vec6(a: [f64; 6]) -> Vector6<f64> {
        Vector6::from(a)
    }

    fn q_strategy() -> impl Strategy<Value = [f64; 6]> {
        [
            -10.0..10.0f64,
            -10.0..10.0f64,
            -6.3..6.3f64,
            -6.3..6.3f64,
            -6.3..6.3f64,
            -6.3..6.3f64,
        ]
    }

    fn qd_strategy() -> impl Strategy<Value = [f64; 6]> {
        [
            -3.0..3.0f64,
            -3.0..3.0f64,
            -3.0..3.0f64,
            -5.0..5.0f64,
            -5.0..5.0f64,
            -5.0..5.0f64,
        ]
    }

    proptest! {
        /// Property 2: M symmetric positive definite.
        #[test]
        fn mass_matrix_is_symmetric_positive_definite(q in q_strategy()) {
            for model in models() {
                let m = model.mass_matrix(&vec6(q));
                prop_assert!((m - m.transpose()).norm() < 1e-12 * m.norm());
                let eig = m.symmetric_eigenvalues();
                let min = eig.iter().cloned().fold(f64::INFINITY, f64::min);
                prop_assert!(min > 1e-4, "min eigenvalue {min}");
                prop_assert!(m.cholesky().is_some());
            }
        }

        /// Property 4: xᵀ (Ṁ − 2C) x = 0, with Ṁ by central finite differences along q̇.
        #[test]
        fn mdot_minus_2c_is_skew(q in q_strategy(), qd in qd_strategy(), x in qd_strategy()) {
            for model in models() {
                let (q, qd, x) = (vec6(q), vec6(qd), vec6(x));
                let h = 1e-6;
                let mdot = (model.mass_matrix(&(q + h * qd)) - model.mass_matrix(&(q - h * qd))) / (2.0 * h);
                let c = model.coriolis(&q, &qd);
                let s = mdot - 2.0 * c;
                let quad = x.dot(&(s * x));
                let scale = 1.0 + mdot.norm() * x.norm_squared();
                prop_assert!(quad.abs() < 1e-6 * scale, "xᵀ(Ṁ−2C)x = {quad}");
                // Analytic Ṁ (Σ ∂M/∂q_i q̇_i) against the finite difference.
                let mut d = ModelData::new();
                model.compute(&q, &qd, &mut d);
                let mut mdot_an = Matrix6::zeros();
                for i in 0..4 { mdot_an += d.dm[i] * qd[2 + i]; }
                prop_assert!((mdot_an - mdot).norm() < 1e-6 * (1.0 + mdot.norm()));
                // Ṁ = C + Cᵀ.
                prop_assert!((mdot_an - c - c.transpose()).norm() < 1e-9 * (1.0 + mdot.norm()));
            }
        }

        /// C(q, 0) = 0 and ‖C(q, q̇)‖ is linear in q̇ (Property 3).
        #[test]
        fn coriolis_is_linear_in_qdot(q in q_strategy(), qd in qd_strategy(), k in 0.1..10.0f64) {
            for model in models() {
                let (q, qd) = (vec6(q), vec6(qd));
                prop_assert_eq!(model.coriolis(&q, &Vector6::zeros()).norm(), 0.0);
                let c1 = model.coriolis(&q, &qd);
                let ck = model.coriolis(&q, &(k * qd));
                prop_assert!((ck - k * c1).norm() <= 1e-10 * (1.0 + ck.norm()));
                prop_assert!((ck.norm() - k * c1.norm()).abs() <= 1e-10 * (1.0 + ck.norm()));
            }
        }

        /// The Christoffel bias equals the Newton–Euler velocity-product vector.
        #[test]
        fn christoffel_bias_matches_newton_euler(q in q_strategy(), qd in qd_strategy()) {
            for model in models() {
                let (q, qd) = (vec6(q), vec6(qd));
                let mut d = ModelData::new();
                model.compute(&q, &qd, &mut d);
                let ne = model.velocity_product_newton_euler(&q, &qd);
                prop_assert!((d.bias - ne).norm() < 1e-10 * (1.0 + ne.norm()), "{} vs {}", d.bias, ne);
            }
        }
    }

    /// Property 3 bound: sup ‖C(q, q̇)‖ / ‖q̇‖ over random samples is finite
    /// and q-independent in magnitude (k_c).
    #[test]
    fn coriolis_bound_kc_exists() {
        let model = Model::new(&RobotParams::actual());
        let mut kc: f64 = 0.0;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let q = Vector6::from_fn(|_, _| 6.0 * rnd());
            let qd = Vector6::from_fn(|_, _| 4.0 * rnd());
            let c = model.coriolis(&q, &qd);
            kc = kc.max(c.norm() / qd.norm());
        }
        assert!(kc.is_finite() && kc > 0.0 && kc < 10.0, "k_c = {kc}");
    }

    #[test]
    fn mass_matrix_at_zero_is_the_hand_computed_one() {
        // All angles 0, arm at C: link centres at x = l1/2, l1 + l2/2, l1 + l2 + l3/2 on the x axis.
        let p = RobotParams::nominal();
        let model = Model::new(&p);
        let m = model.mass_matrix(&Vector6::zeros());
        let (m1, m2, m3) = (p.link1.mass, p.link2.mass, p.link3.mass);
        let (l1, l2, l3) = (p.link1.length, p.link2.length, p.link3.length);
        let mt = p.platform.mass + m1 + m2 + m3;
        assert!((m[(0, 0)] - mt).abs() < 1e-12);
        assert!((m[(1, 1)] - mt).abs() < 1e-12);
        assert!(m[(0, 1)].abs() < 1e-12);
        // x row couples to nothing angular (all centres on the x axis: ∂x_c/∂θ = −y = 0).
        for k in 2..6 {
            assert!(m[(0, k)].abs() < 1e-12);
        }
        // y row: ∂y_c/∂θ3 = l3/2 for link 3 only.
        assert!((m[(1, 5)] - m3 * l3 / 2.0).abs() < 1e-12);
        assert!((m[(1, 4)] - (m2 * l2 / 2.0 + m3 * (l2 + l3 / 2.0))).abs() < 1e-12);
        // Arm block, θ3 diagonal: m3 (l3/2)² + I3com = I3 about its joint.
        assert!((m[(5, 5)] - p.link3.inertia).abs() < 1e-12);
        // θ1 diagonal: inertia of the straight arm about joint 1.
        let i1 = p.link1.inertia
            + p.link2.inertia_com()
            + m2 * (l1 + l2 / 2.0).powi(2)
            + p.link3.inertia_com()
            + m3 * (l1 + l2 + l3 / 2.0).powi(2);
        assert!((m[(3, 3)] - i1).abs() < 1e-12);
        // θb diagonal = platform inertia + the arm's about C (= joint 1 here).
        assert!((m[(2, 2)] - (p.platform.inertia + i1)).abs() < 1e-12);
    }

    /// RK4 of zero-torque free motion; returns the final state.
    fn free_motion(
        model: &Model,
        q0: Vector6<f64>,
        qd0: Vector6<f64>,
        dt: f64,
        steps: usize,
    ) -> (Vector6<f64>, Vector6<f64>) {
        let mut d = ModelData::new();
        let mut f = |q: &Vector6<f64>, qd: &Vector6<f64>| {
            model
                .forward_dynamics(q, qd, &Vector6::zeros(), &mut d)
                .unwrap()
        };
        let (mut q, mut qd) = (q0, qd0);
        for _ in 0..steps {
            let k1v = qd;
            let k1a = f(&q, &qd);
            let k2v = qd + 0.5 * dt * k1a;
            let k2a = f(&(q + 0.5 * dt * k1v), &k2v);
            let k3v = qd + 0.5 * dt * k2a;
            let k3a = f(&(q + 0.5 * dt * k2v), &k3v);
            let k4v = qd + dt * k3a;
            let k4a = f(&(q + dt * k3v), &k4v);
            q += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            qd += dt / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a);
        }
        (q, qd)
    }

    #[test]
    fn zero_torque_motion_conserves_energy_and_momentum() {
        for model in models() {
            let q0 = vec6([2.0, 2.0, 0.5, 1.0, 1.0, 1.0]);
            let qd0 = vec6([0.3, -0.2, 0.4, 2.0, -3.0, 4.0]);
            let (q, qd) = free_motion(&model, q0, qd0, 1e-4, 20_000); // 2 s
            let e0 = model.kinetic_energy(&q0, &qd0);
            let e1 = model.kinetic_energy(&q, &qd);
            assert!((e1 - e0).abs() < 1e-8 * e0, "energy {e0} -> {e1}");
            let p0 = model.linear_momentum(&q0, &qd0);
            let p1 = model.linear_momentum(&q, &qd);
            assert!(
                (p1 - p0).norm() < 1e-8 * (1.0 + p0.norm()),
                "momentum {p0} -> {p1}"
            );
            let h0 = model.angular_momentum(&q0, &qd0);
            let h1 = model.angular_momentum(&q, &qd);
            assert!(
                (h1 - h0).abs() < 1e-8 * (1.0 + h0.abs()),
                "angular momentum {h0} -> {h1}"
            );
            // The motion really happened (the test would be vacuous otherwise).
            assert!((q - q0).norm() > 1.0);
        }
    }

    #[test]
    fn arm_rows_match_the_full_model() {
        for model in models() {
            let q = vec6([1.0, -2.0, 0.3, 0.7, -1.1, 2.4]);
            let qd = vec6([0.2, -0.1, 0.5, 1.5, -2.0, 0.7]);
            let mut d = ModelData::new();
            let (rows, bias) = model.arm_rows_mut(&q, &qd, &mut d);
            model.compute(&q, &qd, &mut d);
            for r in 0..3 {
                for c in 0..6 {
                    assert!((rows[(r, c)] - d.m[(3 + r, c)]).abs() < 1e-12);
                }
                assert!((bias[r] - d.bias[3 + r]).abs() < 1e-10 * (1.0 + d.bias.norm()));
            }
        }
    }

    #[test]
    fn blocks_are_the_arm_rows() {
        let model = Model::new(&RobotParams::nominal());
        let m = model.mass_matrix(&vec6([0.0, 0.0, 0.3, 0.2, -0.4, 0.9]));
        let m22 = arm_block(&m);
        let m21 = coupling_block(&m);
        for r in 0..3 {
            for c in 0..3 {
                assert_eq!(m22[(r, c)], m[(3 + r, 3 + c)]);
                assert_eq!(m21[(r, c)], m[(3 + r, c)]);
            }
        }
    }
}
