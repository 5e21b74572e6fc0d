//! Scenarios as data (Section IV is one instance): initial state, desired
//! trajectory, controller gains, plant parameters, unmodeled friction `Δ2`
//! and disturbance `d2`. Loaded from TOML (`config/paper.toml` is Section IV
//! exactly) and validated at load; errors name the file, the field and the
//! valid range.
//!
//! Both processes read the same file: the plant uses `[initial]` and
//! `[plant]`, the controller `[trajectory]` and `[controller]`.

use crate::params::{ParamsError, RobotParams};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// One axis of the desired trajectory: `offset + amplitude · sin(omega·t + phase)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sinusoid {
    /// Amplitude [m or rad] (default 0); finite.
    #[serde(default)]
    pub amplitude: f64,
    /// Angular frequency [rad/s] (default 0); finite.
    #[serde(default)]
    pub omega: f64,
    /// Phase [rad] (default 0); finite. `cos` is `phase = π/2`.
    #[serde(default)]
    pub phase: f64,
    /// Offset [m or rad] (default 0); finite.
    #[serde(default)]
    pub offset: f64,
}

impl Sinusoid {
    /// `amplitude · sin(omega·t + phase)` (no offset, no phase).
    pub const fn sine(amplitude: f64, omega: f64) -> Self {
        Self {
            amplitude,
            omega,
            phase: 0.0,
            offset: 0.0,
        }
    }

    /// Value, first and second time derivative at `t` [s].
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let (s, c) = (self.omega * t + self.phase).sin_cos();
        (
            self.offset + self.amplitude * s,
            self.amplitude * self.omega * c,
            -self.amplitude * self.omega * self.omega * s,
        )
    }
}

/// Desired trajectory `q_d(t)`, one sinusoid per coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// `x_d` [m].
    pub x: Sinusoid,
    /// `y_d` [m].
    pub y: Sinusoid,
    /// `θb_d` [rad].
    pub theta_b: Sinusoid,
    /// `θ1_d` [rad].
    pub theta1: Sinusoid,
    /// `θ2_d` [rad].
    pub theta2: Sinusoid,
    /// `θ3_d` [rad].
    pub theta3: Sinusoid,
}

/// Desired position, velocity and acceleration of all six coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Desired {
    /// `q_d`.
    pub q: [f64; 6],
    /// `q̇_d`.
    pub qd: [f64; 6],
    /// `q̈_d`.
    pub qdd: [f64; 6],
}

impl Trajectory {
    /// Section IV: `[10 sin 0.1t, 8 cos 0.05t, sin 0.1t, 3 sin 0.1t, 2 sin 0.1t, sin 0.1t]`.
    pub const fn paper() -> Self {
        Self {
            x: Sinusoid::sine(10.0, 0.1),
            y: Sinusoid {
                amplitude: 8.0,
                omega: 0.05,
                phase: core::f64::consts::FRAC_PI_2,
                offset: 0.0,
            },
            theta_b: Sinusoid::sine(1.0, 0.1),
            theta1: Sinusoid::sine(3.0, 0.1),
            theta2: Sinusoid::sine(2.0, 0.1),
            theta3: Sinusoid::sine(1.0, 0.1),
        }
    }

    /// The axes in `q` order.
    pub fn axes(&self) -> [&Sinusoid; 6] {
        [
            &self.x,
            &self.y,
            &self.theta_b,
            &self.theta1,
            &self.theta2,
            &self.theta3,
        ]
    }

    /// `q_d(t)`, `q̇_d(t)`, `q̈_d(t)`. Real-time safe: no allocation.
    pub fn eval(&self, t: f64) -> Desired {
        let mut d = Desired::default();
        for (i, a) in self.axes().iter().enumerate() {
            let (p, v, acc) = a.eval(t);
            d.q[i] = p;
            d.qd[i] = v;
            d.qdd[i] = acc;
        }
        d
    }
}

/// Unmodeled arm friction `Δ2(q̇)` of Section IV:
/// `Δ2_i = scale · gain_i · sgn(θ̇_i) · (offset_i + exp(−|θ̇_i|))` [N·m].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmFriction {
    /// Overall factor (paper: 5); finite, ≥ 0. 0 disables friction.
    pub scale: f64,
    /// Per-joint factor (paper: 0.5, 0.3, 0.2); finite, ≥ 0.
    pub gain: [f64; 3],
    /// Per-joint Coulomb offset (paper: 0.5, 0.3, 0.2); finite, ≥ 0.
    pub offset: [f64; 3],
    /// Viscous friction `b_i θ̇_i` added to `Δ2` [N·m·s/rad] (default 0, the
    /// paper has none); finite, 0..=1e3.
    #[serde(default)]
    pub viscous: [f64; 3],
}

impl ArmFriction {
    /// Section IV.
    pub const fn paper() -> Self {
        Self {
            scale: 5.0,
            gain: [0.5, 0.3, 0.2],
            offset: [0.5, 0.3, 0.2],
            viscous: [0.0; 3],
        }
    }

    /// No friction.
    pub const fn none() -> Self {
        Self {
            scale: 0.0,
            gain: [0.0; 3],
            offset: [0.0; 3],
            viscous: [0.0; 3],
        }
    }

    /// `Δ2(θ̇)` [N·m] (plus the viscous term `b_i θ̇_i`); `sgn(0) = 0`.
    #[inline]
    pub fn torque(&self, arm_rates: &[f64; 3]) -> [f64; 3] {
        core::array::from_fn(|i| {
            let w = arm_rates[i];
            let sgn = if w > 0.0 {
                1.0
            } else if w < 0.0 {
                -1.0
            } else {
                0.0
            };
            self.scale * self.gain[i] * sgn * (self.offset[i] + (-w.abs()).exp())
                + self.viscous[i] * w
        })
    }
}

/// External arm disturbance `d2(t) = amplitude · sin(omega·t + phase)` [N·m].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Per-joint amplitude [N·m] (paper: 3, 2, 1); finite.
    pub amplitude: [f64; 3],
    /// Angular frequency [rad/s] (paper: 1); finite.
    pub omega: f64,
    /// Phase [rad] (default 0); finite.
    #[serde(default)]
    pub phase: f64,
}

impl Disturbance {
    /// Section IV: `[3, 2, 1] sin t`.
    pub const fn paper() -> Self {
        Self {
            amplitude: [3.0, 2.0, 1.0],
            omega: 1.0,
            phase: 0.0,
        }
    }

