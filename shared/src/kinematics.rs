//! Kinematics of the omnidirectional platform (Section II.A): the wheel
//! Jacobian `J0(β, η)` of eq. (2) and its pseudo-inverse, eqs. (3)–(4).
//!
//! Geometry (Fig. 2): the steering axis `F_i` of wheel `i` sits at distance
//! `D` from the platform centre C in direction `θb + α_i`; the wheel centre
//! `O_i` lies a distance `d` *ahead of* `F_i` along the wheel heading
//! `β_i = η_i + α_i + θb`, i.e. `O_i = F_i + d [cos β_i, sin β_i]`. With this
//! geometry eq. (2) is exactly the no-slip condition: the wheel centre has no
//! lateral velocity, and `r φ̇_i = −(velocity of O_i along the heading)`.
//! The test `geometric_wheel_model_agrees_with_eq_2` checks it by finite
//! differences.
//!
//! All functions are allocation-free (fixed-size nalgebra types).

use crate::params::WheelParams;
use nalgebra::{Matrix3, SMatrix, Vector2, Vector3};

/// Mounting angles `α_i` of the three wheels: `0, −2π/3, 2π/3` (clockwise numbering).
pub const ALPHA: [f64; 3] = [
    0.0,
    -2.0 * core::f64::consts::PI / 3.0,
    2.0 * core::f64::consts::PI / 3.0,
];

/// `sin α_i` and `cos α_i`.
const ALPHA_SIN: [f64; 3] = [0.0, -0.866_025_403_784_438_6, 0.866_025_403_784_438_6];
const ALPHA_COS: [f64; 3] = [1.0, -0.5, -0.5];

/// `J0(β, η)`: maps platform rates `q̇1 = [ẋ, ẏ, θ̇b]` to drive rates
/// `ζ̇ = [φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3]`, eq. (1)–(2).
pub type WheelJacobian = SMatrix<f64, 6, 3>;

/// `J0⁺`: maps drive rates to platform rates, eq. (3)–(4).
pub type WheelJacobianPinv = SMatrix<f64, 3, 6>;

/// Wheel headings `β_i = η_i + α_i + θb` [rad].
#[inline]
pub fn wheel_headings(theta_b: f64, eta: &[f64; 3]) -> [f64; 3] {
    [
        eta[0] + ALPHA[0] + theta_b,
        eta[1] + ALPHA[1] + theta_b,
        eta[2] + ALPHA[2] + theta_b,
    ]
}

/// Steering angles `η_i` out of the drive vector `ζ = [φ1, η1, φ2, η2, φ3, η3]`.
#[inline]
pub fn steering_angles(zeta: &[f64; 6]) -> [f64; 3] {
    [zeta[1], zeta[3], zeta[5]]
}

/// The wheel Jacobian `J0(β, η)` of eq. (2), exactly as printed:
///
/// `J_i = [[−cos βi / r, −sin βi / r, −(D/r) sin ηi], [sin βi / d, −cos βi / d, −(D/d) cos ηi − 1]]`.
///
/// Real-time safe: no allocation.
pub fn wheel_jacobian(w: &WheelParams, theta_b: f64, eta: &[f64; 3]) -> WheelJacobian {
    // β_i = η_i + α_i + θb: sin/cos by the addition formulas from those of
    // η_i and of θb + α_i (constant α_i), four sin_cos calls instead of six.
    wheel_jacobian_sin_cos(
        w,
        theta_b.sin_cos(),
        &[eta[0].sin_cos(), eta[1].sin_cos(), eta[2].sin_cos()],
    )
}

