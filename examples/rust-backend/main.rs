//! A hardware bridge in Rust: the generic bridge runtime of `omm-plant`
//! (`omm_plant::bridge`: timing, ABI v1 over iceoryx2, command staleness,
//! safe state, status bits, round trip) over a new [`Backend`] that talks to
//! motor drivers. This is the whole bridge: everything but the device is
//! reused from `omm-plant`.
//!
//! Built as an example of the `omm-plant` package (so CI compiles it and it
//! cannot rot):
//!
//! ```text
//! cargo build --release -p omm-plant --example rust-backend
//! target/release/examples/rust-backend [--robot NAME] [--duration S] [--out DIR]
//!                                      [--cpu N] [--priority P]
//! ```
//!
//! Run it beside `omm-controller --robot NAME` (realtime mode). As shipped,
//! the "driver" is [`drives::Bus`], a loopback stand-in whose encoders report
//! exactly the set-points (wheels) and a pure inertia (arm), so the example
//! runs end to end on any machine. Replace the bodies of the `drives`
//! functions — every one says what the real call is — with your vendor's
//! API (EtherCAT PDO exchange, SocketCAN frames, ...).
//!
//! Where the driver calls go, per period (the runtime's order):
//!
//! 1. [`Backend::write`]: the judged actuation (a missing, stale, `Hold` or
//!    non-finite command arrives as [`Actuation::SAFE`]) → wheel-rate
//!    set-points to the six wheel servos, torques to the three arm drives.
//! 2. [`Backend::advance`]: nothing on hardware (time passes by itself).
//! 3. [`Backend::read`]: encoders → `q`, `qd`, `wheel`, `wheel_rate`, plus
//!    the drive clock in `sim_time_ns`.
//! 4. [`Backend::status_bits`]: e-stop and drive faults → `STATUS_ESTOP`,
//!    `STATUS_ACTUATOR_FAULT` (the controller then holds).
//!
//! All four run inside the 1 kHz loop: no allocation, no lock, no blocking
//! call longer than a fraction of the period, no logging.

use omm_plant::bridge::{self, Backend, Bridge, BridgeConfig, TimingMode};
use omm_plant::Actuation;
use omm_shared::abi::{PlantState, STATUS_ACTUATOR_FAULT, STATUS_ESTOP};
use omm_shared::ipc::monotonic_ns;
use omm_shared::kinematics::{platform_rates, steering_angles, wheel_jacobian};
use omm_shared::params::{RobotParams, WheelParams};
use omm_shared::rt;
use std::path::PathBuf;
use std::process::ExitCode;

/// Stand-in for a motor-driver API. Replace each body with the real call.
mod drives {
    /// What the drives report each period.
    #[derive(Debug, Clone, Copy, Default)]
    pub struct Encoders {
        /// Drive clock [ns] (e.g. the EtherCAT distributed clock).
        pub time_ns: u64,
        /// Wheel drives `ζ = [φ1, η1, φ2, η2, φ3, η3]` [rad] and their rates.
        pub wheel: [f64; 6],
        pub wheel_rate: [f64; 6],
        /// Arm joints `θ1..θ3` [rad] and their rates.
        pub arm: [f64; 3],
        pub arm_rate: [f64; 3],
        /// E-stop chain open.
        pub estop: bool,
        /// Any drive in fault.
        pub fault: bool,
    }

    /// The bus to the drives (loopback stand-in).
    #[derive(Debug)]
    pub struct Bus {
        t0_ns: u64,
        last_ns: u64,
        enc: Encoders,
        wheel_sp: [f64; 6],
        torque_sp: [f64; 3],
    }

    /// Arm inertia of the loopback stand-in [kg·m²] (any positive value).
    const LOOPBACK_ARM_INERTIA: [f64; 3] = [1.4, 0.6, 0.04];