    /// No disturbance.
    pub const fn none() -> Self {
        Self {
            amplitude: [0.0; 3],
            omega: 0.0,
            phase: 0.0,
        }
    }

    /// `d2(t)` [N·m].
    #[inline]
    pub fn torque(&self, t: f64) -> [f64; 3] {
        let s = (self.omega * t + self.phase).sin();
        [
            self.amplitude[0] * s,
            self.amplitude[1] * s,
            self.amplitude[2] * s,
        ]
    }
}

/// Robot parameters in a scenario: a preset name (`"nominal"`, `"actual"`)
/// or a full table.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ParamsSpec {
    /// `"nominal"` (TABLE I NV) or `"actual"` (TABLE I AV).
    Preset(String),
    /// A full parameter table.
    Table(Box<RobotParams>),
}

/// Words for a TOML value's kind in errors (never a Rust type).
fn toml_kind(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) | toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true/false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

impl<'de> Deserialize<'de> for ParamsSpec {
    /// A preset name or a full table; errors in words (no Rust type).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(d)? {
            toml::Value::String(s) => Ok(Self::Preset(s)),
            v @ toml::Value::Table(_) => v
                .try_into::<RobotParams>()
                .map(|p| Self::Table(Box::new(p)))
                .map_err(|e| D::Error::custom(crate::strict::humanize(&e.to_string()))),
            other => Err(D::Error::custom(format!(
                "must be \"nominal\", \"actual\" or a table of every robot parameter, found {}",
                toml_kind(&other)
            ))),
        }
    }
}

impl<'de> Deserialize<'de> for GainSpec {
    /// A number, a list of numbers or a list of rows; errors in words.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let num = |v: &toml::Value| match v {
            toml::Value::Float(x) => Some(*x),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        };
        let v = toml::Value::deserialize(d)?;
        if let Some(k) = num(&v) {
            return Ok(Self::Scalar(k));
        }
        if let toml::Value::Array(a) = &v {
            if let Some(diag) = a.iter().map(num).collect::<Option<Vec<f64>>>() {
                return Ok(Self::Diagonal(diag));
            }
            let rows = a
                .iter()
                .map(|r| match r {
                    toml::Value::Array(r) => r.iter().map(num).collect::<Option<Vec<f64>>>(),
                    _ => None,
                })
                .collect::<Option<Vec<Vec<f64>>>>();
            if let Some(rows) = rows {
                return Ok(Self::Full(rows));
            }
        }
        let found = match &v {
            toml::Value::String(s) => format!("the string \"{s}\""),
            other => toml_kind(other).to_string(),
        };
        Err(D::Error::custom(format!(
            "must be a number k (the gain k·I), a list [k1, …, kn] (the diagonal) or a \
             matrix [[…], …] of numbers, found {found}"
        )))
    }
}

impl ParamsSpec {
    /// The parameters, validated; `field` names the key in errors.
    pub fn resolve(&self, field: &str) -> Result<RobotParams, ScenarioError> {
        match self {
            Self::Preset(name) => RobotParams::preset(name).ok_or_else(|| {
                ScenarioError::invalid(
                    field,
                    format!("'{name}' is not a preset: use \"nominal\", \"actual\" or a table"),
                )
            }),
            Self::Table(p) => {
                p.validate().map_err(|e| match e {
                    ParamsError::Invalid {
                        field: f,
                        value,
                        expected,
                        ..
                    } => ScenarioError::invalid(
                        &format!("{field}.{f}"),
                        format!("= {value} {expected}"),
                    ),
                    other => ScenarioError::invalid(field, other.to_string()),
                })?;
                Ok(**p)
            }
        }
    }
}

/// A gain matrix in a config file: a scalar `k` (= `k·I`), a diagonal
/// `[k1, …, kn]`, or a full `n×n` matrix `[[…], …]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum GainSpec {
    /// `k·I`.
    Scalar(f64),
    /// `diag(k1, …, kn)`.
    Diagonal(Vec<f64>),
    /// Full matrix, row major.
    Full(Vec<Vec<f64>>),
}

impl GainSpec {
    /// The `N×N` matrix, checked symmetric positive definite; `field` names
    /// the key in errors.
    pub fn to_matrix<const N: usize>(
        &self,
        field: &str,
    ) -> Result<nalgebra::SMatrix<f64, N, N>, ScenarioError> {
        let mut m = nalgebra::SMatrix::<f64, N, N>::zeros();
        match self {
            Self::Scalar(k) => {
                for i in 0..N {
                    m[(i, i)] = *k;
                }
            }
            Self::Diagonal(v) => {
                if v.len() != N {
                    return Err(ScenarioError::invalid(
                        field,
                        format!(
                            "has {} entries; expected {N} (diagonal), a scalar, or {N}×{N}",
                            v.len()
                        ),
                    ));
                }
                for i in 0..N {
                    m[(i, i)] = v[i];
                }
            }
            Self::Full(rows) => {
                if rows.len() != N || rows.iter().any(|r| r.len() != N) {
                    return Err(ScenarioError::invalid(
                        field,
                        format!("must be {N}×{N}, a diagonal of {N}, or a scalar"),
                    ));
                }
                for i in 0..N {
                    for j in 0..N {
                        m[(i, j)] = rows[i][j];
                    }
                }
            }
        }
        if m.iter().any(|v| !v.is_finite()) {
            return Err(ScenarioError::invalid(field, "must be finite".into()));
        }
        if (m - m.transpose()).abs().max() > 1e-12 * (1.0 + m.abs().max()) {
            return Err(ScenarioError::invalid(field, "must be symmetric".into()));
        }
        if m.cholesky().is_none() {
            return Err(ScenarioError::invalid(
                field,
                "must be positive definite".into(),
            ));
        }
        Ok(m)
    }
}

/// Initial state of the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// `q(0)` (paper: `[2, 2, 0.5, 1, 1, 1]`); finite.
    pub q: [f64; 6],
    /// `q̇(0)` (default 0); finite.
    #[serde(default)]
    pub qd: [f64; 6],
    /// Steering angles `η(0)` [rad] (default 0); finite.
    #[serde(default)]
    pub eta: [f64; 3],
}

