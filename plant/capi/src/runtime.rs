//! The runtime API: [`omm_bridge_run`] drives a [`BackendVtable`] of C
//! callbacks with [`omm_plant::bridge::Bridge`], so every rule of the Rust
//! runtime applies unchanged: the safe state after `valid_until_ns` (or with
//! no command, a `Hold`, a non-finite value), the status bits, one plant per
//! robot, dead-node cleanup, the round-trip histogram and the summary.

use crate::{c_str, guard, Error, OMM_BRIDGE_ERR_INVALID_ARGUMENT, OMM_BRIDGE_OK};
use omm_plant::bridge::{
    write_outputs, Backend, Bridge, BridgeConfig, BridgeReport, BridgeStats, TimingMode,
};
use omm_plant::{recorder, Actuation};
use omm_shared::abi::PlantState;
use omm_shared::latency::Percentiles;
use omm_shared::record::file::RunInfo;
use omm_shared::rt;
use std::ffi::{c_char, c_int, c_void};
use std::path::PathBuf;
use std::sync::atomic::{AtomicI32, Ordering};

/// `mode`: free-run on absolute deadlines at the period.
pub const OMM_BRIDGE_MODE_REALTIME: u32 = 0;
/// `mode`: publish state k each period, wait for its command until the
/// deadline inside the period, apply it in that period.
pub const OMM_BRIDGE_MODE_PACED: u32 = 1;
/// `mode`: publish state k, wait for its command, step (tests, batch runs).
pub const OMM_BRIDGE_MODE_LOCKSTEP: u32 = 2;

/// Run-time parameters (C `omm_bridge_config`). Fill with
/// [`omm_bridge_config_init`], then change what differs.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Config {
    /// `sizeof(omm_bridge_config)`, set by `omm_bridge_config_init`.
    pub struct_size: u32,
    /// `OMM_BRIDGE_MODE_*` (default realtime).
    pub mode: u32,
    /// Robot name, NUL-terminated, 1..=64 of `[A-Za-z0-9_-]`; NULL = `robot0`.
    pub robot: *const c_char,
    /// Period [ns] (default 1_000_000); 100_000..=100_000_000.
    pub period_ns: u64,
    /// Paced: the latest instant after the start of a period at which the
    /// command for that period's state is still applied [ns]; 0 = the
    /// runtime's default (500_000); 1_000..`period_ns`. Ignored in the other modes.
    pub deadline_ns: u64,
    /// Run length [ns]: wall time (realtime, paced), simulated time
    /// (lockstep); 0 (default) = until the stop flag or a signal.
    pub duration_ns: u64,
    /// Lockstep: wall-clock wait for each state's command [ns]
    /// (default 1_000_000_000); ≥ 1_000.
    pub lockstep_timeout_ns: u64,
    /// `SCHED_FIFO` priority of the calling thread 1..=99, 0 = `SCHED_OTHER`
    /// (default 0). Best effort: a refusal is a warning on stderr.
    pub priority: i32,
    /// CPU to pin the calling thread to, -1 (default) = no pinning.
    pub cpu: i32,
    /// 1 = `mlockall` the process before the loop (default 1), 0 = no.
    pub lock_memory: u32,
    /// 1 = install SIGINT/SIGTERM handlers that stop the run (default 1).
    pub handle_signals: u32,
    /// NULL (default) = no files; else `DIR/plant/summary.json` and
    /// `DIR/plant/round_trip.hgrm` are written when the run ends.
    pub out_dir: *const c_char,
}

/// The actuation for the coming period (C `omm_bridge_actuation`), already
/// judged: a missing, stale, `Hold` or non-finite command arrives as zeros.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CActuation {
    /// Wheel-rate command `ζ̇` [rad/s], eq. (10) `u1`.
    pub wheel_rate: [f64; 6],
    /// Arm torque `τ2` [N·m], eq. (16) `u2`.
    pub arm_torque: [f64; 3],
}

impl From<&Actuation> for CActuation {
    fn from(a: &Actuation) -> Self {
        Self {
            wheel_rate: a.wheel_rate,
            arm_torque: a.arm_torque,
        }
    }
}

