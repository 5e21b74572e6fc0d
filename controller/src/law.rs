//! The adaptive hybrid controller of Section III and its CTC baseline.
//!
//! Per step, from the measured state and the desired trajectory at the
//! state's time `t`:
//!
//! * Platform, eq. (10): `e1 = q1d − q1`, `v1 = q̇1d + kp1 e1`,
//!   `u1 = J0(β, η) v1`. Its derivative `a1 = q̈1d + kp1 (q̇1d − q̇1)` is the
//!   platform acceleration used in the coupling torque.
//! * Arm, eq. (14) with the printed `q̇2d` read as `q̈2d`:
//!   `τ0 = M22 (q̈2d + kd2 ė2 + kp2 e2) + [C q̇]arm + G2 + M21 a1`, where
//!   `[C q̇]arm` (arm rows of `C(q, q̇) q̇` with all six measured rates)
//!   already contains `C21 q̇1 + C22 q̇2`. Nominal model.
//! * AHC only, eqs. (16), (26): `u2 = τ0 − M22 ρ̂`, `ρ̂ = Ŵ φ(z)`,
//!   `z = [q2, q̇2, q̈2]` with `q̈2` a filtered difference of `q̇2`, and the
//!   corrected learning law `Ŵ̇ = −Bᵀ P x φᵀ Λ⁻¹`, `x = [e2, ė2]`.
//! * TDE ([`crate::tde`]) replaces `τ0` by the time-delay estimate.
//! * AHC-TDE (an extension): `u2 = τ_TDE − M̄ ρ̂`, the network (of
//!   `[controller.ahc_tde]`) learning what TDE gets wrong with the same law.
//!   With `M̄ q̈ + H = τ` and `Ĥ = H(t−L)`, the arm obeys
//!   `ë + kd ė + kp e = ρ̂ + (H − Ĥ)/M̄`, so `ρ̂` is driven to `−(H − Ĥ)/M̄`,
//!   the estimate's one-period error; `γ = 0` is TDE exactly.
//!
//! One `q̈2` estimator ([`crate::accel`]) serves every law that needs one.
//!
//! [`ArmLaw::update`] is plain code: no clock, no I/O. Real-time safe: no
//! allocation, no lock (checked by an allocation-counting test).

use crate::accel::AccelEstimator;
use crate::rbf::{Rbf, INPUTS};
use crate::riccati::{error_dynamics, solve_riccati, RiccatiError};
use crate::tde::Tde;
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use omm_shared::abi::{Command, PlantState, MODE_RUN};
use omm_shared::dynamics::{arm_block, coupling_block, Model, ModelData};
use omm_shared::kinematics::{steering_angles, wheel_jacobian};
use omm_shared::scenario::{
    ControllerKind, ControllerSpec, Desired, RbfInput, RbfSpec, ScenarioError, Trajectory,
};
use std::fmt;

/// Validated controller configuration (built from a scenario's `[controller]`).
#[derive(Debug, Clone)]
pub struct LawConfig {
    /// AHC or CTC.
    pub kind: ControllerKind,
    /// The controller's (nominal) model.
    pub model: Model,
    /// Desired trajectory.
    pub trajectory: Trajectory,
    /// Platform gain `kp1`.
    pub kp1: Matrix3<f64>,
    /// Arm proportional gain `kp2`.
    pub kp2: Matrix3<f64>,
    /// Arm derivative gain `kd2`.
    pub kd2: Matrix3<f64>,
    /// Riccati weight `Q`.
    pub q: Matrix6<f64>,
    /// The full spec (RBF, limits).
    pub spec: ControllerSpec,
    /// Nominal control period [s] (learning step on the first cycle).
    pub period_s: f64,
    /// Learning-law sign: −1 corrected (default), +1 as printed in eq. (30).
    pub learning_sign: f64,
}

/// Why a controller could not be configured.
#[derive(Debug, Clone)]
pub enum ConfigError {
    /// A config field is invalid.
    Field(ScenarioError),
    /// Eq. (31) has no stabilising solution.
    Riccati(RiccatiError),
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Field(e) => e.fmt(f),
            Self::Riccati(e) => write!(f, "controller.kp2/kd2/q: {e}"),
        }
    }
}