/// Radial-basis-function network of the compensator (eqs. 17–26).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbfSpec {
    /// Hidden nodes `n` (default 7); 1..=1024.
    #[serde(default = "RbfSpec::default_nodes")]
    pub nodes: usize,
    /// Input normalisation: `z̃ = z / input_scale` for `z = [q2, q̇2, q̈2]`
    /// (default `[3,3,3, 1,1,1, 30,30,30]`, rad, rad/s, rad/s²); finite, > 0.
    #[serde(default = "RbfSpec::default_scale")]
    pub input_scale: [f64; 9],
    /// Centres `c_j` evenly spaced on `[−centre_span, centre_span]` along
    /// every normalised input axis (default 1); finite, ≥ 0.
    #[serde(default = "RbfSpec::default_span")]
    pub centre_span: f64,
    /// Width `σ` of every Gaussian, normalised units (default 1); finite, > 0.
    #[serde(default = "RbfSpec::default_width")]
    pub width: f64,
    /// Learning rate `Λ⁻¹ = gamma·I` (default 3000); finite, > 0.
    #[serde(default = "RbfSpec::default_gamma")]
    pub gamma: f64,
    /// σ-modification leak `Ŵ̇ = … − sigma_mod·Ŵ` [1/s] (default 0 = the paper's law); finite, ≥ 0.
    #[serde(default)]
    pub sigma_mod: f64,
    /// Weight-norm projection radius `‖Ŵ‖_F ≤ w_max` (Assumption 2); 0 = off (default); finite, ≥ 0.
    #[serde(default)]
    pub w_max: f64,
    /// Cut-off of the first-order filter on the `q̈2` difference estimate [Hz] (default 30); finite, > 0.
    #[serde(default = "RbfSpec::default_accel_filter")]
    pub accel_filter_hz: f64,
    /// What the network reads as `z` (default `measured`, the paper's
    /// `[q2, q̇2, q̈2]`; `desired` reads `[q2d, q̇2d, q̈2d]`, free of sensor noise).
    #[serde(default)]
    pub input: RbfInput,
    /// Where the centres lie (default `diagonal`, the paper-era layout).
    #[serde(default)]
    pub centres: CentreLayout,
    /// Cut-off of a first-order filter on `ė2` in the learning signal
    /// `Bᵀ P x` [Hz]; 0 = off (default, the paper's law); 0 or up to the Nyquist rate.
    #[serde(default)]
    pub error_filter_hz: f64,
    /// Dead zone of the learning law: no adaptation while `‖Bᵀ P x‖ ≤ dead_zone`,
    /// and `γ` scaled by `1 − dead_zone/‖Bᵀ P x‖` above it [rad/s, as `BᵀPx`];
    /// 0 = off (default); finite, 0..=1e6.
    #[serde(default)]
    pub dead_zone: f64,
}

/// The network input `z` (see [`RbfSpec::input`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RbfInput {
    /// `[q2, q̇2, q̈2]` measured, `q̈2` a filtered difference (the paper).
    #[default]
    Measured,
    /// `[q2d, q̇2d, q̈2d]` of the desired trajectory.
    Desired,
}

/// The layout of the RBF centres (see [`RbfSpec::centres`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CentreLayout {
    /// `c_j = v_j · [1, …, 1]`, `v_j` evenly spaced on `[−span, span]`: every
    /// centre on the diagonal, so `φ` sees `z̃` only through `Σ z̃` and `‖z̃‖²`.
    #[default]
    Diagonal,
    /// A Halton sequence (bases 2, 3, 5, … 23) filling the box `[−span, span]⁹`,
    /// so `φ` depends on every input component.
    Halton,
}

impl RbfSpec {
    fn default_nodes() -> usize {
        7
    }
    fn default_scale() -> [f64; 9] {
        [3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 30.0, 30.0, 30.0]
    }
    fn default_span() -> f64 {
        1.0
    }
    fn default_width() -> f64 {
        1.0
    }
    fn default_gamma() -> f64 {
        3000.0
    }
    fn default_accel_filter() -> f64 {
        30.0
    }
}

impl Default for RbfSpec {
    fn default() -> Self {
        Self {
            nodes: Self::default_nodes(),
            input_scale: Self::default_scale(),
            centre_span: Self::default_span(),
            width: Self::default_width(),
            gamma: Self::default_gamma(),
            sigma_mod: 0.0,
            w_max: 0.0,
            accel_filter_hz: Self::default_accel_filter(),
            input: RbfInput::Measured,
            centres: CentreLayout::Diagonal,
            error_filter_hz: 0.0,
            dead_zone: 0.0,
        }
    }
}

/// Which arm law the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Adaptive hybrid controller: CTC + RBFNN compensation (eq. 16).
    #[default]
    Ahc,
    /// Computed-torque baseline (eq. 14), no compensation.
    Ctc,
    /// Time-delay estimation control:
    /// `τ = M̄ (q̈2d + kd2 ė2 + kp2 e2) + τ(t−L) − M̄ q̈2(t−L)`.
    Tde,
}

impl ControllerKind {
    /// Every kind, in report order.
    pub const ALL: [Self; 3] = [Self::Ctc, Self::Tde, Self::Ahc];

    /// `"ahc"`, `"ctc"` or `"tde"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ahc => "ahc",
            Self::Ctc => "ctc",
            Self::Tde => "tde",
        }
    }

    /// Every kind's name, sorted, joined by `sep` (`"ahc|ctc|tde"` for
    /// `"|"`): the one list help texts and errors print.
    pub fn names_with(sep: &str) -> String {
        let mut v: Vec<&str> = Self::ALL.iter().map(Self::name).collect();
        v.sort_unstable();
        v.join(sep)
    }

    /// [`ControllerKind::names_with`] `", "`: `"ahc, ctc, tde"`.
    pub fn names() -> String {
        Self::names_with(", ")
    }

    /// Parses `ahc` / `ctc` / `tde`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "ahc" | "AHC" => Some(Self::Ahc),
            "ctc" | "CTC" => Some(Self::Ctc),
            "tde" | "TDE" => Some(Self::Tde),
            _ => None,
        }
    }
}

/// Time-delay estimation control (`--controller tde`), the stronger
/// baseline. `L` is one control period: `τ(t−L)` is the previous command and
/// `q̈2(t−L)` the backward difference of the last two measured `q̇2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TdeSpec {
    /// Constant diagonal inertia estimate `M̄` [kg·m²] (default
    /// `[0.05, 0.05, 0.01]`); finite, 1e-6..=1e3.
    #[serde(default = "TdeSpec::default_mbar")]
    pub mbar: [f64; 3],
    /// Cut-off of a first-order filter on the `q̈2(t−L)` difference [Hz];
    /// 0 = off (default, the plain law); 0 or up to the Nyquist rate.
    #[serde(default)]
    pub accel_filter_hz: f64,
}