/// `read(user, out)`: fill `sim_time_ns`, `q`, `qd`, `wheel`, `wheel_rate`.
pub type ReadFn = unsafe extern "C" fn(user: *mut c_void, out: *mut PlantState);
/// `write(user, act)`: apply the actuation for the coming period.
pub type WriteFn = unsafe extern "C" fn(user: *mut c_void, act: *const CActuation);
/// `advance(user, period_ns)`: let one period pass (simulators step).
pub type AdvanceFn = unsafe extern "C" fn(user: *mut c_void, period_ns: u64);
/// `status_bits(user)`: `OMM_STATUS_ESTOP | OMM_STATUS_ACTUATOR_FAULT | OMM_STATUS_SIMULATED`.
pub type StatusBitsFn = unsafe extern "C" fn(user: *mut c_void) -> u32;

/// The device's callbacks (C `omm_bridge_backend`). `read` and `write` are
/// required, `advance` and `status_bits` may be NULL. All of them run in the
/// loop: real-time safe, no blocking longer than a fraction of the period.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct BackendVtable {
    /// Passed unchanged to every callback.
    pub user: *mut c_void,
    /// Required.
    pub read: Option<ReadFn>,
    /// Required.
    pub write: Option<WriteFn>,
    /// Optional (NULL: hardware, time passes by itself).
    pub advance: Option<AdvanceFn>,
    /// Optional (NULL: no device bits).
    pub status_bits: Option<StatusBitsFn>,
}

/// Round-trip percentiles [ns] (C `omm_bridge_latency`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Latency {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest.
    pub max: u64,
    /// Number of values.
    pub count: u64,
    /// Mean.
    pub mean: u64,
}

impl From<Percentiles> for Latency {
    fn from(p: Percentiles) -> Self {
        Self {
            p50: p.p50,
            p90: p.p90,
            p99: p.p99,
            p999: p.p999,
            p9999: p.p9999,
            max: p.max,
            count: p.count,
            mean: p.mean,
        }
    }
}

/// The counters of a run (C `omm_bridge_stats`): those of
/// [`omm_plant::bridge::BridgeStats`], same names and meanings.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stats {
    /// Periods executed.
    pub cycles: u64,
    /// Missed periods, skipped (never caught up).
    pub overruns: u64,
    /// Paced: periods whose answer missed the deadline (a controller was connected).
    pub late_answers: u64,
    /// Paced: periods without an answer because no controller was connected.
    pub unanswered_periods: u64,
    /// Periods in the safe state (any reason).
    pub safe_state_cycles: u64,
    /// Periods in which the command in force was past `valid_until_ns`.
    pub stale_commands: u64,
    /// Periods in the safe state because of a `Hold` (or unknown mode).
    pub hold_commands: u64,
    /// Periods in the safe state because of a non-finite value.
    pub non_finite_commands: u64,
    /// Commands taken from the command service.
    pub commands_received: u64,
    /// Published states that got a command.
    pub states_answered: u64,
    /// Commands for a state never published (must stay 0).
    pub unmatched_commands: u64,
    /// Commands for older states, discarded while waiting.
    pub discarded_commands: u64,
    /// States whose command did not arrive within the wait.
    pub lockstep_timeouts: u64,
    /// Lockstep: pauses because no controller was connected.
    pub peer_waits: u64,
    /// States published.
    pub states_published: u64,
    /// Failed sends.
    pub send_errors: u64,
}

impl From<&BridgeStats> for Stats {
    fn from(s: &BridgeStats) -> Self {
        Self {
            cycles: s.cycles,
            overruns: s.overruns,
            late_answers: s.late_answers,
            unanswered_periods: s.unanswered_periods,
            safe_state_cycles: s.safe_state_cycles,
            stale_commands: s.stale_commands,
            hold_commands: s.hold_commands,
            non_finite_commands: s.non_finite_commands,
            commands_received: s.commands_received,
            states_answered: s.states_answered,
            unmatched_commands: s.unmatched_commands,
            discarded_commands: s.discarded_commands,
            lockstep_timeouts: s.lockstep_timeouts,
            peer_waits: s.peer_waits,
            states_published: s.states_published,
            send_errors: s.send_errors,
        }
    }
}

/// What a finished run reports (C `omm_bridge_report`). Set `struct_size`
/// to `sizeof(omm_bridge_report)` before passing it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Report {
    /// `sizeof(omm_bridge_report)`, set by the caller.
    pub struct_size: u32,
    /// `OMM_BRIDGE_MODE_*` of the run.
    pub mode: u32,
    /// The counters.
    pub stats: Stats,
    /// Round trip: state published → its first command received [ns].
    pub round_trip: Latency,
    /// Sense to actuate: `stamp_ns` of the state a command answers → that
    /// command first handed to `write` [ns].
    pub sense_to_actuate: Latency,
    /// Backend time at the end [s] (`sim_time_ns` of the last state).
    pub sim_time_s: f64,
    /// Wall time of the loop [s].
    pub wall_s: f64,
}