impl std::error::Error for ConfigError {}

impl From<ScenarioError> for ConfigError {
    fn from(e: ScenarioError) -> Self {
        Self::Field(e)
    }
}

impl From<RiccatiError> for ConfigError {
    fn from(e: RiccatiError) -> Self {
        Self::Riccati(e)
    }
}

impl LawConfig {
    /// Validates `spec` and builds the configuration.
    pub fn new(
        kind: ControllerKind,
        spec: &ControllerSpec,
        trajectory: &Trajectory,
        period_s: f64,
    ) -> Result<Self, ConfigError> {
        let params = spec.model.resolve("controller.model")?;
        Ok(Self {
            kind,
            model: Model::new(&params),
            trajectory: *trajectory,
            kp1: spec.kp1.to_matrix::<3>("controller.kp1")?,
            kp2: spec.kp2.to_matrix::<3>("controller.kp2")?,
            kd2: spec.kd2.to_matrix::<3>("controller.kd2")?,
            q: spec.q.to_matrix::<6>("controller.q")?,
            spec: spec.clone(),
            period_s,
            learning_sign: -1.0,
        })
    }
}

/// Diagnostics of the last step (for logs, status and CSV).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Diagnostics {
    /// `q_d − q` (all six).
    pub error: [f64; 6],
    /// Desired state used.
    pub desired: Desired,
    /// `ρ̂` (zero for CTC).
    pub rho_hat: [f64; 3],
    /// `‖Ŵ‖_F` (zero for CTC).
    pub w_norm: f64,
    /// `τ0`, the CTC part of the arm torque.
    pub tau0: [f64; 3],
    /// `a1`, the platform acceleration used in the coupling torque.
    pub a1: [f64; 3],
    /// `q̈2` estimate fed to the network.
    pub qdd2_est: [f64; 3],
}

/// The controller: platform law (10) plus CTC (14), with the RBFNN
/// compensator (16)–(26) when configured as AHC.
#[derive(Debug, Clone)]
pub struct ArmLaw {
    cfg: LawConfig,
    /// `Bᵀ P` (3×6).
    btp: SMatrix<f64, 3, 6>,
    /// Solution of eq. (31).
    p: Matrix6<f64>,
    rbf: Option<Rbf>,
    /// The network's spec: `controller.rbf` (AHC) or `controller.ahc_tde` (AHC-TDE).
    rbf_spec: RbfSpec,
    tde: Option<Tde>,
    /// `ė2` through the optional learning-signal filter (`rbf.error_filter_hz`).
    ed2_filt: Vector3<f64>,
    data: ModelData,
    prev_time: Option<f64>,
    /// `q̈2` for AHC's network input (cut-off `controller.rbf.accel_filter_hz`).
    accel: AccelEstimator,
    /// Whether the network adapts (AHC: always; AHC-TDE: once settled).
    learning_on: bool,
    /// AHC-TDE: time the arm error has stayed below `learn_below` [s].
    settled_s: f64,
    diag: Diagnostics,
}

