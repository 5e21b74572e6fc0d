//! The Riccati equation (31) of the learning law:
//! `Aᵀ P + P A + P B Bᵀ P + Q = 0`, with `A = [[0, I], [−kp2, −kd2]]` and
//! `B = [0; I]` (eq. 29).
//!
//! Note the `+` sign on the quadratic term (an H∞-type equation, not the LQR
//! one): a real solution exists only when `Q` is small enough for the gains.
//! We want the *stabilising* solution, the one for which `A + B Bᵀ P` is
//! Hurwitz. It spans the stable invariant subspace of the Hamiltonian
//! `H = [[A, B Bᵀ], [−Q, −Aᵀ]]`: if `H [I; P] = [I; P] Λs` with `Λs` stable,
//! the lower block row gives eq. (31) and `Λs = A + B Bᵀ P`.
//!
//! We compute that subspace with the matrix sign function (Newton iteration
//! `Z ← ½ (c Z + (c Z)⁻¹)` with determinant scaling): `sign(H) + I` has the
//! stable subspace as its null space, so `[W12; W22 + I] P = −[W11 + I; W21]`
//! (solved in the least-squares sense). Eigenvalues of `H` on the imaginary
//! axis — the case without a stabilising solution — stop the iteration from
//! converging, and every result is re-checked (residual, symmetry,
//! `P ≻ 0`, `A + B Bᵀ P` Hurwitz) before it is accepted.
//!
//! Not real-time: run once at configure time. Allocation-free anyway
//! (12×12 fixed-size matrices).

use nalgebra::{Matrix3, Matrix6, SMatrix};
use std::fmt;

type M12 = SMatrix<f64, 12, 12>;

/// The block matrices `A` (6×6) and `B` (6×3) of eq. (29).
pub fn error_dynamics(
    kp2: &Matrix3<f64>,
    kd2: &Matrix3<f64>,
) -> (Matrix6<f64>, SMatrix<f64, 6, 3>) {
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-kp2));
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-kd2));
    let mut b = SMatrix::<f64, 6, 3>::zeros();
    b.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&Matrix3::identity());
    (a, b)
}

/// Why eq. (31) has no usable solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RiccatiError {
    /// The sign iteration did not converge: the Hamiltonian has eigenvalues
    /// on (or too near) the imaginary axis, so no stabilising solution exists.
    NoStabilisingSolution,
    /// A candidate was found but fails a check (residual, symmetry,
    /// definiteness or closed-loop stability), reported as the failing
    /// quantity.
    Rejected {
        /// Relative residual `‖AᵀP + PA + PBBᵀP + Q‖ / ‖Q‖`.
        residual: f64,
        /// Largest real part of the eigenvalues of `A + BBᵀP`.
        max_real_closed_loop: f64,
        /// Smallest eigenvalue of `P`.
        min_eig_p: f64,
    },
}

impl fmt::Display for RiccatiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoStabilisingSolution => write!(
                f,
                "eq. (31) AᵀP + PA + PBBᵀP + Q = 0 has no stabilising solution for these gains: \
                 the Hamiltonian has eigenvalues on the imaginary axis; reduce Q or raise kp2/kd2 \
                 (per axis with diagonal gains a solution needs Q_e ≤ kp2² and, for the rate block, \
                 kd2² ≥ 2·p12 + Q_ė)"
            ),
            Self::Rejected {
                residual,
                max_real_closed_loop,
                min_eig_p,
            } => write!(
                f,
                "eq. (31): candidate P rejected (relative residual {residual:.2e}, \
                 max Re λ(A + BBᵀP) = {max_real_closed_loop:.3e}, min λ(P) = {min_eig_p:.3e}); \
                 no stabilising positive-definite solution for these gains"
            ),
        }
    }
}

impl std::error::Error for RiccatiError {}