/// [`wheel_jacobian`] from `(sin, cos)` of `θb` and of the steering angles
/// `η_i` (for a caller that has them already).
///
/// Real-time safe: no allocation.
#[inline]
pub fn wheel_jacobian_sin_cos(
    w: &WheelParams,
    theta_b: (f64, f64),
    eta: &[(f64, f64); 3],
) -> WheelJacobian {
    let (st, ct) = theta_b;
    let mut j = WheelJacobian::zeros();
    for i in 0..3 {
        let (sa, ca) = (ALPHA_SIN[i], ALPHA_COS[i]);
        let (sta, cta) = (st * ca + ct * sa, ct * ca - st * sa);
        let (se, ce) = eta[i];
        let (sb, cb) = (se * cta + ce * sta, ce * cta - se * sta);
        j[(2 * i, 0)] = -cb / w.r;
        j[(2 * i, 1)] = -sb / w.r;
        j[(2 * i, 2)] = -w.big_d / w.r * se;
        j[(2 * i + 1, 0)] = sb / w.d;
        j[(2 * i + 1, 1)] = -cb / w.d;
        j[(2 * i + 1, 2)] = -w.big_d / w.d * ce - 1.0;
    }
    j
}

/// Moore–Penrose pseudo-inverse `J0⁺ = (J0ᵀ J0)⁻¹ J0ᵀ` of eq. (3); `None`
/// when `J0ᵀ J0` is singular (rank < 3, impossible for `d/D ≤ 1/2`).
///
/// Real-time safe: no allocation.
pub fn wheel_jacobian_pinv(j: &WheelJacobian) -> Option<WheelJacobianPinv> {
    let jtj: Matrix3<f64> = j.transpose() * j;
    let inv = jtj.try_inverse()?;
    Some(inv * j.transpose())
}

/// Platform rates from drive rates, eq. (4): `q̇1 = J0⁺ ζ̇` (least squares).
pub fn platform_rates(j: &WheelJacobian, zeta_dot: &[f64; 6]) -> Option<Vector3<f64>> {
    let pinv = wheel_jacobian_pinv(j)?;
    Some(pinv * SMatrix::<f64, 6, 1>::from_column_slice(zeta_dot))
}