impl TdeSpec {
    fn default_mbar() -> [f64; 3] {
        [0.05, 0.05, 0.01]
    }
}

impl Default for TdeSpec {
    fn default() -> Self {
        Self {
            mbar: Self::default_mbar(),
            accel_filter_hz: 0.0,
        }
    }
}

/// Controller section: gains of Section III and options beyond the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// The controller's model parameters (default `"nominal"`, TABLE I NV).
    #[serde(default = "ControllerSpec::default_model")]
    pub model: ParamsSpec,
    /// `kp1`, platform gain of eq. (10) (paper: 5); 3×3 symmetric positive definite.
    pub kp1: GainSpec,
    /// `kp2`, arm proportional gain of eq. (14) (paper: 19); 3×3 SPD.
    pub kp2: GainSpec,
    /// `kd2`, arm derivative gain of eq. (14) (paper: 8); 3×3 SPD.
    pub kd2: GainSpec,
    /// `Q` of the Riccati equation (31) (paper: 50); 6×6 SPD.
    pub q: GainSpec,
    /// The RBF network.
    #[serde(default)]
    pub rbf: RbfSpec,
    /// The TDE baseline.
    #[serde(default)]
    pub tde: TdeSpec,
    /// Arm torque limit `|τ_i| ≤ torque_limit_i` [N·m]; 0 = off (default); finite, ≥ 0.
    #[serde(default)]
    pub torque_limit: [f64; 3],
    /// Wheel-rate limit: `u1` scaled down uniformly so `max |ζ̇_i| ≤ wheel_rate_limit` [rad/s];
    /// 0 = off (default); finite, ≥ 0.
    #[serde(default)]
    pub wheel_rate_limit: f64,
}

impl ControllerSpec {
    fn default_model() -> ParamsSpec {
        ParamsSpec::Preset("nominal".into())
    }

    /// Section IV gains.
    pub fn paper() -> Self {
        Self {
            model: Self::default_model(),
            kp1: GainSpec::Scalar(5.0),
            kp2: GainSpec::Scalar(19.0),
            kd2: GainSpec::Scalar(8.0),
            q: GainSpec::Scalar(50.0),
            rbf: RbfSpec::default(),
            tde: TdeSpec::default(),
            torque_limit: [0.0; 3],
            wheel_rate_limit: 0.0,
        }
    }
}

/// How the simulated platform follows the wheel-rate command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ServoModel {
    /// The platform rate jumps to `J0⁺ u1` when a command arrives (ideal
    /// kinematic platform; the arm receives the matching impulse).
    Ideal,
    /// The platform rate follows `J0⁺ u1` through a first-order lag of
    /// bandwidth `servo_bandwidth_hz` per axis.
    FirstOrder,
}

/// How the simulator integrates the arm's Coulomb friction `sgn(θ̇)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CoulombScheme {
    /// Stick–slip modes with event location (Filippov): each joint slips on
    /// one smooth branch of `Δ2` or sticks with the holding torque; a step
    /// in which a rate crosses zero or a holding torque reaches breakaway is
    /// retaken to that instant and the mode switched, so every step is
    /// smooth and RK4 stays fourth order.
    #[default]
    Events,
    /// `sgn(θ̇)` evaluated at every RK4 stage (the former scheme; first
    /// order across each switch). Kept for comparison.
    FixedStep,
}

/// How the simulated drives report joint and wheel rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RateSensing {
    /// The true rate plus Gaussian noise (`arm_rate_noise`, `wheel_rate_noise`;
    /// default 0 = exact rates).
    #[default]
    Ideal,
    /// The backward difference of the last two reported (quantised) positions
    /// over one period, as a drive computes it.
    Difference,
}

/// The simulated robot's sensors (`[plant.sensors]`). The defaults are ideal
/// sensors (the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Arm joint encoders [counts/rev]: positions reported as multiples of
    /// `2π/arm_counts_per_rev`; 0 = exact (default); 0 or 4..=2^40.
    #[serde(default)]
    pub arm_counts_per_rev: u64,
    /// Wheel (rolling and steering) encoders [counts/rev]; 0 = exact
    /// (default); 0 or 4..=2^40.
    #[serde(default)]
    pub wheel_counts_per_rev: u64,
    /// How joint and wheel rates are obtained (default `ideal`).
    #[serde(default)]
    pub rate: RateSensing,
    /// Standard deviation of the noise on arm rates when `rate = "ideal"`
    /// [rad/s] (default 0); finite, 0..=1e3.
    #[serde(default)]
    pub arm_rate_noise: f64,
    /// Standard deviation of the noise on wheel rates when `rate = "ideal"`
    /// [rad/s] (default 0); finite, 0..=1e3.
    #[serde(default)]
    pub wheel_rate_noise: f64,
    /// Standard deviation of the platform pose measurement noise on
    /// `[x, y, θb]` [m, m, rad] (default 0); finite, 0..=1.
    #[serde(default)]
    pub pose_noise: [f64; 3],
    /// Standard deviation of the noise on the platform rates `[ẋ, ẏ, θ̇b]`
    /// [m/s, m/s, rad/s] (default 0); finite, 0..=10.
    #[serde(default)]
    pub platform_rate_noise: [f64; 3],
    /// Measurement delay [periods]: each state reports the robot as it was
    /// this many periods earlier (default 0); 0..=16.
    #[serde(default)]
    pub delay_periods: usize,
    /// Seed of the noise generator (default 1); any u64.
    #[serde(default = "SensorSpec::default_seed")]
    pub seed: u64,
}

impl SensorSpec {
    /// Longest delay in periods (sensors and actuators).
    pub const MAX_DELAY: usize = 16;

    fn default_seed() -> u64 {
        1
    }

    /// Ideal sensors (the paper).
    pub const fn ideal() -> Self {
        Self {
            arm_counts_per_rev: 0,
            wheel_counts_per_rev: 0,
            rate: RateSensing::Ideal,
            arm_rate_noise: 0.0,
            wheel_rate_noise: 0.0,
            pose_noise: [0.0; 3],
            platform_rate_noise: [0.0; 3],
            delay_periods: 0,
            seed: 1,
        }
    }
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self::ideal()
    }
}

