//! Small fixed-size solvers for the hot paths (nalgebra's generic Cholesky
//! is general but slow at 3×3: it was the top entry of the simulator's
//! profile).

use nalgebra::{Matrix3, Vector3};

/// Solves `A x = b` for a symmetric positive-definite 3×3 `A` by an
/// unrolled Cholesky factorisation; `None` if `A` is not positive definite.
/// Only the lower triangle of `A` is read.
///
/// Real-time safe: no allocation.
#[inline]
pub fn solve_spd3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let l00 = a[(0, 0)];
    if l00.is_nan() || l00 <= 0.0 {
        return None;
    }
    let l00 = l00.sqrt();
    let l10 = a[(1, 0)] / l00;
    let l20 = a[(2, 0)] / l00;
    let d1 = a[(1, 1)] - l10 * l10;
    if d1.is_nan() || d1 <= 0.0 {
        return None;
    }
    let l11 = d1.sqrt();
    let l21 = (a[(2, 1)] - l20 * l10) / l11;
    let d2 = a[(2, 2)] - l20 * l20 - l21 * l21;
    if d2.is_nan() || d2 <= 0.0 {
        return None;
    }
    let l22 = d2.sqrt();
    // Forward: L y = b.
    let y0 = b[0] / l00;
    let y1 = (b[1] - l10 * y0) / l11;
    let y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    // Backward: Lᵀ x = y.
    let x2 = y2 / l22;
    let x1 = (y1 - l21 * x2) / l11;
    let x0 = (y0 - l10 * x1 - l20 * x2) / l00;
    Some(Vector3::new(x0, x1, x2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_nalgebra_cholesky_and_rejects_indefinite() {
        let a = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let b = Vector3::new(1.0, -2.0, 0.5);
        let x = solve_spd3(&a, &b).unwrap();
        let y = a.cholesky().unwrap().solve(&b);
        assert!((x - y).norm() < 1e-14);
        assert!((a * x - b).norm() < 1e-14);
        let bad = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(solve_spd3(&bad, &b).is_none());
        assert!(solve_spd3(&Matrix3::from_element(f64::NAN), &b).is_none());
    }
}
