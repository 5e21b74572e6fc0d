//! Shared helpers for the integration tests.
//!
//! * [`bin_path`]: the workspace's binaries (`omm`, `omm-plant`,
//!   `omm-controller`) next to the test executable, built on first use.
//! * [`Isolation`]: a unique iceoryx2 prefix (`OMM_IOX_PREFIX`) and robot
//!   name per test, so tests run in parallel without seeing each other.
//! * [`Spawned`]: a child process ([`omm_bench::procs::Proc`]) killed
//!   (SIGKILL) when dropped, so a failing test leaves nothing running.
//! * [`Monitor`]: the test's own subscriber to a robot's command and state
//!   services (as any third-party tool may attach).
//! * [`capi_lib_dir`], [`c_bridge_examples`]: `libomm_bridge` and the
//!   example C/C++ bridges built with the system compilers.
//!
//! Rule for every test: make each prerequisite — the binaries
//! ([`bin_path`], which runs `cargo build` on first use), a Python venv, a
//! compiled C program — *before* the first process with a clock starts. A
//! controller or plant counts timeouts from its start, so a slow set-up
//! step after it has started changes the counts a test asserts.

use iceoryx2::prelude::SemanticString;
use omm_bench::procs::{OnDrop, Proc};
use omm_shared::abi::{command_service, qos, state_service, PlantState};
use omm_shared::ipc::{self, Channel, Receiver};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// `target/<profile>/<name>`: the directory above the test executable's
/// `deps/`. The first call runs `cargo build --bins` for the workspace
/// packages that own binaries (same profile), because `cargo test` builds
/// other packages' binaries only when those packages have integration
/// tests; set `OMM_TEST_NO_BUILD=1` to skip that step.
pub fn bin_path(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps dir");
    let dir = if deps.file_name().is_some_and(|n| n == "deps") {
        deps.parent().expect("profile dir").to_path_buf()
    } else {
        deps.to_path_buf()
    };
    let built = BUILT.get_or_init(|| build_binaries(&dir));
    if let Err(e) = built {
        panic!("building the binaries failed: {e}");
    }
    let p = dir.join(name);
    assert!(
        p.is_file(),
        "{} not found; run `cargo build --release`",
        p.display()
    );
    p
}