/// The simulated robot's actuators (`[plant.actuators]`). The defaults are
/// ideal actuators (the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSpec {
    /// Actuation delay [periods]: a command acts this many periods after it
    /// is received (default 0); 0..=16.
    #[serde(default)]
    pub delay_periods: usize,
    /// Arm torque saturation `|τ_i| ≤ arm_torque_limit_i` [N·m]; 0 = none
    /// (default); finite, 0..=1e6.
    #[serde(default)]
    pub arm_torque_limit: [f64; 3],
    /// Wheel-rate saturation, each wheel servo clamps its command to
    /// `±wheel_rate_limit` [rad/s]; 0 = none (default); finite, 0..=1e6.
    #[serde(default)]
    pub wheel_rate_limit: f64,
}

impl ActuatorSpec {
    /// Ideal actuators (the paper).
    pub const fn ideal() -> Self {
        Self {
            delay_periods: 0,
            arm_torque_limit: [0.0; 3],
            wheel_rate_limit: 0.0,
        }
    }
}

impl Default for ActuatorSpec {
    fn default() -> Self {
        Self::ideal()
    }
}

/// Plant section: the simulated actual robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Parameters of the simulated robot (default `"actual"`, TABLE I AV).
    #[serde(default = "PlantSpec::default_params")]
    pub params: ParamsSpec,
    /// Unmodeled friction `Δ2`.
    pub friction: ArmFriction,
    /// External disturbance `d2`.
    pub disturbance: Disturbance,
    /// Platform servo model (default `first_order`).
    #[serde(default = "PlantSpec::default_servo")]
    pub servo: ServoModel,
    /// Bandwidth of the first-order platform servo [Hz] (default 20); finite, 0.1..=1000.
    #[serde(default = "PlantSpec::default_bandwidth")]
    pub servo_bandwidth_hz: f64,
    /// RK4 steps within each command hold (default 1, i.e. one 1 ms step at
    /// 1 kHz; the accuracy tests compare it with 64 and 256); 1..=1000.
    #[serde(default = "PlantSpec::default_substeps")]
    pub substeps: usize,
    /// Integration of the Coulomb term: `"events"` (default, stick–slip
    /// event location) or `"fixed_step"` (the former scheme).
    #[serde(default)]
    pub coulomb: CoulombScheme,
    /// Sensor models (default ideal).
    #[serde(default)]
    pub sensors: SensorSpec,
    /// Actuator models (default ideal).
    #[serde(default)]
    pub actuators: ActuatorSpec,
}

impl PlantSpec {
    fn default_params() -> ParamsSpec {
        ParamsSpec::Preset("actual".into())
    }
    fn default_servo() -> ServoModel {
        ServoModel::FirstOrder
    }
    fn default_bandwidth() -> f64 {
        20.0
    }
    fn default_substeps() -> usize {
        1
    }

    /// Section IV plant.
    pub fn paper() -> Self {
        Self {
            params: Self::default_params(),
            friction: ArmFriction::paper(),
            disturbance: Disturbance::paper(),
            servo: Self::default_servo(),
            servo_bandwidth_hz: Self::default_bandwidth(),
            substeps: Self::default_substeps(),
            coulomb: CoulombScheme::Events,
            sensors: SensorSpec::ideal(),
            actuators: ActuatorSpec::ideal(),
        }
    }
}

/// A complete scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name used in reports.
    pub name: String,
    /// Control period [s] (default 0.001); finite, 1e-5..=0.1.
    #[serde(default = "Scenario::default_period")]
    pub period_s: f64,
    /// Default run length [s] (default 30); finite, > 0.
    #[serde(default = "Scenario::default_duration")]
    pub duration_s: f64,
    /// Start of the window for the tracking statistics [s] (default 10); finite, ≥ 0.
    #[serde(default = "Scenario::default_settle")]
    pub settle_s: f64,
    /// Initial state of the plant.
    pub initial: InitialState,
    /// Desired trajectory.
    pub trajectory: Trajectory,
    /// Controller gains and options.
    pub controller: ControllerSpec,
    /// The simulated robot.
    pub plant: PlantSpec,
}

impl Scenario {
    fn default_period() -> f64 {
        0.001
    }
    fn default_duration() -> f64 {
        30.0
    }
    fn default_settle() -> f64 {
        10.0
    }