/// The stabilising solution `P` of eq. (31) for the error dynamics `A, B` and weight `Q`.
pub fn solve_riccati(
    a: &Matrix6<f64>,
    b: &SMatrix<f64, 6, 3>,
    q: &Matrix6<f64>,
) -> Result<Matrix6<f64>, RiccatiError> {
    let g = b * b.transpose();
    let mut h = M12::zeros();
    h.fixed_view_mut::<6, 6>(0, 0).copy_from(a);
    h.fixed_view_mut::<6, 6>(0, 6).copy_from(&g);
    h.fixed_view_mut::<6, 6>(6, 0).copy_from(&(-q));
    h.fixed_view_mut::<6, 6>(6, 6).copy_from(&(-a.transpose()));

    let mut z = h;
    let mut converged = false;
    for _ in 0..200 {
        let lu = z.lu();
        let det = lu.determinant();
        let inv = match lu.try_inverse() {
            Some(inv) if det.is_finite() && det != 0.0 => inv,
            _ => return Err(RiccatiError::NoStabilisingSolution),
        };
        let c = det.abs().powf(-1.0 / 12.0);
        let c = if c.is_finite() && c > 0.0 { c } else { 1.0 };
        let next = 0.5 * (c * z + inv / c);
        let delta = (next - z).norm();
        z = next;
        if !z.iter().all(|v| v.is_finite()) {
            return Err(RiccatiError::NoStabilisingSolution);
        }
        if delta <= 1e-13 * z.norm() {
            converged = true;
            break;
        }
    }
    // sign(H)² = I at convergence; anything else means no clean split.
    if !converged || (z * z - M12::identity()).norm() > 1e-6 {
        return Err(RiccatiError::NoStabilisingSolution);
    }
    let w11 = z.fixed_view::<6, 6>(0, 0).into_owned();
    let w12 = z.fixed_view::<6, 6>(0, 6).into_owned();
    let w21 = z.fixed_view::<6, 6>(6, 0).into_owned();
    let w22 = z.fixed_view::<6, 6>(6, 6).into_owned();
    let mut n = SMatrix::<f64, 12, 6>::zeros();
    n.fixed_view_mut::<6, 6>(0, 0).copy_from(&w12);
    n.fixed_view_mut::<6, 6>(6, 0)
        .copy_from(&(w22 + Matrix6::identity()));
    let mut r = SMatrix::<f64, 12, 6>::zeros();
    r.fixed_view_mut::<6, 6>(0, 0)
        .copy_from(&(w11 + Matrix6::identity()));
    r.fixed_view_mut::<6, 6>(6, 0).copy_from(&w21);
    let ntn = n.transpose() * n;
    let p = match ntn.cholesky() {
        Some(ch) => -ch.solve(&(n.transpose() * r)),
        None => return Err(RiccatiError::NoStabilisingSolution),
    };
    let p = 0.5 * (p + p.transpose());
    check(a, &g, q, &p)?;
    Ok(p)
}

fn check(
    a: &Matrix6<f64>,
    g: &Matrix6<f64>,
    q: &Matrix6<f64>,
    p: &Matrix6<f64>,
) -> Result<(), RiccatiError> {
    let res = a.transpose() * p + p * a + p * g * p + q;
    let residual = res.norm() / q.norm().max(1e-300);
    let max_real = (a + g * p)
        .complex_eigenvalues()
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let min_eig = p
        .symmetric_eigenvalues()
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    let stable = max_real < 0.0;
    let definite = min_eig > 0.0;
    if residual > 1e-8 || !stable || !definite {
        return Err(RiccatiError::Rejected {
            residual,
            max_real_closed_loop: max_real,
            min_eig_p: min_eig,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(q: f64) -> Result<Matrix6<f64>, RiccatiError> {
        let (a, b) = error_dynamics(&(19.0 * Matrix3::identity()), &(8.0 * Matrix3::identity()));
        solve_riccati(&a, &b, &(q * Matrix6::identity()))
    }

    #[test]
    fn known_answer_for_the_paper_gains() {
        let p = paper(50.0).unwrap();
        for i in 0..3 {
            assert!((p[(i, i)] - 92.796204).abs() < 1e-5, "p11 = {}", p[(i, i)]);
            assert!(
                (p[(i, 3 + i)] - 1.364808).abs() < 1e-5,
                "p12 = {}",
                p[(i, 3 + i)]
            );
            assert!(
                (p[(3 + i, 3 + i)] - 4.642861).abs() < 1e-5,
                "p22 = {}",
                p[(3 + i, 3 + i)]
            );
            for j in 0..3 {
                if i != j {
                    assert!(p[(i, j)].abs() < 1e-9 && p[(i, 3 + j)].abs() < 1e-9);
                }
            }
        }
        // Closed-form per-axis check: p12 solves p12² − 38 p12 + 50 = 0 (smaller root).
        let p12 = (38.0 - (38.0f64 * 38.0 - 200.0).sqrt()) / 2.0;
        assert!((p[(0, 3)] - p12).abs() < 1e-9);
    }

    #[test]
    fn non_diagonal_gains_give_a_verified_solution() {
        let kp = Matrix3::new(20.0, 2.0, 0.0, 2.0, 15.0, 1.0, 0.0, 1.0, 25.0);
        let kd = Matrix3::new(9.0, 0.5, 0.0, 0.5, 8.0, 0.0, 0.0, 0.0, 10.0);
        let (a, b) = error_dynamics(&kp, &kd);
        let q = 30.0 * Matrix6::identity();
        let p = solve_riccati(&a, &b, &q).unwrap();
        let res = a.transpose() * p + p * a + p * b * b.transpose() * p + q;
        assert!(res.norm() < 1e-8 * q.norm());
    }

    #[test]
    fn no_stabilising_solution_is_reported() {
        // Per axis: p12² − 38 p12 + Q = 0 has no real root for Q > 361.
        let e = paper(400.0).unwrap_err();
        assert!(e.to_string().contains("no stabilising"), "{e}");
    }
}