fn build_binaries(profile_dir: &Path) -> Result<(), String> {
    if std::env::var_os("OMM_TEST_NO_BUILD").is_some() {
        return Ok(());
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut cmd = Command::new(cargo);
    cmd.current_dir(&root).args([
        "build",
        "--bins",
        "-p",
        "omm-plant",
        "-p",
        "omm-controller",
        "-p",
        "omm-bench",
    ]);
    match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("release") => {
            cmd.arg("--release");
        }
        Some("debug") | None => {}
        Some(other) => {
            cmd.args(["--profile", other]);
        }
    }
    let out = cmd.output().map_err(|e| format!("running cargo: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

/// A unique iceoryx2 prefix and robot name for one test.
#[derive(Debug, Clone)]
pub struct Isolation {
    /// Value of `OMM_IOX_PREFIX` for the test's processes.
    pub prefix: String,
    /// Robot name for the test's services.
    pub robot: String,
}

impl Isolation {
    /// `tag` distinguishes tests in one test binary.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        Self {
            prefix: format!("omm_t{pid}_{n}_"),
            robot: format!("t{pid}-{n}-{tag}"),
        }
    }

    /// iceoryx2's configuration with this prefix (for the test's own node).
    pub fn iox_config(&self) -> iceoryx2::config::Config {
        let mut c = iceoryx2::config::Config::default();
        c.global.prefix = iceoryx2::prelude::FileName::new(self.prefix.as_bytes())
            .expect("valid iceoryx2 prefix");
        c
    }

    /// A command for `bin` with `OMM_IOX_PREFIX` set.
    pub fn command(&self, bin: &str) -> Command {
        let mut c = Command::new(bin_path(bin));
        c.env(omm_shared::ipc::PREFIX_ENV, &self.prefix);
        // Tests restart processes into one folder (`tests/tests/newcomer.rs`
        // removes it to test the refusal).
        c.env(omm_shared::outdir::FORCE_ENV, "1");
        c
    }

    /// Starts `omm-plant --robot ROBOT --mode MODE --out OUT EXTRA…` for
    /// this robot, its output into `OUT/log`.
    pub fn plant(&self, mode: &str, out: &Path, extra: &[&str], log: &str) -> Spawned {
        let mut c = self.command("omm-plant");
        c.args(["--robot", &self.robot, "--mode", mode, "--out"])
            .arg(out)
            .args(extra);
        Spawned::start("omm-plant", c, out.join(log))
    }
}

/// A child process for a test: [`omm_bench::procs::Proc`] (the one child
/// process type of omm) with test-style failures — it panics with the
/// child's output instead of returning errors — and SIGKILLed and reaped
/// when dropped, so a failing test leaves nothing running.
#[derive(Debug)]
pub struct Spawned {
    /// What it is, for messages.
    pub name: String,
    proc: Proc,
}

impl Spawned {
    /// Starts `cmd` with stdout and stderr into `log`.
    pub fn start(name: &str, cmd: Command, log: PathBuf) -> Self {
        let proc = Proc::spawn_command(name, cmd, log, false)
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"))
            .on_drop(OnDrop::Kill);
        Self {
            name: name.to_string(),
            proc,
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.proc.pid()
    }

    /// The child's output so far.
    pub fn output(&self) -> String {
        self.proc.log_text()
    }

    /// The exit status if it has ended.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.proc.poll()
    }

    /// Sends `sig` (e.g. `libc::SIGTERM`, `libc::SIGKILL`).
    pub fn signal(&self, sig: i32) {
        self.proc.signal(sig);
    }

    /// Waits up to `timeout` for the exit; panics with the output when it
    /// does not end.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        if let Some(s) = self.proc.wait_for(timeout) {
            return s;
        }
        self.proc.kill();
        panic!(
            "{} did not exit within {timeout:?}; output:\n{}",
            self.name,
            self.output()
        );
    }

    /// SIGKILL and reap (what `kill -9` does to a crashed peer).
    pub fn kill9(&mut self) {
        self.proc.kill();
    }
}

/// Polls `f` every millisecond until it returns `Some` or `timeout` passes.
pub fn poll_until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if t0.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A fresh empty directory under the system temp dir.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("omm-e2e-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Reads a JSON file, panicking with the path on failure.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Upper bound for anything that should happen "within a few cycles" (a
/// bound after which a test gives up, not a measurement).
pub const SOON: Duration = Duration::from_secs(20);

/// The test's own view of a robot's command and state services (a monitor,
/// as any third-party tool may attach).
pub struct Monitor {
    /// Commands of the robot.
    pub cmd: Receiver<omm_shared::abi::Command>,
    /// States of the robot.
    pub state: Receiver<PlantState>,
    // Declared last: dropped after the ports.
    _cmd_ch: Channel<omm_shared::abi::Command>,
    _state_ch: Channel<PlantState>,
    _node: iceoryx2::node::Node<ipc::Ipc>,
}

impl std::fmt::Debug for Monitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Monitor")
    }
}

impl Monitor {
    /// Subscribes to `iso`'s robot.
    pub fn new(iso: &Isolation) -> Self {
        ipc::init_logging();
        let node = ipc::create_node("omm-test-monitor", &iso.iox_config()).expect("node");
        let cmd_ch = Channel::<omm_shared::abi::Command>::open(
            &node,
            &command_service(&iso.robot),
            qos::COMMAND_MAX_PUBLISHERS,
        )
        .expect("command service");
        let state_ch =
            Channel::<PlantState>::open(&node, &state_service(&iso.robot), qos::MAX_PUBLISHERS)
                .expect("state service");
        Self {
            cmd: cmd_ch.receiver().expect("command subscriber"),
            state: state_ch.receiver().expect("state subscriber"),
            _cmd_ch: cmd_ch,
            _state_ch: state_ch,
            _node: node,
        }
    }