/// The defaults of every field (see [`Config`]).
pub fn default_config() -> Config {
    let d = BridgeConfig::new(omm_shared::abi::DEFAULT_ROBOT, TimingMode::Realtime);
    Config {
        struct_size: size_of::<Config>() as u32,
        mode: OMM_BRIDGE_MODE_REALTIME,
        robot: std::ptr::null(),
        period_ns: d.period_ns,
        deadline_ns: 0,
        duration_ns: 0,
        lockstep_timeout_ns: d.lockstep_timeout_ns,
        priority: 0,
        cpu: -1,
        lock_memory: 1,
        handle_signals: 1,
        out_dir: std::ptr::null(),
    }
}

/// `mode` as a runtime mode; the error names the field and the valid values.
pub fn mode_of(mode: u32) -> Result<TimingMode, Error> {
    match mode {
        OMM_BRIDGE_MODE_REALTIME => Ok(TimingMode::Realtime),
        OMM_BRIDGE_MODE_LOCKSTEP => Ok(TimingMode::Lockstep),
        OMM_BRIDGE_MODE_PACED => Ok(TimingMode::Paced),
        m => Err(Error::config(format!(
            "mode = {m} is not one of OMM_BRIDGE_MODE_REALTIME (0), OMM_BRIDGE_MODE_PACED (1), \
             OMM_BRIDGE_MODE_LOCKSTEP (2)"
        ))),
    }
}

/// The `OMM_BRIDGE_MODE_*` value of a runtime mode.
pub fn mode_code(mode: TimingMode) -> u32 {
    match mode {
        TimingMode::Realtime => OMM_BRIDGE_MODE_REALTIME,
        TimingMode::Lockstep => OMM_BRIDGE_MODE_LOCKSTEP,
        TimingMode::Paced => OMM_BRIDGE_MODE_PACED,
    }
}

/// A checked configuration.
#[derive(Debug, Clone)]
pub struct Checked {
    /// For [`Bridge::new`].
    pub bridge: BridgeConfig,
    /// Real-time set-up of the calling thread.
    pub rt: rt::RtRequest,
    /// Install SIGINT/SIGTERM handlers.
    pub handle_signals: bool,
    /// Where the outputs go.
    pub out_dir: Option<PathBuf>,
}

/// Checks every field of `c`; the error names the field and its range.
///
/// # Safety
/// `c.robot` and `c.out_dir` are NULL or NUL-terminated strings.
pub unsafe fn check_config(c: &Config) -> Result<Checked, Error> {
    if c.struct_size as usize != size_of::<Config>() {
        return Err(Error::invalid(format!(
            "omm_bridge_config.struct_size = {} but this library's omm_bridge_config is {} \
             bytes: initialise it with omm_bridge_config_init and rebuild against this \
             library's omm_bridge.h",
            c.struct_size,
            size_of::<Config>()
        )));
    }
    let mode = mode_of(c.mode)?;
    // SAFETY: the caller's contract.
    let robot = unsafe { c_str(c.robot, "robot") }?.unwrap_or(omm_shared::abi::DEFAULT_ROBOT);
    let mut b = BridgeConfig::new(robot, mode);
    b.period_ns = c.period_ns;
    b.duration_ns = (c.duration_ns > 0).then_some(c.duration_ns);
    b.lockstep_timeout_ns = c.lockstep_timeout_ns;
    if c.deadline_ns > 0 {
        b.deadline_ns = c.deadline_ns;
    }
    if c.deadline_ns >= c.period_ns {
        return Err(Error::config(format!(
            "deadline_ns = {} must be in 1000..{} (inside the period; 0 = default {})",
            c.deadline_ns,
            c.period_ns,
            omm_plant::bridge::DEFAULT_DEADLINE_NS
        )));
    }
    b.validate()?;
    if !(0..=99).contains(&c.priority) {
        return Err(Error::config(format!(
            "priority = {} must be in 0..=99 (0 = SCHED_OTHER)",
            c.priority
        )));
    }
    if c.cpu < -1 {
        return Err(Error::config(format!(
            "cpu = {} must be -1 (no pinning) or a CPU number ≥ 0",
            c.cpu
        )));
    }
    for (name, v) in [
        ("lock_memory", c.lock_memory),
        ("handle_signals", c.handle_signals),
    ] {
        if v > 1 {
            return Err(Error::config(format!("{name} = {v} must be 0 or 1")));
        }
    }
    // SAFETY: the caller's contract.
    let out_dir = unsafe { c_str(c.out_dir, "out_dir") }?.map(PathBuf::from);
    Ok(Checked {
        bridge: b,
        rt: rt::RtRequest {
            thread_name: None,
            lock_memory: c.lock_memory == 1,
            priority: c.priority,
            cpu: (c.cpu >= 0).then_some(c.cpu as usize),
            prefault_stack_kib: 256,
        },
        handle_signals: c.handle_signals == 1,
        out_dir,
    })
}

