//! `omm ros2 --robot R [--domain NAME] [--ros-domain-id N] [--rate HZ]
//! [--allow-inbound-trajectory]`: runs omm's ROS 2 bridge (docs/ros2.md).
//!
//! The bridge is a ROS 2 node in Python, `examples/ros2/omm_ros2.py`, on the rclpy
//! and Fast DDS wheels from PyPI (`examples/ros2/requirements.txt`), installed into
//! a venv by `.ci/ros2-venv.sh` (`target/ros2-venv`). This command checks
//! the arguments, finds that venv and the script, and replaces itself with
//! the node (signals and the exit status are the node's). No ROS 2 code is
//! linked into `omm`: the ROS 2 stack stays out of the Rust build.

use omm_shared::abi::{validate_robot_name, DEFAULT_ROBOT};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::cli::CliError;

/// Environment variable naming the venv's python (instead of `target/ros2-venv`).
pub const PYTHON_ENV: &str = "OMM_ROS2_PYTHON";
/// The command that makes the venv, for messages.
const SETUP: &str = "bash .ci/ros2-venv.sh";
/// Largest ROS domain id Fast DDS accepts (the RTPS port formula, 0..=232).
const MAX_ROS_DOMAIN_ID: u32 = 232;

/// `omm ros2` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Robot name: reads omm/<NAME>/{state,status}; ROS topics /omm/<NAME>/….
    #[arg(long, value_name = "NAME", default_value = DEFAULT_ROBOT)]
    robot: String,
    /// iceoryx2 domain (file prefix) of the robot [default: OMM_IOX_PREFIX, else iceoryx2's].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// ROS 2 domain id (sets ROS_DOMAIN_ID for the node) [default: ROS_DOMAIN_ID, else 0].
    #[arg(long, value_name = "N")]
    ros_domain_id: Option<u32>,
    /// /joint_states rate [Hz], 1..=1000.
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
    rate: f64,
    /// Accept trajectory_msgs/JointTrajectory on /omm/<robot>/joint_trajectory and
    /// forward it to the controller (off: the bridge is read-only).
    #[arg(long)]
    allow_inbound_trajectory: bool,
    /// Fill JointState.effort with the commanded arm torque. Subscribes to
    /// omm/<robot>/command, which makes the controller's loop allocate when the
    /// bridge attaches and leaves (docs/ros2.md).
    #[arg(long)]
    effort: bool,
    /// The 12 joint names, comma-separated: x, y, θb, θ1, θ2, θ3, then the wheel drives
    /// φ1, η1, φ2, η2, φ3, η3 [default: x,y,theta_b,theta1,theta2,theta3,wheel1_roll,…].
    #[arg(long, value_name = "NAMES")]
    joint_names: Option<String>,
    /// Stop after S seconds [default: until SIGINT/SIGTERM].
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// The venv's python [default: $OMM_ROS2_PYTHON, else target/ros2-venv/bin/python].
    #[arg(long, value_name = "PATH")]
    python: Option<PathBuf>,
}

/// A usage error: the message on stderr, exit status 2.
fn usage(arg: &str, msg: impl std::fmt::Display) -> Result<ExitCode, CliError> {
    eprintln!("omm ros2: {arg}: {msg}");
    Ok(ExitCode::from(2))
}

/// `target/` of this build: the directory above the one holding `omm`.
fn target_dir() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    Some(exe.parent()?.parent()?.to_path_buf())
}

/// `examples/ros2/omm_ros2.py` of the repository this `omm` was built from.
fn script() -> Option<PathBuf> {
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let beside = target_dir().and_then(|t| t.parent().map(Path::to_path_buf));
    beside
        .into_iter()
        .chain([built_from])
        .map(|root| root.join("examples").join("ros2").join("omm_ros2.py"))
        .find(|p| p.is_file())
}

/// The venv's python: `--python`, `$OMM_ROS2_PYTHON`, `target/ros2-venv/bin/python`.
fn python(given: Option<PathBuf>) -> Result<PathBuf, CliError> {
    if let Some(p) = given.or_else(|| std::env::var_os(PYTHON_ENV).map(PathBuf::from)) {
        return if p.is_file() {
            Ok(p)
        } else {
            Err(CliError::msg(format!(
                "the ROS 2 python {} does not exist; make the venv with `{SETUP} VENV_DIR` (docs/ros2.md)",
                p.display()
            )))
        };
    }
    let venv = target_dir()
        .map(|t| t.join("ros2-venv"))
        .unwrap_or_else(|| PathBuf::from("target/ros2-venv"));
    let p = venv.join("bin").join("python");
    if p.is_file() {
        Ok(p)
    } else {
        Err(CliError::msg(format!(
            "the ROS 2 venv is missing ({} not found): make it with `{SETUP}` in the repository \
             (pip installs rclpy and Fast DDS from PyPI's ROS 2 wheels; docs/ros2.md), \
             or give --python / {PYTHON_ENV}",
            p.display()
        )))
    }
}

/// Runs `omm ros2 …`.
pub fn run(a: Args) -> Result<ExitCode, CliError> {
    use std::os::unix::process::CommandExt;
    if let Err(m) = validate_robot_name(&a.robot) {
        return usage("--robot", m);
    }
    if let Some(d) = &a.domain {
        if let Err(m) = omm_shared::ipc::validate_domain(d) {
            return usage("--domain", m);
        }
    }
    if let Some(id) = a.ros_domain_id {
        if id > MAX_ROS_DOMAIN_ID {
            return usage(
                "--ros-domain-id",
                format!("{id} must be in 0..={MAX_ROS_DOMAIN_ID} (ROS 2 domain ids)"),
            );
        }
    }
    if !(a.rate.is_finite() && (1.0..=1000.0).contains(&a.rate)) {
        return usage("--rate", format!("{} must be in 1..=1000 [Hz]", a.rate));
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return usage("--duration", format!("{d} must be > 0 [s]"));
        }
    }
    let py = python(a.python)?;
    let script = script().ok_or_else(|| {
        CliError::msg(
            "examples/ros2/omm_ros2.py not found beside this omm's target directory \
             nor in the repository it was built from",
        )
    })?;
    let mut c = std::process::Command::new(&py);
    c.arg(&script)
        .args(["--robot", &a.robot, "--rate"])
        .arg(format!("{}", a.rate))
        .env("PYTHONUNBUFFERED", "1");
    if a.allow_inbound_trajectory {
        c.arg("--allow-inbound-trajectory");
    }
    if a.effort {
        c.arg("--effort");
    }
    if let Some(n) = &a.joint_names {
        c.args(["--joint-names", n]);
    }
    if let Some(d) = a.duration {
        c.arg("--duration").arg(format!("{d}"));
    }
    if let Some(d) = &a.domain {
        c.env(omm_shared::ipc::PREFIX_ENV, d);
    }
    if let Some(id) = a.ros_domain_id {
        c.env("ROS_DOMAIN_ID", id.to_string());
    }
    // Replaces this process: signals and the exit status are the node's.
    let e = c.exec();
    Err(CliError::msg(format!("cannot run {}: {e}", py.display())))
}