    /// Polls commands until `f` returns `Some` (or [`SOON`] passes).
    pub fn until_command<T>(
        &self,
        what: &str,
        mut f: impl FnMut(&omm_shared::abi::Command) -> Option<T>,
    ) -> T {
        poll_until(SOON, || self.cmd.newest().and_then(|c| f(&c)))
            .unwrap_or_else(|| panic!("no command {what} within {SOON:?}"))
    }

    /// Polls states until `f` returns `Some` (or [`SOON`] passes).
    pub fn until_state<T>(&self, what: &str, mut f: impl FnMut(&PlantState) -> Option<T>) -> T {
        poll_until(SOON, || self.state.newest().and_then(|s| f(&s)))
            .unwrap_or_else(|| panic!("no state {what} within {SOON:?}"))
    }
}

/// A controller stand-in: the ports a controller opens (a state subscriber
/// with its listener, a command publisher with its notifier), driven by the
/// test, so a test decides exactly which states are answered, how and when.
pub struct StandIn {
    /// States of the robot.
    pub state: Receiver<PlantState>,
    /// Commands to the robot.
    pub cmd: ipc::Sender<omm_shared::abi::Command>,
    seq: u64,
    // Declared last: dropped after the ports.
    _cmd_ch: Channel<omm_shared::abi::Command>,
    _state_ch: Channel<PlantState>,
    _node: iceoryx2::node::Node<ipc::Ipc>,
}

impl std::fmt::Debug for StandIn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StandIn").field("seq", &self.seq).finish()
    }
}

impl StandIn {
    /// Opens the ports for `robot` with iceoryx2 configuration `cfg`.
    pub fn new(robot: &str, cfg: &iceoryx2::config::Config) -> Self {
        ipc::init_logging();
        let node = ipc::create_node("omm-test-stand-in", cfg).expect("node");
        let state_ch =
            Channel::<PlantState>::open(&node, &state_service(robot), qos::MAX_PUBLISHERS)
                .expect("state service");
        let cmd_ch = Channel::<omm_shared::abi::Command>::open(
            &node,
            &command_service(robot),
            qos::COMMAND_MAX_PUBLISHERS,
        )
        .expect("command service");
        Self {
            state: state_ch.receiver().expect("state subscriber"),
            cmd: cmd_ch.sender().expect("command publisher"),
            seq: 0,
            _cmd_ch: cmd_ch,
            _state_ch: state_ch,
            _node: node,
        }
    }