    /// Section IV exactly (`config/paper.toml` is the same, checked by a test).
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            period_s: Self::default_period(),
            duration_s: Self::default_duration(),
            settle_s: Self::default_settle(),
            initial: InitialState {
                q: [2.0, 2.0, 0.5, 1.0, 1.0, 1.0],
                qd: [0.0; 6],
                eta: [0.0; 3],
            },
            trajectory: Trajectory::paper(),
            controller: ControllerSpec::paper(),
            plant: PlantSpec::paper(),
        }
    }

    /// `paper` (built in) or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if name_or_path == "paper" {
            return Ok(Self::paper());
        }
        Self::from_toml_file(Path::new(name_or_path))
    }

    /// Loads and validates a scenario file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::new(&origin, "", format!("cannot read: {e}")))?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    ///
    /// Every field must be written unless the file says `defaults = true`
    /// ([`crate::strict`]: the check walks the serialised
    /// [`Scenario::paper`], so every field of the structure is covered).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        Self::parse(text, origin, true)
    }

    /// [`Scenario::from_toml_str`] as if the text said `defaults = true`:
    /// for a scenario written by omm itself (a record's metadata, written
    /// complete by the omm of its day), whose newer fields take their defaults.
    pub fn from_recorded_toml(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        Self::parse(text, origin, false)
    }

    fn parse(text: &str, origin: &str, strict: bool) -> Result<Self, ScenarioError> {
        let parse_err = |e: &dyn fmt::Display| {
            ScenarioError::new(origin, "", crate::strict::humanize(&e.to_string()))
        };
        let mut table: toml::Table = text.parse().map_err(|e| parse_err(&e))?;
        let defaults = crate::strict::take_defaults(&mut table)
            .map_err(|m| ScenarioError::new(origin, crate::strict::DEFAULTS_KEY, m))?;
        if strict && !defaults {
            let reference = toml::Table::try_from(Self::paper()).map_err(|e| parse_err(&e))?;
            if let Some(m) = crate::strict::first_missing(&table, &reference, &[]) {
                return Err(ScenarioError::new(origin, &m.path, m.to_string()));
            }
        }
        let text = crate::strict::without_defaults_line(text);
        let s: Self = toml::from_str(&text).map_err(|e| {
            // A field without a default, left out of a `defaults = true`
            // file: named by its path, not by the file's first line.
            let reference = toml::Table::try_from(Self::paper()).ok();
            match crate::strict::missing_without_default(&e.to_string(), &table, reference.as_ref())
            {
                Some(m) => ScenarioError::new(origin, &m.path, m.to_string()),
                None => parse_err(&e),
            }
        })?;
        s.validate().map_err(|e| e.with_origin(origin))?;
        Ok(s)
    }

    /// Checks every field; the error names it and its valid range.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let finite = |field: &str, v: f64| -> Result<(), ScenarioError> {
            if v.is_finite() {
                Ok(())
            } else {
                Err(ScenarioError::invalid(
                    field,
                    format!("= {v} must be finite"),
                ))
            }
        };
        let range = |field: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(ScenarioError::invalid(
                    field,
                    format!("= {v} must be in [{lo}, {hi}] {unit}"),
                ))
            }
        };
        range("period_s", self.period_s, 1e-5, 0.1, "s")?;
        range("duration_s", self.duration_s, 1e-3, 1e7, "s")?;
        range("settle_s", self.settle_s, 0.0, 1e7, "s")?;
        for (i, v) in self.initial.q.iter().enumerate() {
            finite(&format!("initial.q[{i}]"), *v)?;
        }
        for (i, v) in self.initial.qd.iter().enumerate() {
            finite(&format!("initial.qd[{i}]"), *v)?;
        }
        for (i, v) in self.initial.eta.iter().enumerate() {
            finite(&format!("initial.eta[{i}]"), *v)?;
        }
        let names = ["x", "y", "theta_b", "theta1", "theta2", "theta3"];
        for (name, a) in names.iter().zip(self.trajectory.axes()) {
            finite(&format!("trajectory.{name}.amplitude"), a.amplitude)?;
            finite(&format!("trajectory.{name}.omega"), a.omega)?;
            finite(&format!("trajectory.{name}.phase"), a.phase)?;
            finite(&format!("trajectory.{name}.offset"), a.offset)?;
        }
        let c = &self.controller;
        c.model.resolve("controller.model")?;
        c.kp1.to_matrix::<3>("controller.kp1")?;
        c.kp2.to_matrix::<3>("controller.kp2")?;
        c.kd2.to_matrix::<3>("controller.kd2")?;
        c.q.to_matrix::<6>("controller.q")?;
        let r = &c.rbf;
        if r.nodes == 0 || r.nodes > 1024 {
            return Err(ScenarioError::invalid(
                "controller.rbf.nodes",
                format!("= {} must be in [1, 1024]", r.nodes),
            ));
        }
        for (i, v) in r.input_scale.iter().enumerate() {
            range(
                &format!("controller.rbf.input_scale[{i}]"),
                *v,
                1e-9,
                1e9,
                "",
            )?;
        }
        range("controller.rbf.centre_span", r.centre_span, 0.0, 1e6, "")?;
        range("controller.rbf.width", r.width, 1e-6, 1e6, "")?;
        range("controller.rbf.gamma", r.gamma, 1e-12, 1e9, "")?;
        // The Euler step of the leak multiplies Ŵ by 1 − σ·dt each period:
        // beyond 1/period_s it would flip the weights' sign every step.
        range(
            "controller.rbf.sigma_mod",
            r.sigma_mod,
            0.0,
            1.0 / self.period_s,
            "1/s (up to 1/period_s, where the leak factor 1 − σ·dt reaches 0)",
        )?;
        range("controller.rbf.w_max", r.w_max, 0.0, 1e12, "")?;
        range(
            "controller.rbf.accel_filter_hz",
            r.accel_filter_hz,
            1e-3,
            0.5 / self.period_s,
            "Hz (up to the Nyquist rate 1/(2·period_s))",
        )?;
        let nyquist = 0.5 / self.period_s;
        let optional_hz = |field: &str, v: f64| {
            if v == 0.0 || (1e-3..=nyquist).contains(&v) {
                Ok(())
            } else {
                Err(ScenarioError::invalid(
                    field,
                    format!("= {v} must be 0 (off) or in [0.001, {nyquist}] Hz (the Nyquist rate 1/(2·period_s))"),
                ))
            }
        };
        optional_hz("controller.rbf.error_filter_hz", r.error_filter_hz)?;
        range("controller.rbf.dead_zone", r.dead_zone, 0.0, 1e6, "rad/s")?;
        for (i, v) in c.tde.mbar.iter().enumerate() {
            range(&format!("controller.tde.mbar[{i}]"), *v, 1e-6, 1e3, "kg·m²")?;
        }
        optional_hz("controller.tde.accel_filter_hz", c.tde.accel_filter_hz)?;
        for (i, v) in c.torque_limit.iter().enumerate() {
            range(
                &format!("controller.torque_limit[{i}]"),
                *v,
                0.0,
                1e9,
                "N·m",
            )?;
        }
        range(
            "controller.wheel_rate_limit",
            c.wheel_rate_limit,
            0.0,
            1e9,
            "rad/s",
        )?;
        let p = &self.plant;
        p.params.resolve("plant.params")?;
        range("plant.friction.scale", p.friction.scale, 0.0, 1e6, "")?;
        for i in 0..3 {
            range(
                &format!("plant.friction.gain[{i}]"),
                p.friction.gain[i],
                0.0,
                1e6,
                "",
            )?;
            range(
                &format!("plant.friction.offset[{i}]"),
                p.friction.offset[i],
                0.0,
                1e6,
                "",
            )?;
            finite(
                &format!("plant.disturbance.amplitude[{i}]"),
                p.disturbance.amplitude[i],
            )?;
        }
        finite("plant.disturbance.omega", p.disturbance.omega)?;
        finite("plant.disturbance.phase", p.disturbance.phase)?;
        range(
            "plant.servo_bandwidth_hz",
            p.servo_bandwidth_hz,
            0.1,
            1000.0,
            "Hz",
        )?;
        for (i, v) in p.friction.viscous.iter().enumerate() {
            range(
                &format!("plant.friction.viscous[{i}]"),
                *v,
                0.0,
                1e3,
                "N·m·s/rad",
            )?;
        }
        let se = &p.sensors;
        let counts = |field: &str, v: u64| {
            if v == 0 || (4..=1u64 << 40).contains(&v) {
                Ok(())
            } else {
                Err(ScenarioError::invalid(
                    field,
                    format!("= {v} must be 0 (exact) or in [4, 2^40] counts/rev"),
                ))
            }
        };
        counts("plant.sensors.arm_counts_per_rev", se.arm_counts_per_rev)?;
        counts(
            "plant.sensors.wheel_counts_per_rev",
            se.wheel_counts_per_rev,
        )?;
        range(
            "plant.sensors.arm_rate_noise",
            se.arm_rate_noise,
            0.0,
            1e3,
            "rad/s",
        )?;
        range(
            "plant.sensors.wheel_rate_noise",
            se.wheel_rate_noise,
            0.0,
            1e3,
            "rad/s",
        )?;
        for i in 0..3 {
            range(
                &format!("plant.sensors.pose_noise[{i}]"),
                se.pose_noise[i],
                0.0,
                1.0,
                "m or rad",
            )?;
            range(
                &format!("plant.sensors.platform_rate_noise[{i}]"),
                se.platform_rate_noise[i],
                0.0,
                10.0,
                "m/s or rad/s",
            )?;
        }
        let max_delay = SensorSpec::MAX_DELAY;
        if se.delay_periods > max_delay {
            return Err(ScenarioError::invalid(
                "plant.sensors.delay_periods",
                format!("= {} must be in [0, {max_delay}] periods", se.delay_periods),
            ));
        }
        let a = &p.actuators;
        if a.delay_periods > max_delay {
            return Err(ScenarioError::invalid(
                "plant.actuators.delay_periods",
                format!("= {} must be in [0, {max_delay}] periods", a.delay_periods),
            ));
        }
        for (i, v) in a.arm_torque_limit.iter().enumerate() {
            range(
                &format!("plant.actuators.arm_torque_limit[{i}]"),
                *v,
                0.0,
                1e6,
                "N·m",
            )?;
        }
        range(
            "plant.actuators.wheel_rate_limit",
            a.wheel_rate_limit,
            0.0,
            1e6,
            "rad/s",
        )?;
        if p.substeps == 0 || p.substeps > 1000 {
            return Err(ScenarioError::invalid(
                "plant.substeps",
                format!("= {} must be in [1, 1000]", p.substeps),
            ));
        }
        Ok(())
    }
}