    impl Bus {
        /// REAL DRIVER: open the interface (e.g. `ethercat::Master::open(0)`,
        /// a SocketCAN socket), configure the PDOs, home or read absolute
        /// encoders, enable the wheel drives in velocity mode and the arm
        /// drives in torque mode with zero set-points. Slow work belongs
        /// here, before the loop.
        pub fn open(_interface: &str, initial_arm: [f64; 3]) -> Result<Self, String> {
            let now = super::monotonic_ns();
            Ok(Self {
                t0_ns: now,
                last_ns: now,
                enc: Encoders {
                    arm: initial_arm,
                    ..Encoders::default()
                },
                wheel_sp: [0.0; 6],
                torque_sp: [0.0; 3],
            })
        }

        /// REAL DRIVER: write the set-points into the output PDOs / CAN
        /// frames and trigger the cyclic exchange. Non-blocking.
        pub fn write_setpoints(&mut self, wheel_rate: &[f64; 6], torque: &[f64; 3]) {
            self.wheel_sp = *wheel_rate;
            self.torque_sp = *torque;
        }

        /// REAL DRIVER: copy the input PDOs (encoder counts → rad, rad/s via
        /// the gear ratios) and the status words. Non-blocking: the newest
        /// values of the last cyclic exchange.
        pub fn read_encoders(&mut self) -> Encoders {
            // Loopback: ideal wheel servos, arm as a pure inertia.
            let now = super::monotonic_ns();
            let dt = (now - self.last_ns) as f64 * 1e-9;
            self.last_ns = now;
            for i in 0..6 {
                self.enc.wheel[i] += 0.5 * (self.enc.wheel_rate[i] + self.wheel_sp[i]) * dt;
                self.enc.wheel_rate[i] = self.wheel_sp[i];
            }
            for i in 0..3 {
                let acc = self.torque_sp[i] / LOOPBACK_ARM_INERTIA[i];
                self.enc.arm[i] += (self.enc.arm_rate[i] + 0.5 * acc * dt) * dt;
                self.enc.arm_rate[i] += acc * dt;
            }
            self.enc.time_ns = now - self.t0_ns;
            self.enc
        }

        /// REAL DRIVER: quick-stop / disable the drives.
        pub fn disable(&mut self) {
            self.wheel_sp = [0.0; 6];
            self.torque_sp = [0.0; 3];
        }
    }

    impl Drop for Bus {
        /// The runtime has already written the safe state on the way out;
        /// disabling the drives is the last word (also on a panic).
        fn drop(&mut self) {
            self.disable();
        }
    }
}

/// The device side: the drives plus wheel odometry for the platform pose.
#[derive(Debug)]
struct MotorDriverBackend {
    bus: drives::Bus,
    wheels: WheelParams,
    /// Platform pose `[x, y, θb]` from odometry and its rates.
    pose: [f64; 3],
    pose_rate: [f64; 3],
    last_time_ns: u64,
    faults: u32,
}

impl MotorDriverBackend {
    fn new(bus: drives::Bus, wheels: WheelParams, pose: [f64; 3]) -> Self {
        Self {
            bus,
            wheels,
            pose,
            pose_rate: [0.0; 3],
            last_time_ns: 0,
            faults: 0,
        }
    }
}

impl Backend for MotorDriverBackend {
    fn write(&mut self, act: &Actuation) {
        // ---- ACTUATORS: the judged command goes to the drives here ----
        self.bus.write_setpoints(&act.wheel_rate, &act.arm_torque);
    }

    // `advance`: the default (nothing) — on hardware time passes by itself.