    /// Waits up to `timeout` for a state newer than `after` (seq); the newest.
    pub fn next_state(&self, after: u64, timeout: Duration) -> Option<PlantState> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.state.newest() {
                if s.seq > after {
                    return Some(s);
                }
            }
            let left = timeout.checked_sub(t0.elapsed())?;
            self.state.wait(left.min(Duration::from_millis(5)));
        }
    }

    /// Answers `state` with a command of `mode` (`MODE_RUN` or `MODE_HOLD`),
    /// valid for a second, small torques; returns the command's seq.
    pub fn answer(&mut self, state: &PlantState, mode: u32) -> u64 {
        self.seq += 1;
        let now = ipc::monotonic_ns();
        let mut c = omm_shared::abi::Command::zeroed();
        c.seq = self.seq;
        c.state_seq = state.seq;
        c.stamp_ns = now;
        c.valid_until_ns = now + 1_000_000_000;
        c.mode = mode;
        c.wheel_rate = [0.1; 6];
        c.arm_torque = [0.5, -0.2, 0.05];
        self.cmd.send(&c).expect("send command");
        self.seq
    }
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `target/<profile>/`, holding `libomm_bridge.so` and `libomm_bridge.a`:
/// the first call runs `cargo build -p omm-bridge-capi` in this profile
/// (`cargo test` builds a dependency's rlib only), unless
/// `OMM_TEST_NO_BUILD=1`.
pub fn capi_lib_dir() -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let dir = bin_path("omm-controller")
        .parent()
        .expect("profile dir")
        .to_path_buf();
    let built = BUILT.get_or_init(|| {
        if std::env::var_os("OMM_TEST_NO_BUILD").is_some() {
            return Ok(());
        }
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(repo_root())
            .args(["build", "--lib", "-p", "omm-bridge-capi"]);
        match dir.file_name().and_then(|n| n.to_str()) {
            Some("release") => {
                cmd.arg("--release");
            }
            Some("debug") | None => {}
            Some(other) => {
                cmd.args(["--profile", other]);
            }
        }
        let out = cmd.output().map_err(|e| format!("running cargo: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    });
    if let Err(e) = built {
        panic!("building libomm_bridge failed: {e}");
    }
    for lib in ["libomm_bridge.so", "libomm_bridge.a"] {
        assert!(
            dir.join(lib).is_file(),
            "{} not found",
            dir.join(lib).display()
        );
    }
    dir
}

/// The example bridges, built once per test binary with `make -C
/// examples/c-bridge` and the system `cc` / `c++` (or `CC` / `CXX`) against
/// this build's `libomm_bridge`: `(omm-c-bridge, omm-cpp-bridge)`. Build
/// them before starting any timed process. Panics with the compiler's
/// output when the build fails (it never skips).
pub fn c_bridge_examples() -> (PathBuf, PathBuf) {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let lib = capi_lib_dir();
    let dir = repo_root().join("examples").join("c-bridge");
    let built = BUILT.get_or_init(|| {
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
        let out = Command::new("make")
            .arg("-C")
            .arg(&dir)
            .arg(format!("LIBDIR={}", lib.display()))
            .arg(format!("CC={cc}"))
            .arg(format!("CXX={cxx}"))
            .output()
            .map_err(|e| format!("cannot run make (install make, gcc, g++; .ci/run does): {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    });
    if let Err(e) = built {
        panic!("make -C examples/c-bridge failed:\n{e}");
    }
    (dir.join("omm-c-bridge"), dir.join("omm-cpp-bridge"))
}

/// `target/` of this build (the parent of `target/<profile>/`).
fn target_dir() -> PathBuf {
    bin_path("omm-controller")
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

/// The python of the venv that `.ci/SCRIPT target/VENV` makes (or reuses),
/// or `$ENV_VAR` when set: what [`python`] and the ROS 2 tests share.
/// `Err` carries the script's output.
pub fn venv_python(env_var: &str, script: &str, venv: &str) -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os(env_var) {
        return Ok(PathBuf::from(p));
    }
    let script = repo_root().join(".ci").join(script);
    let venv = target_dir().join(venv);
    let out = Command::new("bash")
        .arg(&script)
        .arg(&venv)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", script.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{} {} failed ({}):\n{}{}",
            script.display(),
            venv.display(),
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(venv.join("bin").join("python"))
}

/// The tests' venv python, with `iceoryx2==0.9.3` (the Python bridge) and
/// `tests/requirements.txt` (the MCAP readers), made once per test binary
/// by `.ci/python-venv.sh` (`target/python-venv`). Call it before any timed
/// process starts: creating the venv may take a while. It panics with the
/// script's message when the venv cannot be made (the tests never skip).
/// `OMM_PYTHON=/path/to/python` uses that interpreter instead.
pub fn python() -> PathBuf {
    static PY: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let r = PY.get_or_init(|| venv_python("OMM_PYTHON", "python-venv.sh", "python-venv"));
    match r {
        Ok(p) => p.clone(),
        Err(e) => panic!(
            "this test needs the tests' Python venv (iceoryx2==0.9.3, tests/requirements.txt; \
             python3 + python3-venv + PyPI; .ci/run creates it with .ci/python-venv.sh). \
             It does not skip.\n{e}"
        ),
    }
}