/// A scenario that could not be loaded: where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// File name (empty when built in code).
    pub origin: String,
    /// Dotted field path (empty for parse and I/O errors).
    pub field: String,
    /// What is wrong and the valid range.
    pub message: String,
}

impl ScenarioError {
    fn new(origin: &str, field: &str, message: String) -> Self {
        Self {
            origin: origin.into(),
            field: field.into(),
            message,
        }
    }

    /// An invalid field.
    pub fn invalid(field: &str, message: String) -> Self {
        Self::new("", field, message)
    }

    /// The same error attributed to `origin`.
    pub fn with_origin(mut self, origin: &str) -> Self {
        self.origin = origin.into();
        self
    }
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.origin.is_empty() {
            write!(f, "{}: ", self.origin)?;
        }
        if !self.field.is_empty() {
            write!(f, "{} ", self.field)?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_derivatives_match_finite_differences() {
        let tr = Trajectory::paper();
        let h = 1e-5;
        for t in [0.0, 1.3, 17.0, 55.5] {
            let d = tr.eval(t);
            let (p, m) = (tr.eval(t + h), tr.eval(t - h));
            for i in 0..6 {
                assert!(((p.q[i] - m.q[i]) / (2.0 * h) - d.qd[i]).abs() < 1e-6);
                assert!(((p.qd[i] - m.qd[i]) / (2.0 * h) - d.qdd[i]).abs() < 1e-6);
            }
        }
        // y_d = 8 cos(0.05 t).
        let d = tr.eval(3.0);
        assert!((d.q[1] - 8.0 * (0.05f64 * 3.0).cos()).abs() < 1e-12);
        assert!((d.q[3] - 3.0 * (0.3f64).sin()).abs() < 1e-12);
    }

    #[test]
    fn friction_and_disturbance_are_section_iv() {
        let f = ArmFriction::paper();
        let tq = f.torque(&[1.0, -2.0, 0.0]);
        assert!((tq[0] - 5.0 * 0.5 * (0.5 + (-1.0f64).exp())).abs() < 1e-12);
        assert!((tq[1] + 5.0 * 0.3 * (0.3 + (-2.0f64).exp())).abs() < 1e-12);
        assert_eq!(tq[2], 0.0);
        let d = Disturbance::paper().torque(0.5);
        assert!((d[0] - 3.0 * 0.5f64.sin()).abs() < 1e-12);
        assert!((d[2] - 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn gain_specs_accept_scalar_diagonal_full_and_reject_bad_ones() {
        let m = GainSpec::Scalar(5.0).to_matrix::<3>("kp1").unwrap();
        assert_eq!(m, nalgebra::Matrix3::identity() * 5.0);
        let m = GainSpec::Diagonal(vec![1.0, 2.0, 3.0])
            .to_matrix::<3>("kp1")
            .unwrap();
        assert_eq!(m[(2, 2)], 3.0);
        let full = GainSpec::Full(vec![
            vec![2.0, 1.0, 0.0],
            vec![1.0, 2.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ]);
        assert!(full.to_matrix::<3>("kp1").is_ok());
        let e = GainSpec::Scalar(-1.0)
            .to_matrix::<3>("controller.kp2")
            .unwrap_err();
        assert!(
            e.to_string().contains("controller.kp2") && e.to_string().contains("positive definite")
        );
        let e = GainSpec::Diagonal(vec![1.0, 2.0])
            .to_matrix::<3>("kd2")
            .unwrap_err();
        assert!(e.to_string().contains("expected 3"));
        let asym = GainSpec::Full(vec![
            vec![2.0, 1.0, 0.0],
            vec![0.0, 2.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ]);
        assert!(asym
            .to_matrix::<3>("x")
            .unwrap_err()
            .to_string()
            .contains("symmetric"));
    }

    #[test]
    fn coulomb_scheme_defaults_to_events_and_bad_values_are_named() {
        let base =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/paper.toml"))
                .unwrap();
        let s = Scenario::from_toml_str(&base, "paper.toml").unwrap();
        assert_eq!(s.plant.coulomb, CoulombScheme::Events);
        let without = base.replace("coulomb = \"events\"", "");
        assert_ne!(without, base, "config/paper.toml names the scheme");
        let e = Scenario::from_toml_str(&without, "x").unwrap_err();
        assert_eq!(e.field, "plant.coulomb", "{e}");
        let s = Scenario::from_toml_str(&format!("defaults = true\n{without}"), "x").unwrap();
        assert_eq!(s.plant.coulomb, CoulombScheme::Events);
        let fixed = base.replace("coulomb = \"events\"", "coulomb = \"fixed_step\"");
        let s = Scenario::from_toml_str(&fixed, "x").unwrap();
        assert_eq!(s.plant.coulomb, CoulombScheme::FixedStep);
        let bad = base.replace("coulomb = \"events\"", "coulomb = \"exact\"");
        let e = Scenario::from_toml_str(&bad, "x").unwrap_err().to_string();
        assert!(
            e.contains("coulomb") && e.contains("events") && e.contains("fixed_step"),
            "{e}"
        );
    }

    #[test]
    fn paper_scenario_validates_and_bad_fields_are_named() {
        Scenario::paper().validate().unwrap();
        let mut s = Scenario::paper();
        s.plant.substeps = 0;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant.substeps"));
        let mut s = Scenario::paper();
        s.controller.rbf.width = -1.0;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("controller.rbf.width"));
        let mut s = Scenario::paper();
        s.plant.params = ParamsSpec::Preset("heavy".into());
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant.params"));
        // σ-modification is bounded by the period: 1 − σ·dt must stay ≥ 0.
        let mut s = Scenario::paper();
        s.controller.rbf.sigma_mod = 1001.0;
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("controller.rbf.sigma_mod") && e.contains("1/period_s"),
            "{e}"
        );
        s.controller.rbf.sigma_mod = 1000.0;
        s.validate().unwrap();
        s.period_s = 0.01;
        s.controller.rbf.accel_filter_hz = 10.0;
        s.controller.rbf.sigma_mod = 101.0;
        assert!(s.validate().is_err());
        // Sensor and actuator fields are checked with their ranges.
        let mut s = Scenario::paper();
        s.plant.sensors.arm_counts_per_rev = 2;
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("plant.sensors.arm_counts_per_rev") && e.contains("[4, 2^40]"),
            "{e}"
        );
        let mut s = Scenario::paper();
        s.plant.actuators.delay_periods = 17;
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("plant.actuators.delay_periods") && e.contains("[0, 16]"),
            "{e}"
        );
        let mut s = Scenario::paper();
        s.plant.actuators.arm_torque_limit[1] = -1.0;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("arm_torque_limit[1]"));
        let mut s = Scenario::paper();
        s.controller.tde.mbar[2] = 0.0;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("controller.tde.mbar[2]"));
        let text = toml::to_string(&Scenario::paper()).unwrap();
        let back = Scenario::from_toml_str(&text, "s.toml").unwrap();
        assert_eq!(back, Scenario::paper());
        let e = Scenario::from_toml_str(
            &text.replace("period_s = 0.001", "period_s = -1.0"),
            "s.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("s.toml: period_s"), "{e}");
    }
}

#[cfg(test)]
mod file_tests {
    use super::*;