/// A [`Backend`] over the C callbacks.
#[derive(Debug)]
pub struct CBackend {
    user: *mut c_void,
    read: ReadFn,
    write: WriteFn,
    advance: Option<AdvanceFn>,
    status_bits: Option<StatusBitsFn>,
}

impl CBackend {
    /// Checks that the required callbacks are there.
    pub fn new(v: &BackendVtable) -> Result<Self, Error> {
        let (Some(read), Some(write)) = (v.read, v.write) else {
            return Err(Error::invalid(
                "omm_bridge_backend: read and write are required (advance and status_bits may be NULL)",
            ));
        };
        Ok(Self {
            user: v.user,
            read,
            write,
            advance: v.advance,
            status_bits: v.status_bits,
        })
    }
}

// The callbacks are the C side's; the runtime calls them only from the
// thread that called omm_bridge_run, in the documented order.
impl Backend for CBackend {
    fn read(&mut self, out: &mut PlantState) {
        // SAFETY: the C callback's contract (a valid, writable PlantState).
        unsafe { (self.read)(self.user, out) }
    }

    fn write(&mut self, act: &Actuation) {
        let a = CActuation::from(act);
        // SAFETY: a valid actuation alive during the call.
        unsafe { (self.write)(self.user, &a) }
    }

    fn advance(&mut self, period_ns: u64) {
        if let Some(f) = self.advance {
            // SAFETY: the C callback's contract.
            unsafe { f(self.user, period_ns) }
        }
    }

    fn status_bits(&self) -> u32 {
        // SAFETY: the C callback's contract.
        self.status_bits.map_or(0, |f| unsafe { f(self.user) })
    }
}

/// Fills `out` (when not NULL and its `struct_size` matches) from a report.
fn fill_report(out: *mut Report, r: &BridgeReport) -> Result<(), Error> {
    if out.is_null() {
        return Ok(());
    }
    // SAFETY: non-NULL, the caller's contract (a writable omm_bridge_report).
    let out = unsafe { &mut *out };
    *out = Report {
        struct_size: size_of::<Report>() as u32,
        mode: mode_code(r.mode),
        stats: Stats::from(&r.stats),
        round_trip: r.round_trip.percentiles().into(),
        sense_to_actuate: r.sense_to_actuate.percentiles().into(),
        sim_time_s: r.sim_time_s,
        wall_s: r.wall_s,
    };
    Ok(())
}

/// Checks a caller's report struct before the run (so a wrong size fails
/// before anything starts).
pub(crate) fn check_report_ptr(out: *const Report) -> Result<(), Error> {
    if out.is_null() {
        return Ok(());
    }
    // SAFETY: non-NULL, the caller's contract; only the first field is read.
    let size = unsafe { (*out).struct_size };
    if size as usize != size_of::<Report>() {
        return Err(Error::invalid(format!(
            "omm_bridge_report.struct_size = {size} but this library's omm_bridge_report is {} \
             bytes: set it to sizeof(omm_bridge_report) and rebuild against this library's \
             omm_bridge.h",
            size_of::<Report>()
        )));
    }
    Ok(())
}

/// Fills `*cfg` with the defaults (including `struct_size`). Returns
/// `OMM_BRIDGE_OK`, or `OMM_BRIDGE_ERR_INVALID_ARGUMENT` for NULL.
///
/// # Safety
/// `cfg` is NULL or points to a writable `omm_bridge_config`.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_config_init(cfg: *mut Config) -> c_int {
    guard(|| {
        if cfg.is_null() {
            return Err(Error::invalid("omm_bridge_config_init: cfg is NULL"));
        }
        // SAFETY: non-NULL, the caller's contract.
        unsafe { cfg.write(default_config()) };
        Ok(OMM_BRIDGE_OK)
    })
}