impl ArmLaw {
    /// Configures the law: solves eq. (31), allocates the network.
    ///
    /// Not real-time safe (allocates); call before the loop.
    pub fn new(cfg: LawConfig) -> Result<Self, ConfigError> {
        let (a, b) = error_dynamics(&cfg.kp2, &cfg.kd2);
        let p = solve_riccati(&a, &b, &cfg.q)?;
        let btp = b.transpose() * p;
        let rbf_spec = match cfg.kind {
            ControllerKind::AhcTde => cfg.spec.ahc_tde.rbf(),
            _ => cfg.spec.rbf,
        };
        let rbf = cfg.kind.is_adaptive().then(|| Rbf::new(&rbf_spec));
        let tde = matches!(cfg.kind, ControllerKind::Tde | ControllerKind::AhcTde)
            .then(|| Tde::new(&cfg.spec.tde));
        let accel = AccelEstimator::new(cfg.spec.rbf.accel_filter_hz);
        let waits_to_learn =
            cfg.kind == ControllerKind::AhcTde && cfg.spec.ahc_tde.learn_below > 0.0;
        Ok(Self {
            cfg,
            btp,
            p,
            rbf,
            rbf_spec,
            tde,
            ed2_filt: Vector3::zeros(),
            data: ModelData::new(),
            prev_time: None,
            accel,
            learning_on: !waits_to_learn,
            settled_s: 0.0,
            diag: Diagnostics::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LawConfig {
        &self.cfg
    }

    /// `P` of eq. (31).
    pub fn riccati_p(&self) -> &Matrix6<f64> {
        &self.p
    }

    /// AHC, CTC, TDE or AHC-TDE.
    pub fn kind(&self) -> ControllerKind {
        self.cfg.kind
    }

    /// Diagnostics of the last [`ArmLaw::update`].
    pub fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }

    /// The network (AHC and AHC-TDE).
    pub fn rbf(&self) -> Option<&Rbf> {
        self.rbf.as_ref()
    }

    /// Forgets the filter history (after a Hold, the next state may be far
    /// from the last one); keeps the learned weights.
    pub fn reset_history(&mut self) {
        self.prev_time = None;
        self.accel.reset();
        if self.cfg.kind == ControllerKind::AhcTde && self.cfg.spec.ahc_tde.learn_below > 0.0 {
            self.learning_on = false;
            self.settled_s = 0.0;
        }
        if let Some(tde) = self.tde.as_mut() {
            tde.reset();
        }
    }

    /// After a non-finite law output the learned weights are not trusted:
    /// `Ŵ` goes back to its initial value `Ŵ(0) = 0` (so re-arming cannot
    /// fault again on the same weights) and the filter history is
    /// forgotten. A no-op for the weights of CTC. Real-time safe.
    pub fn reset_learning(&mut self) {
        if let Some(r) = self.rbf.as_mut() {
            r.reset();
        }
        self.reset_history();
        self.diag.w_norm = 0.0;
    }

    /// Test hook: makes the next AHC output non-finite (a NaN weight).
    #[cfg(test)]
    pub(crate) fn poison_weights_for_test(&mut self) {
        if let Some(r) = self.rbf.as_mut() {
            r.poison_for_test();
        }
    }

    /// One control step from `state` at trajectory time `t` [s] (the state's
    /// `sim_time_ns`). Calling it again with the same state (same `t`)
    /// does not advance the learning law or the acceleration filter, so
    /// repeated calls return the same command. Returns a `Run` command with `state_seq` set; the
    /// caller fills `seq`, `stamp_ns` and `valid_until_ns`.
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn update(&mut self, state: &PlantState, t: f64) -> Command {
        let des = self.cfg.trajectory.eval(t);
        self.update_with(state, t, &des)
    }

    /// [`ArmLaw::update`] with the desired state `des` at `t` given by the
    /// caller (the reference in force: the scenario's trajectory or a
    /// received one).
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn update_with(&mut self, state: &PlantState, t: f64, des: &Desired) -> Command {
        let des = *des;
        let q = Vector6::from(state.q);
        let qd = Vector6::from(state.qd);
        let qdes = Vector6::from(des.q);
        let qd_des = Vector6::from(des.qd);
        let qdd_des = Vector6::from(des.qdd);
        let e = qdes - q;
        let ed = qd_des - qd;

        // Platform, eq. (10), and its derivative a1.
        let e1 = e.fixed_rows::<3>(0).into_owned();
        let v1 = qd_des.fixed_rows::<3>(0) + self.cfg.kp1 * e1;
        let a1 = qdd_des.fixed_rows::<3>(0) + self.cfg.kp1 * ed.fixed_rows::<3>(0);
        let eta = steering_angles(&state.wheel);
        let j0 = wheel_jacobian(&self.cfg.model.params().wheels, q[2], &eta);
        let mut u1 = j0 * v1;
        let limit = self.cfg.spec.wheel_rate_limit;
        if limit > 0.0 {
            let peak = u1.amax();
            if peak > limit {
                u1 *= limit / peak;
            }
        }

        // Arm, eq. (14) with q̈2d, and the coupling torque M21 a1.
        // M and the bias C q̇ + G only (Newton–Euler form; C itself is not needed).
        self.cfg.model.mass_and_bias_mut(&q, &qd, &mut self.data);
        let m22 = arm_block(&self.data.m);
        let m21 = coupling_block(&self.data.m);
        let e2 = e.fixed_rows::<3>(3).into_owned();
        let ed2 = ed.fixed_rows::<3>(3).into_owned();
        let bias_arm = self.data.bias.fixed_rows::<3>(3).into_owned();
        let v2 = qdd_des.fixed_rows::<3>(3) + self.cfg.kd2 * ed2 + self.cfg.kp2 * e2;
        let tau0 = m22 * v2 + bias_arm + m21 * a1;

        // q̈2 estimate: first-order-filtered difference of the measured rates.
        let qd2 = qd.fixed_rows::<3>(3).into_owned();
        // Time step since the previous state used; on the first step (or after
        // a reset) one nominal period. A repeated state (same time, as when
        // the realtime loop finds no newer sample) gives 0: no learning step,
        // no new acceleration estimate.
        let (dt, first) = match self.prev_time {
            Some(tp) => ((t - tp).clamp(0.0, 10.0 * self.cfg.period_s), false),
            None => (0.0, true),
        };
        if first {
            self.accel.reset();
        }
        let mut qdd2_est = self.accel.update(&qd2, dt);
        self.prev_time = Some(t);

        // TDE replaces the model-based torque by the time-delay estimate.
        let mut tau = match self.tde.as_mut() {
            Some(tde) => tde.torque(&v2, &qd2, dt),
            None => tau0,
        };

        // RBFNN compensation (AHC), eqs. (16), (25), (26).
        let mut rho = Vector3::zeros();
        let mut w_norm = 0.0;
        if let (Some(tde), ControllerKind::AhcTde) = (self.tde.as_ref(), self.cfg.kind) {
            // AHC-TDE reads the TDE's own q̈2(t−L) (one estimator per law).
            qdd2_est = *tde.qdd2_est();
        }
        if let Some(rbf) = self.rbf.as_mut() {
            let spec = &self.rbf_spec;
            let mut z = [0.0; INPUTS];
            for i in 0..3 {
                (z[i], z[3 + i], z[6 + i]) = match spec.input {
                    RbfInput::Measured => (q[3 + i], qd[3 + i], qdd2_est[i]),
                    RbfInput::Desired => (des.q[3 + i], des.qd[3 + i], des.qdd[3 + i]),
                };
            }
            rho = rbf.output(&z);
            match self.tde.as_ref() {
                Some(tde) => tau -= tde.mbar().component_mul(&rho),
                None => tau -= m22 * rho,
            }
        }

        // Optional actuator limits.
        let mut saturated = [false; 3];
        for i in 0..3 {
            let lim = self.cfg.spec.torque_limit[i];
            if lim > 0.0 && tau[i].abs() > lim {
                tau[i] = tau[i].clamp(-lim, lim);
                saturated[i] = true;
            }
        }
        if let Some(tde) = self.tde.as_mut() {
            tde.record(&tau);
        }

        // Learning (AHC): Ŵ̇ = −γ Bᵀ P x φᵀ, x = [e2, ė2]. Anti-windup: a
        // joint whose torque saturates does not adapt this step (its row of
        // Bᵀ P x is zeroed), so Ŵ does not integrate an error the actuator
        // cannot remove.
        if let Some(rbf) = self.rbf.as_mut() {
            let step = if first { self.cfg.period_s } else { dt };
            let fc = self.rbf_spec.error_filter_hz;
            if fc > 0.0 && !first {
                let tf = 1.0 / (2.0 * core::f64::consts::PI * fc);
                self.ed2_filt += dt / (tf + dt) * (ed2 - self.ed2_filt);
            } else {
                self.ed2_filt = ed2;
            }
            let mut x = Vector6::zeros();
            x.fixed_rows_mut::<3>(0).copy_from(&e2);
            x.fixed_rows_mut::<3>(3).copy_from(&self.ed2_filt);
            let mut s = self.btp * x;
            for i in 0..3 {
                if saturated[i] {
                    s[i] = 0.0;
                }
            }
            // AHC-TDE starts learning once the start-up transient is over.
            if !self.learning_on {
                let a = &self.cfg.spec.ahc_tde;
                if e2.amax() <= a.learn_below {
                    self.settled_s += step;
                } else {
                    self.settled_s = 0.0;
                }
                self.learning_on = self.settled_s >= a.learn_after_s;
                if !self.learning_on {
                    s = Vector3::zeros();
                }
            }
            if step > 0.0 {
                rbf.learn(&s, step, self.cfg.learning_sign);
            }
            w_norm = rbf.weight_norm();
        }

        self.diag = Diagnostics {
            error: e.into(),
            desired: des,
            rho_hat: rho.into(),
            w_norm,
            tau0: tau0.into(),
            a1: a1.into(),
            qdd2_est: qdd2_est.into(),
        };
        Command {
            seq: 0,
            state_seq: state.seq,
            stamp_ns: 0,
            valid_until_ns: 0,
            wheel_rate: u1.into(),
            arm_torque: tau.into(),
            mode: MODE_RUN,
            _pad: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omm_shared::scenario::Scenario;

    fn law(kind: ControllerKind) -> ArmLaw {
        let s = Scenario::paper();
        ArmLaw::new(LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s).unwrap())
            .unwrap()
    }

    fn state() -> PlantState {
        let mut st = PlantState::zeroed();
        st.seq = 1;
        st.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
        st
    }

    #[test]
    fn a_repeated_state_does_not_advance_learning() {
        let mut l = law(ControllerKind::Ahc);
        let st = state();
        l.update(&st, 0.0);
        let mut st2 = st;
        st2.seq = 2;
        st2.sim_time_ns = 1_000_000;
        l.update(&st2, 1e-3);
        let w1 = l.diagnostics().w_norm;
        assert!(w1 > 0.0);
        // Repeats of the same state: no further learning, identical commands.
        let c2 = l.update(&st2, 1e-3);
        let c3 = l.update(&st2, 1e-3);
        assert_eq!(l.diagnostics().w_norm, w1);
        assert_eq!(c2.arm_torque, c3.arm_torque);
    }

    /// A deterministic, wandering sequence of states (no plant needed).
    fn states(n: usize) -> impl Iterator<Item = (PlantState, f64)> {
        (0..n).map(|k| {
            let t = k as f64 * 1e-3;
            let mut st = state();
            st.seq = k as u64 + 1;
            st.sim_time_ns = k as u64 * 1_000_000;
            for i in 0..6 {
                let w = 1.0 + 0.3 * i as f64;
                st.q[i] += 0.2 * (w * t).sin();
                st.qd[i] = 0.2 * w * (w * t).cos() + 0.01 * ((k * (i + 3)) % 7) as f64;
            }
            (st, t)
        })
    }

    #[test]
    fn ahc_tde_with_zero_learning_rate_is_tde_bit_for_bit() {
        let mut s = Scenario::paper();
        s.controller.ahc_tde.gamma = 0.0;
        fn mk(s: &Scenario, kind: ControllerKind) -> ArmLaw {
            ArmLaw::new(LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s).unwrap())
                .unwrap()
        }
        let (mut tde, mut ahc_tde) = (mk(&s, ControllerKind::Tde), mk(&s, ControllerKind::AhcTde));
        for (st, t) in states(3000) {
            let a = tde.update(&st, t);
            let b = ahc_tde.update(&st, t);
            assert_eq!(a.arm_torque, b.arm_torque, "t = {t}");
            assert_eq!(a.wheel_rate, b.wheel_rate);
        }
        assert_eq!(ahc_tde.diagnostics().w_norm, 0.0);
        // With learning the network acts: the torques part.
        s.controller.ahc_tde.gamma = 200.0;
        s.controller.ahc_tde.learn_below = 0.0; // these states are ~1 rad off
        let (mut tde, mut ahc_tde) = (mk(&s, ControllerKind::Tde), mk(&s, ControllerKind::AhcTde));
        let mut differ = 0;
        for (st, t) in states(3000) {
            let a = tde.update(&st, t);
            let b = ahc_tde.update(&st, t);
            differ += (a.arm_torque != b.arm_torque) as usize;
        }
        assert!(differ > 2900, "{differ}");
        assert!(ahc_tde.diagnostics().w_norm > 0.0);
    }

    #[test]
    fn ctc_torque_is_the_hand_assembled_eq_14() {
        // At rest, with q̇ = 0: [Cq̇]arm = 0, so τ0 = M22 (q̈2d + kd2 q̇2d + kp2 e2) + M21 a1
        // with a1 = q̈1d + kp1 q̇1d.
        let mut l = law(ControllerKind::Ctc);
        let st = state();
        let t = 2.0;
        let cmd = l.update(&st, t);
        let s = Scenario::paper();
        let d = s.trajectory.eval(t);
        let m = Model::new(&omm_shared::RobotParams::nominal()).mass_matrix(&Vector6::from(st.q));
        let m22 = arm_block(&m);
        let m21 = coupling_block(&m);
        let e2 = Vector3::new(d.q[3] - 1.0, d.q[4] - 1.0, d.q[5] - 1.0);
        let ed2 = Vector3::new(d.qd[3], d.qd[4], d.qd[5]);
        let a2 = Vector3::new(d.qdd[3], d.qdd[4], d.qdd[5]);
        let a1 = Vector3::new(d.qdd[0], d.qdd[1], d.qdd[2])
            + 5.0 * Vector3::new(d.qd[0], d.qd[1], d.qd[2]);
        let tau = m22 * (a2 + 8.0 * ed2 + 19.0 * e2) + m21 * a1;
        for i in 0..3 {
            assert!(
                (cmd.arm_torque[i] - tau[i]).abs() < 1e-9,
                "{:?} vs {tau}",
                cmd.arm_torque
            );
        }
        // Platform: u1 = J0 (q̇1d + kp1 e1).
        let j0 = wheel_jacobian(
            &omm_shared::RobotParams::nominal().wheels,
            st.q[2],
            &[0.0; 3],
        );
        let v1 = Vector3::new(
            d.qd[0] + 5.0 * (d.q[0] - 2.0),
            d.qd[1] + 5.0 * (d.q[1] - 2.0),
            d.qd[2] + 5.0 * (d.q[2] - 0.5),
        );
        let u1 = j0 * v1;
        for i in 0..6 {
            assert!((cmd.wheel_rate[i] - u1[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn limits_clamp_torque_and_scale_wheel_rates() {
        let mut s = Scenario::paper();
        s.controller.torque_limit = [1.0, 1.0, 1.0];
        s.controller.wheel_rate_limit = 2.0;
        let mut l = ArmLaw::new(
            LawConfig::new(
                ControllerKind::Ahc,
                &s.controller,
                &s.trajectory,
                s.period_s,
            )
            .unwrap(),
        )
        .unwrap();
        let cmd = l.update(&state(), 0.0);
        assert!(cmd.arm_torque.iter().all(|t| t.abs() <= 1.0));
        let peak = cmd.wheel_rate.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 2.0).abs() < 1e-12, "{peak}");
    }

    #[test]
    fn bad_gains_are_refused_with_the_field_name() {
        let mut s = Scenario::paper();
        s.controller.q = omm_shared::scenario::GainSpec::Scalar(400.0);
        let cfg = LawConfig::new(
            ControllerKind::Ahc,
            &s.controller,
            &s.trajectory,
            s.period_s,
        )
        .unwrap();
        let e = ArmLaw::new(cfg).unwrap_err().to_string();
        assert!(
            e.contains("controller.kp2/kd2/q") && e.contains("no stabilising"),
            "{e}"
        );
        s.controller.kd2 = omm_shared::scenario::GainSpec::Scalar(-1.0);
        let e = LawConfig::new(
            ControllerKind::Ahc,
            &s.controller,
            &s.trajectory,
            s.period_s,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("controller.kd2"), "{e}");
    }
}