    fn read(&mut self, out: &mut PlantState) {
        // ---- SENSORS: encoders come from the drives here ----
        let e = self.bus.read_encoders();
        out.sim_time_ns = e.time_ns;
        out.wheel = e.wheel;
        out.wheel_rate = e.wheel_rate;
        // Platform pose by wheel odometry: q̇1 = J0⁺(β, η) ζ̇ (eqs. 3–4),
        // integrated over the drive clock. With a localisation system
        // (motion capture, lidar SLAM) publish its pose here instead.
        let dt = e.time_ns.saturating_sub(self.last_time_ns) as f64 * 1e-9;
        self.last_time_ns = e.time_ns;
        let j0 = wheel_jacobian(&self.wheels, self.pose[2], &steering_angles(&e.wheel));
        if let Some(v) = platform_rates(&j0, &e.wheel_rate) {
            for i in 0..3 {
                self.pose[i] += 0.5 * (self.pose_rate[i] + v[i]) * dt;
                self.pose_rate[i] = v[i];
            }
        }
        out.q = [
            self.pose[0],
            self.pose[1],
            self.pose[2],
            e.arm[0],
            e.arm[1],
            e.arm[2],
        ];
        out.qd = [
            self.pose_rate[0],
            self.pose_rate[1],
            self.pose_rate[2],
            e.arm_rate[0],
            e.arm_rate[1],
            e.arm_rate[2],
        ];
        self.faults = if e.estop { STATUS_ESTOP } else { 0 }
            | if e.fault { STATUS_ACTUATOR_FAULT } else { 0 };
    }

    fn status_bits(&self) -> u32 {
        // Hardware: no STATUS_SIMULATED bit.
        self.faults
    }
}

/// `--name value` pairs; everything optional.
fn arg<T: std::str::FromStr>(args: &[String], name: &str) -> Result<Option<T>, String> {
    match args.iter().position(|a| a == name) {
        None => Ok(None),
        Some(i) => {
            let v = args.get(i + 1).ok_or(format!("{name}: missing value"))?;
            v.parse()
                .map(Some)
                .map_err(|_| format!("{name}: '{v}' is not valid"))
        }
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parsed = (|| -> Result<_, String> {
        let robot: String = arg(&args, "--robot")?.unwrap_or_else(|| "robot0".into());
        let duration: Option<f64> = arg(&args, "--duration")?;
        let out: PathBuf = arg(&args, "--out")?.unwrap_or_else(|| "out/rust-backend".into());
        let cpu: Option<usize> = arg(&args, "--cpu")?;
        let priority: i32 = arg(&args, "--priority")?.unwrap_or(70);
        Ok((robot, duration, out, cpu, priority))
    })();
    let (robot, duration, out, cpu, priority) = match parsed {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rust-backend: {e}");
            return ExitCode::from(2);
        }
    };

    // Hardware runs in realtime mode: lockstep would need a device that
    // waits for the controller, which motors do not.
    let mut cfg = BridgeConfig::new(&robot, TimingMode::Realtime);
    cfg.duration_ns = duration.map(|d| (d * 1e9) as u64);

    let bus = match drives::Bus::open("eth0", [1.0, 1.0, 1.0]) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("rust-backend: opening the drives: {e}");
            return ExitCode::from(1);
        }
    };
    let backend = MotorDriverBackend::new(bus, RobotParams::nominal().wheels, [2.0, 2.0, 0.5]);

    if let Err(e) = rt::install_stop_handler() {
        eprintln!("rust-backend: {e}");
        return ExitCode::from(1);
    }
    let bridge = match Bridge::new(cfg, backend) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("rust-backend: {e}");
            return ExitCode::from(1);
        }
    };
    let report = rt::setup_thread(&rt::RtRequest {
        thread_name: Some("omm-bridge".into()),
        lock_memory: true,
        priority,
        cpu,
        prefault_stack_kib: 256,
    });
    for w in report.warnings() {
        eprintln!("rust-backend: {w}");
    }
    // The loop: returns on SIGINT/SIGTERM or after --duration, after
    // writing Actuation::SAFE to the backend.
    let result = bridge.run(&rt::stop_requested);
    rt::set_normal_priority();
    let s = &result.stats;
    eprintln!(
        "rust-backend: {} cycles, {} overruns, {} safe-state cycles, {} commands ({} unmatched)",
        s.cycles, s.overruns, s.safe_state_cycles, s.commands_received, s.unmatched_commands
    );
    match bridge::write_outputs(&out, &result) {
        Ok(paths) => {
            for p in paths {
                eprintln!("rust-backend: wrote {p}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rust-backend: {e}");
            ExitCode::from(1)
        }
    }
}