/// Sets the process-wide stop flag (what SIGINT/SIGTERM do): a running
/// `omm_bridge_run` returns within a period. Async-signal-safe. The flag
/// stays set: later runs in this process return at once.
#[no_mangle]
pub extern "C" fn omm_bridge_request_stop() {
    rt::request_stop();
}

/// Runs the bridge: opens the robot's services (cleaning dead nodes first;
/// refused with `OMM_BRIDGE_ERR_ROBOT_TAKEN` when another plant or bridge
/// serves the robot), applies the real-time set-up to the calling thread,
/// and drives `backend` until `*stop_flag` becomes non-zero, SIGINT/SIGTERM
/// (with `handle_signals`), `omm_bridge_request_stop()` or the duration.
/// On the way out the backend gets the safe state, the outputs are written
/// (with `out_dir`) and `*report` is filled (when not NULL). Returns
/// `OMM_BRIDGE_OK` or an `OMM_BRIDGE_ERR_*` code (message:
/// `omm_bridge_last_error()`).
///
/// Real-time safe inside the loop (no allocation, lock or log); set-up and
/// outputs are not.
///
/// # Safety
/// `cfg` and `backend` point to valid structs; `stop_flag` is NULL or
/// points to an `int` that stays valid during the run (read with an atomic
/// acquire load each period; set it from any thread or a signal handler);
/// `report` is NULL or points to a writable `omm_bridge_report` whose
/// `struct_size` is set.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_run(
    cfg: *const Config,
    backend: *const BackendVtable,
    stop_flag: *const c_int,
    report: *mut Report,
) -> c_int {
    guard(|| {
        if cfg.is_null() || backend.is_null() {
            return Err(Error::new(
                OMM_BRIDGE_ERR_INVALID_ARGUMENT,
                "omm_bridge_run: cfg and backend must not be NULL",
            ));
        }
        check_report_ptr(report)?;
        // SAFETY: non-NULL, the caller's contract.
        let checked = unsafe { check_config(&*cfg) }?;
        // SAFETY: non-NULL, the caller's contract.
        let backend = CBackend::new(unsafe { &*backend })?;
        if checked.handle_signals {
            rt::install_stop_handler()
                .map_err(|e| Error::config(format!("handle_signals: {e}")))?;
        }
        let out_dir = checked.out_dir.clone();
        if let Some(d) = &out_dir {
            std::fs::create_dir_all(d.join("plant")).map_err(|e| {
                Error::new(
                    crate::OMM_BRIDGE_ERR_IO,
                    format!("out_dir: {}: {e}", d.display()),
                )
            })?;
        }
        let info = run_info(&checked.bridge);
        let mut bridge = Bridge::new(checked.bridge, backend)?;
        // The flight recorder, as omm-plant's: DIR/plant/record.ring →
        // DIR/plant/record.mcap (only with out_dir).
        let writer = match &out_dir {
            Some(d) => {
                let w = recorder::attach(&mut bridge, &d.join("plant"), &info)
                    .map_err(|e| Error::new(crate::OMM_BRIDGE_ERR_IO, format!("out_dir: {e}")))?;
                Some((w, d))
            }
            None => None,
        };
        let setup = rt::setup_thread(&checked.rt);
        for w in setup.warnings() {
            eprintln!("omm_bridge: {w}");
        }
        let flag = (!stop_flag.is_null()).then(|| {
            // SAFETY: aligned, valid for the run (the caller's contract);
            // only loaded atomically, never written.
            unsafe { AtomicI32::from_ptr(stop_flag as *mut i32) }
        });
        let stop = || rt::stop_requested() || flag.is_some_and(|f| f.load(Ordering::Acquire) != 0);
        let result = bridge.run(&stop);
        if checked.rt.priority > 0 {
            rt::set_normal_priority();
        }
        let recorded = match writer {
            Some((w, d)) => {
                recorder::finish(w, d).map_err(|e| Error::new(crate::OMM_BRIDGE_ERR_IO, e))
            }
            None => Ok(()),
        };
        let written = match &out_dir {
            Some(d) => write_outputs(d, &result)
                .map(|_| ())
                .map_err(|e| Error::new(crate::OMM_BRIDGE_ERR_IO, e)),
            None => Ok(()),
        };
        let written = written.and(recorded);
        fill_report(report, &result)?;
        written.map(|()| OMM_BRIDGE_OK)
    })
}