    fn paper_table() -> toml::Table {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper.toml");
        std::fs::read_to_string(path).unwrap().parse().unwrap()
    }

    /// Every dotted path of a table's leaves and sub-tables.
    fn paths(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            let p = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            out.push(p.clone());
            if let toml::Value::Table(sub) = v {
                paths(sub, &p, out);
            }
        }
    }

    fn remove(t: &mut toml::Table, path: &str) {
        let (head, last) = path.rsplit_once('.').unwrap_or(("", path));
        let mut cur = t;
        for k in head.split('.').filter(|k| !k.is_empty()) {
            cur = cur.get_mut(k).unwrap().as_table_mut().unwrap();
        }
        cur.remove(last).unwrap();
    }

    #[test]
    fn every_field_removed_from_the_paper_scenario_is_named() {
        let full = paper_table();
        let mut all = Vec::new();
        paths(&full, "", &mut all);
        assert!(all.len() > 60, "{} fields", all.len());
        for p in &all {
            let mut t = full.clone();
            remove(&mut t, p);
            let text = toml::to_string(&t).unwrap();
            let e = Scenario::from_toml_str(&text, "cut.toml").unwrap_err();
            assert_eq!(&e.field, p, "{e}");
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("cut.toml: {p} is missing: expected ")),
                "{msg}"
            );
            // With `defaults = true` the same file loads, or (a field
            // without a default) the error still names the field.
            match Scenario::from_toml_str(&format!("defaults = true\n{text}"), "cut.toml") {
                Ok(_) => {}
                Err(e) => assert!(
                    e.field == *p || e.field.starts_with(&format!("{p}.")),
                    "{p}: {e}"
                ),
            }
        }
    }

    #[test]
    fn a_missing_name_is_named_and_bad_values_name_no_rust_type() {
        let mut t = paper_table();
        t.remove("name");
        let text = format!("# a comment on line 1\n{}", toml::to_string(&t).unwrap());
        let e = Scenario::from_toml_str(&text, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("s.toml: name is missing: expected a string, e.g. `name = \"paper\"`"),
            "{e}"
        );
        assert!(!e.contains("line 1"), "{e}");
        let full = toml::to_string(&paper_table()).unwrap();
        for (from, to, field) in [
            ("kp1 = 5.0", "kp1 = \"five\"", "kp1"),
            ("period_s = 0.001", "period_s = \"fast\"", "period_s"),
            ("nodes = 7", "nodes = 7.5", "nodes"),
            ("params = \"actual\"", "params = 3", "params"),
        ] {
            let bad = full.replacen(from, to, 1);
            assert_ne!(bad, full, "{from}");
            let e = Scenario::from_toml_str(&bad, "s.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(field) && e.contains("s.toml"), "{e}");
            for rust in [
                "GainSpec",
                "ParamsSpec",
                "untagged",
                "enum",
                "f64",
                "usize",
                "struct",
            ] {
                assert!(!e.contains(rust), "names a Rust type ({rust}): {e}");
            }
        }
    }

    #[test]
    fn config_realistic_toml_loads_and_keeps_the_paper_ideal_sensors_elsewhere() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/realistic.toml");
        let s = Scenario::from_toml_file(&path).unwrap();
        assert_eq!(s.plant.sensors.rate, RateSensing::Difference);
        assert_eq!(Scenario::paper().plant.sensors, SensorSpec::ideal());
        assert_eq!(Scenario::paper().plant.actuators, ActuatorSpec::ideal());
    }

    #[test]
    fn config_paper_toml_is_the_built_in_paper_scenario() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper.toml");
        let s = Scenario::from_toml_file(&path).unwrap();
        assert_eq!(s, Scenario::paper());
    }
}
