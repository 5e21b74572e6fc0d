//! `omm model`: evaluates the unified model of Section II at one state and
//! prints it as one JSON object, for inspection and for cross-checking
//! against other rigid-body tools.

use crate::cli::{load_params, parse_vec, CliError};
use nalgebra::{SMatrix, Vector6};
use omm_shared::kinematics::{steering_angles, wheel_jacobian, wheel_jacobian_pinv};
use omm_shared::{Model, ModelData};
use std::fmt::Write as _;
use std::process::ExitCode;

const AFTER_HELP: &str = "\
Units (SI): q = [x, y] in m, [θb, θ1, θ2, θ3] in rad; qd in m/s and rad/s;
η (steering angles) in rad. Negative values work: --q -1,2,0,0,0,0 or --q=-1,...

Output: one JSON object, matrices as arrays of rows:
  mass_matrix          M(q), 6×6       [kg, kg·m, kg·m²]
  coriolis             C(q, q̇), 6×6    (C q̇ in N and N·m)
  gravity              G(q), 6         (zero: all joint axes are vertical)
  bias                 C(q, q̇) q̇ + G, 6 [N, N·m]
  wheel_jacobian       J0(β, η), 6×3, eq. (2): [ẋ, ẏ, θ̇b] → ζ̇ = [φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3] [rad/s]
  wheel_jacobian_pinv  J0⁺, 3×6, eq. (3)
J0 is evaluated at θb = q[2] and the given η.";

/// Arguments of `omm model`.
#[derive(Debug, clap::Args)]
#[command(after_help = AFTER_HELP)]
pub struct Args {
    /// Robot parameters: `nominal` (TABLE I NV), `actual` (TABLE I AV) or a TOML file.
    #[arg(
        long,
        value_name = "nominal|actual|FILE.toml",
        default_value = "nominal"
    )]
    params: String,
    /// Generalised coordinates x,y [m], θb,θ1,θ2,θ3 [rad] (required).
    #[arg(long, value_name = "x,y,thb,th1,th2,th3", allow_hyphen_values = true)]
    q: Option<String>,
    /// Their rates [m/s, rad/s] (default: 0).
    #[arg(
        long,
        value_name = "xd,yd,thbd,th1d,th2d,th3d",
        allow_hyphen_values = true
    )]
    qd: Option<String>,
    /// Steering angles η1,η2,η3 [rad] for J0 (default: 0).
    #[arg(long, value_name = "e1,e2,e3", allow_hyphen_values = true)]
    eta: Option<String>,
}

/// Evaluates and prints; bad input is a one-line error naming the argument.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let params = load_params("--params", &args.params)?;
    let q_text = args.q.as_deref().ok_or_else(|| {
        CliError::arg(
            "--q",
            "required: 6 comma-separated numbers x,y,thb,th1,th2,th3",
        )
    })?;
    let q: [f64; 6] = parse_vec("--q", q_text)?;
    let qd: [f64; 6] = match &args.qd {
        Some(t) => parse_vec("--qd", t)?,
        None => [0.0; 6],
    };
    let eta: [f64; 3] = match &args.eta {
        Some(t) => parse_vec("--eta", t)?,
        None => [0.0; 3],
    };
    print!("{}", evaluate(&params, &q, &qd, &eta)?);
    Ok(ExitCode::SUCCESS)
}

/// The JSON text (one object, one matrix row per line, trailing newline).
fn evaluate(
    params: &omm_shared::RobotParams,
    q: &[f64; 6],
    qd: &[f64; 6],
    eta: &[f64; 3],
) -> Result<String, CliError> {
    let model = Model::new(params);
    let mut data = ModelData::new();
    let qv = Vector6::from_column_slice(q);
    let qdv = Vector6::from_column_slice(qd);
    model.compute(&qv, &qdv, &mut data);
    // `steering_angles` takes the drive vector ζ = [φ1, η1, φ2, η2, φ3, η3];
    // rolling angles do not enter J0.
    let zeta = [0.0, eta[0], 0.0, eta[1], 0.0, eta[2]];
    let j0 = wheel_jacobian(&params.wheels, q[2], &steering_angles(&zeta));
    let pinv = wheel_jacobian_pinv(&j0)
        .ok_or_else(|| CliError::msg("wheel Jacobian J0 is rank-deficient at this state"))?;

    let all = data.m.iter().chain(data.c.iter()).chain(data.bias.iter());
    if !all
        .chain(j0.iter())
        .chain(pinv.iter())
        .all(|v| v.is_finite())
    {
        return Err(CliError::msg(
            "the model produced non-finite values (are --q/--qd too large?)",
        ));
    }
    let fields: [(&str, String); 6] = [
        ("mass_matrix", matrix(&data.m)),
        ("coriolis", matrix(&data.c)),
        ("gravity", row(data.g.iter())),
        ("bias", row(data.bias.iter())),
        ("wheel_jacobian", matrix(&j0)),
        ("wheel_jacobian_pinv", matrix(&pinv)),
    ];
    let mut out = String::from("{\n");
    for (i, (key, value)) in fields.iter().enumerate() {
        let sep = if i + 1 < fields.len() { "," } else { "" };
        let _ = writeln!(out, "  \"{key}\": {value}{sep}");
    }
    out.push_str("}\n");
    Ok(out)
}

/// `[a,b,c]` with serde_json's number formatting (shortest round-trip).
fn row<'a>(values: impl Iterator<Item = &'a f64>) -> String {
    let v: Vec<f64> = values.copied().collect();
    serde_json::to_string(&v).expect("a Vec<f64> always serialises")
}

/// A matrix as an array of rows, one row per line.
fn matrix<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> String {
    let rows: Vec<String> = m
        .row_iter()
        .map(|r| format!("    {}", row(r.iter())))
        .collect();
    format!("[\n{}\n  ]", rows.join(",\n"))
}