/// The metadata of a C bridge's record (`program` = `omm_bridge_run`).
fn run_info(cfg: &BridgeConfig) -> RunInfo {
    RunInfo {
        metadata: recorder::bridge_metadata(recorder::PROGRAMS[1], cfg),
        attachments: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::CString;

    #[test]
    fn defaults_pass_and_every_bad_field_is_named() {
        let d = default_config();
        // SAFETY: NULL strings.
        let c = unsafe { check_config(&d) }.unwrap();
        assert_eq!(c.bridge.robot, "robot0");
        assert_eq!(c.bridge.mode, TimingMode::Realtime);
        assert_eq!(c.bridge.duration_ns, None);
        let bad = |f: &dyn Fn(&mut Config), needle: &str, code: c_int| {
            let mut c = default_config();
            f(&mut c);
            // SAFETY: NULL or static strings.
            let e = unsafe { check_config(&c) }.unwrap_err();
            assert_eq!(e.code, code, "{}", e.message);
            assert!(e.message.contains(needle), "{} lacks {needle}", e.message);
        };
        let cfg = crate::OMM_BRIDGE_ERR_CONFIG;
        bad(
            &|c| c.struct_size = 8,
            "struct_size",
            OMM_BRIDGE_ERR_INVALID_ARGUMENT,
        );
        bad(&|c| c.mode = 7, "mode = 7", cfg);
        bad(&|c| c.period_ns = 5, "period_ns", cfg);
        bad(&|c| c.deadline_ns = c.period_ns, "deadline_ns", cfg);
        bad(&|c| c.lockstep_timeout_ns = 1, "lockstep_timeout_ns", cfg);
        bad(&|c| c.priority = 100, "priority", cfg);
        bad(&|c| c.cpu = -2, "cpu", cfg);
        bad(&|c| c.lock_memory = 2, "lock_memory", cfg);
        bad(&|c| c.handle_signals = 3, "handle_signals", cfg);
        let name = CString::new("no spaces").unwrap();
        bad(&|c| c.robot = name.as_ptr(), "robot", cfg);
    }

    #[test]
    fn modes_map_both_ways_and_paced_takes_the_deadline() {
        for (code, mode) in [
            (OMM_BRIDGE_MODE_REALTIME, TimingMode::Realtime),
            (OMM_BRIDGE_MODE_PACED, TimingMode::Paced),
            (OMM_BRIDGE_MODE_LOCKSTEP, TimingMode::Lockstep),
        ] {
            assert_eq!(mode_of(code).unwrap(), mode);
            assert_eq!(mode_code(mode), code);
        }
        let mut c = default_config();
        c.mode = OMM_BRIDGE_MODE_PACED;
        // SAFETY: NULL strings.
        let d = unsafe { check_config(&c) }.unwrap();
        assert_eq!(d.bridge.deadline_ns, omm_plant::bridge::DEFAULT_DEADLINE_NS);
        c.deadline_ns = 300_000;
        // SAFETY: NULL strings.
        assert_eq!(
            unsafe { check_config(&c) }.unwrap().bridge.deadline_ns,
            300_000
        );
        c.deadline_ns = 10;
        // SAFETY: NULL strings.
        let e = unsafe { check_config(&c) }.unwrap_err();
        assert!(e.message.contains("deadline_ns = 10"), "{}", e.message);
    }

    #[test]
    fn run_refuses_null_pointers_and_a_backend_without_read() {
        // SAFETY: NULL pointers are the case under test.
        let code = unsafe {
            omm_bridge_run(
                std::ptr::null(),
                std::ptr::null(),
                std::ptr::null(),
                std::ptr::null_mut(),
            )
        };
        assert_eq!(code, OMM_BRIDGE_ERR_INVALID_ARGUMENT);
        let mut cfg = default_config();
        cfg.handle_signals = 0;
        let vt = BackendVtable {
            user: std::ptr::null_mut(),
            read: None,
            write: None,
            advance: None,
            status_bits: None,
        };
        // SAFETY: valid structs.
        let code = unsafe { omm_bridge_run(&cfg, &vt, std::ptr::null(), std::ptr::null_mut()) };
        assert_eq!(code, OMM_BRIDGE_ERR_INVALID_ARGUMENT);
    }
}