/// World positions of the steering axis `F_i` and the wheel centre `O_i` of
/// each wheel, from the platform pose `q1 = [x, y, θb]` and the steering
/// angles (the geometric model behind eq. (2)).
pub fn wheel_points(
    w: &WheelParams,
    q1: &[f64; 3],
    eta: &[f64; 3],
) -> [(Vector2<f64>, Vector2<f64>); 3] {
    let c = Vector2::new(q1[0], q1[1]);
    let beta = wheel_headings(q1[2], eta);
    core::array::from_fn(|i| {
        let a = q1[2] + ALPHA[i];
        let f = c + w.big_d * Vector2::new(a.cos(), a.sin());
        let o = f + w.d * Vector2::new(beta[i].cos(), beta[i].sin());
        (f, o)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::RobotParams;
    use proptest::prelude::*;

    fn wheels() -> WheelParams {
        RobotParams::nominal().wheels
    }

    /// Independent check of eq. (2): move the platform with rates `q̇1` and
    /// the wheels with the rates J0 predicts, then verify by finite
    /// differences of the wheel-centre positions that each wheel rolls
    /// without slipping: no lateral velocity, and the velocity along the
    /// heading equals `−r φ̇` (the sign convention of eq. (2)).
    fn check_rolling(q1: [f64; 3], eta: [f64; 3], q1dot: [f64; 3]) {
        let w = wheels();
        let j = wheel_jacobian(&w, q1[2], &eta);
        let zd = j * Vector3::from(q1dot);
        let h = 1e-6;
        let step = |s: f64| {
            let q = [
                q1[0] + s * q1dot[0],
                q1[1] + s * q1dot[1],
                q1[2] + s * q1dot[2],
            ];
            let e = [eta[0] + s * zd[1], eta[1] + s * zd[3], eta[2] + s * zd[5]];
            wheel_points(&w, &q, &e)
        };
        let (plus, minus) = (step(h), step(-h));
        let beta = wheel_headings(q1[2], &eta);
        for i in 0..3 {
            let v_o = (plus[i].1 - minus[i].1) / (2.0 * h);
            let heading = Vector2::new(beta[i].cos(), beta[i].sin());
            let lateral = Vector2::new(-beta[i].sin(), beta[i].cos());
            let scale = 1.0 + v_o.norm();
            assert!(
                v_o.dot(&lateral).abs() < 1e-6 * scale,
                "wheel {i} slips sideways: {}",
                v_o.dot(&lateral)
            );
            assert!(
                (v_o.dot(&heading) + w.r * zd[2 * i]).abs() < 1e-6 * scale,
                "wheel {i}: along-heading speed {} vs −r φ̇ = {}",
                v_o.dot(&heading),
                -w.r * zd[2 * i]
            );
        }
    }

    #[test]
    fn geometric_wheel_model_agrees_with_eq_2_at_a_fixed_pose() {
        check_rolling([2.0, 2.0, 0.5], [0.0, 0.0, 0.0], [1.0, -0.5, 0.3]);
        check_rolling([0.0, 0.0, 0.0], [0.3, -1.2, 2.0], [0.0, 0.0, 1.0]);
    }

    #[test]
    fn alpha_tables_match_alpha() {
        for i in 0..3 {
            assert!((ALPHA_SIN[i] - ALPHA[i].sin()).abs() < 1e-15);
            assert!((ALPHA_COS[i] - ALPHA[i].cos()).abs() < 1e-15);
        }
        // The addition-formula J0 equals the direct evaluation of eq. (2).
        let w = wheels();
        let (th, eta) = (0.7, [0.1, -2.4, 1.3]);
        let j = wheel_jacobian(&w, th, &eta);
        let beta = wheel_headings(th, &eta);
        for i in 0..3 {
            assert!((j[(2 * i, 0)] + beta[i].cos() / w.r).abs() < 1e-12);
            assert!((j[(2 * i, 1)] + beta[i].sin() / w.r).abs() < 1e-12);
            assert!((j[(2 * i + 1, 0)] - beta[i].sin() / w.d).abs() < 1e-12);
            assert!((j[(2 * i + 1, 1)] + beta[i].cos() / w.d).abs() < 1e-12);
        }
    }

    #[test]
    fn pinv_is_a_left_inverse() {
        let w = wheels();
        let j = wheel_jacobian(&w, 0.7, &[0.1, -0.4, 1.3]);
        let p = wheel_jacobian_pinv(&j).unwrap();
        assert!((p * j - Matrix3::identity()).norm() < 1e-12);
        let v = Vector3::new(0.3, -1.0, 0.25);
        let back = platform_rates(&j, &(j * v).into()).unwrap();
        assert!((back - v).norm() < 1e-12);
    }

    proptest! {
        #[test]
        fn geometric_wheel_model_agrees_with_eq_2(
            x in -10.0..10.0f64, y in -10.0..10.0f64, th in -6.3..6.3f64,
            e1 in -3.2..3.2f64, e2 in -3.2..3.2f64, e3 in -3.2..3.2f64,
            vx in -2.0..2.0f64, vy in -2.0..2.0f64, w in -2.0..2.0f64,
        ) {
            check_rolling([x, y, th], [e1, e2, e3], [vx, vy, w]);
        }

        #[test]
        fn j0_has_rank_3_when_d_over_big_d_at_most_half(
            th in -6.3..6.3f64, e1 in -3.2..3.2f64, e2 in -3.2..3.2f64, e3 in -3.2..3.2f64,
            gamma in 0.01..0.5f64,
        ) {
            let mut w = wheels();
            w.d = gamma * w.big_d;
            let j = wheel_jacobian(&w, th, &[e1, e2, e3]);
            let sv = j.svd(false, false).singular_values;
            let min = sv.iter().cloned().fold(f64::INFINITY, f64::min);
            let max = sv.iter().cloned().fold(0.0, f64::max);
            prop_assert!(min > 1e-6 * max, "singular values {sv:?}");
            prop_assert!(wheel_jacobian_pinv(&j).is_some());
        }
    }
}
