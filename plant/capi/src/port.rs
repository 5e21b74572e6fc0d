//! The port API, for bridges that own their cycle (an EtherCAT master's
//! distributed clock, a CAN SYNC, a vendor SDK's callback): each cycle the
//! bridge publishes its state ([`omm_bridge_port_publish`]) and waits, up to
//! a timeout of its choosing, for the command answering it
//! ([`omm_bridge_port_wait_command`]), which hands back the actuation
//! already judged by the runtime's rules:
//!
//! * the command for the state arrived ⇒ it is judged (`Hold`, an unknown
//!   mode, a non-finite value, or — except in lockstep — `now >
//!   valid_until_ns` ⇒ the safe state);
//! * it did not arrive in time ⇒ [`crate::OMM_BRIDGE_TIMEOUT`], and the
//!   newest command received so far stays in force while it is valid, else
//!   the safe state (lockstep: the safe state);
//! * the next published state carries `applied_command_seq` and the safe
//!   bit of that actuation.
//!
//! The port also keeps the runtime's counters and round-trip histogram and
//! writes the same outputs when it is closed. Opening it cleans dead nodes
//! and refuses a robot another plant or bridge serves.

use crate::runtime::{
    check_config, check_report_ptr, Config, Latency, Report, Stats, OMM_BRIDGE_MODE_LOCKSTEP,
};
use crate::{guard, Error, OMM_BRIDGE_ERR_IO, OMM_BRIDGE_ERR_ROBOT_TAKEN, OMM_BRIDGE_OK};
use omm_plant::bridge::{judge, BridgeStats, Link, StampRing, Verdict};
use omm_plant::Actuation;
use omm_shared::abi::{
    command_service, qos, state_service, Command, PlantState, STATUS_SAFE_STATE,
};
use omm_shared::ipc::{self, monotonic_ns, Channel, Ipc, Receiver, SendError, Sender};
use omm_shared::latency::LatencyHistogram;
use omm_shared::trust::PeerGate;
use std::ffi::c_int;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Verdict: the command was applied.
pub const OMM_BRIDGE_VERDICT_APPLY: u32 = 0;
/// Verdict: no command yet ⇒ safe state.
pub const OMM_BRIDGE_VERDICT_NO_COMMAND: u32 = 1;
/// Verdict: `Hold` (or an unknown mode) ⇒ safe state.
pub const OMM_BRIDGE_VERDICT_HOLD: u32 = 2;
/// Verdict: past `valid_until_ns` ⇒ safe state.
pub const OMM_BRIDGE_VERDICT_STALE: u32 = 3;
/// Verdict: a non-finite value ⇒ safe state.
pub const OMM_BRIDGE_VERDICT_NON_FINITE: u32 = 4;

/// The `OMM_BRIDGE_VERDICT_*` code of a verdict.
pub fn verdict_code(v: Verdict) -> u32 {
    match v {
        Verdict::Apply => OMM_BRIDGE_VERDICT_APPLY,
        Verdict::NoCommand => OMM_BRIDGE_VERDICT_NO_COMMAND,
        Verdict::Hold => OMM_BRIDGE_VERDICT_HOLD,
        Verdict::Stale => OMM_BRIDGE_VERDICT_STALE,
        Verdict::NonFinite => OMM_BRIDGE_VERDICT_NON_FINITE,
    }
}

/// Ring of publish stamps (as the runtime's).
const RING: usize = 4096;

/// An open port (C `omm_bridge_port`, opaque).
pub struct Port {
    mode: u32,
    robot: String,
    period_ns: u64,
    out_dir: Option<PathBuf>,
    check_expiry: bool,
    state_tx: Sender<PlantState>,
    cmd_rx: Receiver<Command>,
    /// Accepts commands only from the controller it armed with (`omm_shared::trust`).
    cmd_gate: PeerGate,
    seq: u64,
    last_sim_time_ns: u64,
    applied: u64,
    safe: bool,
    last_cmd: Option<Command>,
    ring: StampRing,
    /// Publish stamps by `seq & (RING - 1)`, for the sense-to-actuate delay.
    stamps: Box<[(u64, u64)]>,
    paced: bool,
    last_handed_seq: u64,
    stats: BridgeStats,
    round_trip: LatencyHistogram,
    sense_to_actuate: LatencyHistogram,
    t0: u64,
    // Declared last: dropped after the ports.
    state_ch: Channel<PlantState>,
    cmd_ch: Channel<Command>,
    _node: iceoryx2::node::Node<Ipc>,
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Port")
            .field("robot", &self.robot)
            .field("seq", &self.seq)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Port {
    /// Opens the robot's services as a plant (see the module docs).
    /// Not real-time safe.
    pub fn open(cfg: &Config) -> Result<Self, Error> {
        // SAFETY: the strings of a Config are NULL or NUL-terminated (the
        // caller's contract, stated on omm_bridge_port_open).
        let checked = unsafe { check_config(cfg) }?;
        let robot = checked.bridge.robot.clone();
        ipc::init_logging();
        let icfg = ipc::config()?;
        ipc::cleanup_dead_nodes(&icfg);
        let node = ipc::create_node(&format!("omm-plant-{robot}"), &icfg)?;
        let state_ch =
            Channel::<PlantState>::open(&node, &state_service(&robot), qos::MAX_PUBLISHERS)?;
        let cmd_ch =
            Channel::<Command>::open(&node, &command_service(&robot), qos::COMMAND_MAX_PUBLISHERS)?;
        let taken = || {
            Error::new(
                OMM_BRIDGE_ERR_ROBOT_TAKEN,
                format!(
                    "another plant or bridge owns robot {robot} (omm/{robot}/state already has a publisher)"
                ),
            )
        };
        if state_ch.number_of_publishers() > 0 {
            return Err(taken());
        }
        let state_tx = state_ch.sender()?;
        // Checked again with ours in place, for two starting at once.
        if state_ch.number_of_publishers() > 1 {
            return Err(taken());
        }
        let cmd_rx = cmd_ch.receiver()?;
        if let Some(d) = &checked.out_dir {
            std::fs::create_dir_all(d.join("plant")).map_err(|e| {
                Error::new(OMM_BRIDGE_ERR_IO, format!("out_dir: {}: {e}", d.display()))
            })?;
        }
        Ok(Self {
            mode: cfg.mode,
            robot,
            period_ns: checked.bridge.period_ns,
            out_dir: checked.out_dir,
            check_expiry: cfg.mode != OMM_BRIDGE_MODE_LOCKSTEP,
            state_tx,
            cmd_rx,
            cmd_gate: PeerGate::new(3 * checked.bridge.period_ns),
            seq: 0,
            last_sim_time_ns: 0,
            applied: 0,
            safe: true,
            last_cmd: None,
            ring: StampRing::new(RING),
            stamps: vec![(0, 0); RING].into_boxed_slice(),
            paced: cfg.mode == crate::runtime::OMM_BRIDGE_MODE_PACED,
            last_handed_seq: 0,
            stats: BridgeStats::default(),
            round_trip: LatencyHistogram::new(),
            sense_to_actuate: LatencyHistogram::new(),
            t0: monotonic_ns(),
            state_ch,
            cmd_ch,
            _node: node,
        })
    }

    /// Publishes `state` with the next seq; fills in `seq`, `stamp_ns`,
    /// `applied_command_seq` and the safe bit (the caller's `status` bits
    /// are kept). Real-time safe.
    pub fn publish(&mut self, state: &mut PlantState) -> Result<(), SendError> {
        self.seq += 1;
        state.seq = self.seq;
        state.applied_command_seq = self.applied;
        state.status =
            (state.status & !STATUS_SAFE_STATE) | if self.safe { STATUS_SAFE_STATE } else { 0 };
        state._pad = 0;
        state.stamp_ns = monotonic_ns();
        self.last_sim_time_ns = state.sim_time_ns;
        self.ring.published(state.seq, state.stamp_ns);
        self.stamps[(state.seq as usize) & (RING - 1)] = (state.seq, state.stamp_ns);
        self.stats.states_published += 1;
        self.state_tx
            .send(state)
            .inspect_err(|_| self.stats.send_errors += 1)
    }

    fn book(&mut self, cmd: &Command, now_ns: u64) {
        self.stats.commands_received += 1;
        match self.ring.link(cmd.state_seq, now_ns) {
            Link::First(rtt) => {
                self.stats.states_answered += 1;
                self.round_trip.record(rtt);
            }
            Link::Unmatched => self.stats.unmatched_commands += 1,
            Link::Repeat | Link::Old | Link::NoState => {}
        }
    }

    /// Waits up to `timeout_ns` for the command with `state_seq == k` and
    /// returns the judged actuation, the verdict and whether it arrived.
    /// Real-time safe (a `ppoll` on the command event).
    pub fn wait_command(
        &mut self,
        k: u64,
        timeout_ns: u64,
    ) -> (Actuation, Verdict, Option<Command>) {
        let deadline = monotonic_ns().saturating_add(timeout_ns);
        let mut found = None;
        let mut now;
        loop {
            let got =
                self.cmd_rx
                    .newest_gated(&mut self.cmd_gate, monotonic_ns(), Command::is_finite);
            self.stats.foreign_commands = self.cmd_gate.foreign();
            self.stats.command_publisher_changes = self.cmd_gate.rearms();
            if let Some(c) = got {
                now = monotonic_ns();
                self.book(&c, now);
                // Newest wins (a restarted controller starts again at seq 1).
                self.last_cmd = Some(c);
                if c.state_seq == k {
                    found = Some(c);
                    break;
                }
                self.stats.discarded_commands += 1;
            }
            now = monotonic_ns();
            if now >= deadline {
                break;
            }
            self.cmd_rx.wait(Duration::from_nanos(deadline - now));
        }
        self.stats.cycles += 1;
        let in_force = match found {
            Some(c) => Some(c),
            None => {
                self.stats.lockstep_timeouts += 1;
                if self.paced {
                    if self.controller_present() {
                        self.stats.late_answers += 1;
                    } else {
                        self.stats.unanswered_periods += 1;
                    }
                }
                // Late: the newest command stays in force while valid
                // (lockstep: the step gets the safe state).
                if self.check_expiry {
                    self.last_cmd
                } else {
                    None
                }
            }
        };
        let verdict = judge(in_force.as_ref(), now, self.check_expiry);
        let act = match verdict {
            Verdict::Apply => {
                let c = in_force.expect("Apply implies a command");
                self.applied = c.seq;
                self.safe = false;
                if c.seq != self.last_handed_seq {
                    self.last_handed_seq = c.seq;
                    let (seq, stamp) = self.stamps[(c.state_seq as usize) & (RING - 1)];
                    if seq == c.state_seq && seq != 0 {
                        self.sense_to_actuate.record(now.saturating_sub(stamp));
                    }
                }
                Actuation::from_command(&c)
            }
            v => {
                self.stats.safe_state_cycles += 1;
                self.safe = true;
                self.applied = 0;
                match v {
                    Verdict::Hold => {
                        self.stats.hold_commands += 1;
                        self.applied = in_force.map_or(0, |c| c.seq);
                    }
                    Verdict::Stale => self.stats.stale_commands += 1,
                    Verdict::NonFinite => self.stats.non_finite_commands += 1,
                    _ => {}
                }
                Actuation::SAFE
            }
        };
        (act, verdict, found)
    }

    /// A controller is connected (it publishes commands and listens to the
    /// state). Real-time safe.
    pub fn controller_present(&self) -> bool {
        self.cmd_ch.number_of_publishers() > 0
            && self.state_ch.number_of_subscribers() > 0
            && self.state_ch.number_of_listeners() > 0
    }

    /// The report so far.
    pub fn report(&self) -> Report {
        Report {
            struct_size: size_of::<Report>() as u32,
            mode: self.mode,
            stats: Stats::from(&self.stats),
            round_trip: Latency::from(self.round_trip.percentiles()),
            sense_to_actuate: Latency::from(self.sense_to_actuate.percentiles()),
            sim_time_s: self.last_sim_time_ns as f64 * 1e-9,
            wall_s: monotonic_ns().saturating_sub(self.t0) as f64 * 1e-9,
        }
    }

    /// Writes `DIR/plant/summary.json` and `DIR/plant/round_trip.hgrm` (the
    /// keys of the runtime's summary, `"api": "port"`). Not real-time safe.
    pub fn write_outputs(&self, dir: &Path) -> Result<(), Error> {
        let io = |p: &Path, e: std::io::Error| {
            Error::new(OMM_BRIDGE_ERR_IO, format!("{}: {e}", p.display()))
        };
        let dir = dir.join("plant");
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let r = self.report();
        let s = &self.stats;
        let mode = crate::runtime::mode_of(self.mode)?.name();
        let summary = serde_json::json!({
            "api": "port",
            "mode": mode,
            "robot": self.robot,
            "period_ns": self.period_ns,
            "cycles": s.cycles,
            "overruns": s.overruns,
            "late_answers": s.late_answers,
            "unanswered_periods": s.unanswered_periods,
            "safe_state_cycles": s.safe_state_cycles,
            "stale_commands": s.stale_commands,
            "hold_commands": s.hold_commands,
            "non_finite_commands": s.non_finite_commands,
            "commands_received": s.commands_received,
            "states_answered": s.states_answered,
            "unmatched_commands": s.unmatched_commands,
            "discarded_commands": s.discarded_commands,
            "foreign_commands": s.foreign_commands,
            "command_publisher_changes": s.command_publisher_changes,
            "wait_timeouts": s.lockstep_timeouts,
            "states_published": s.states_published,
            "send_errors": s.send_errors,
            "latency_ns": {
                "round_trip": self.round_trip.percentiles(),
                "sense_to_actuate": self.sense_to_actuate.percentiles(),
            },
            "sim_time_s": r.sim_time_s,
            "wall_s": r.wall_s,
        });
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).expect("a JSON value serialises") + "\n";
        std::fs::write(&path, text).map_err(|e| io(&path, e))?;
        let hgrm = dir.join("round_trip.hgrm");
        self.round_trip.write_hgrm(&hgrm).map_err(|e| io(&hgrm, e))
    }
}

/// Opens a port for `cfg->robot` (fields used: `struct_size`, `robot`,
/// `mode` — lockstep does not check `valid_until_ns` —, `period_ns` and
/// `out_dir`, written at close; the others are validated and ignored: the
/// caller owns its thread). Returns NULL on failure (code and message:
/// `omm_bridge_last_error()`; `code` receives the status when not NULL).
/// Not real-time safe.
///
/// # Safety
/// `cfg` points to a valid `omm_bridge_config`; `code` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_open(cfg: *const Config, code: *mut c_int) -> *mut Port {
    let mut port = std::ptr::null_mut();
    let rc = guard(|| {
        if cfg.is_null() {
            return Err(Error::invalid("omm_bridge_port_open: cfg is NULL"));
        }
        // SAFETY: non-NULL, the caller's contract.
        let p = Port::open(unsafe { &*cfg })?;
        port = Box::into_raw(Box::new(p));
        Ok(OMM_BRIDGE_OK)
    });
    if !code.is_null() {
        // SAFETY: non-NULL, the caller's contract.
        unsafe { *code = rc };
    }
    port
}

/// Publishes `*state` (the caller fills `sim_time_ns`, `q`, `qd`, `wheel`,
/// `wheel_rate` and its device bits in `status`); the port writes `seq`
/// (+1 from 1), `stamp_ns`, `applied_command_seq` and the safe bit of the
/// last actuation it handed out back into `*state`. Returns `OMM_BRIDGE_OK`
/// or `OMM_BRIDGE_ERR_IPC` (a failed send, counted in `send_errors`).
///
/// Real-time safe: no allocation, no lock (also on the failure path).
///
/// # Safety
/// `port` is an open port; `state` points to a writable `omm_PlantState`.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_publish(port: *mut Port, state: *mut PlantState) -> c_int {
    guard(|| {
        if port.is_null() || state.is_null() {
            return Err(Error::invalid(
                "omm_bridge_port_publish: port and state must not be NULL",
            ));
        }
        // SAFETY: non-NULL, the caller's contract.
        let (p, s) = unsafe { (&mut *port, &mut *state) };
        Ok(match p.publish(s) {
            Ok(()) => OMM_BRIDGE_OK,
            // No message: that would allocate in the cycle.
            Err(SendError) => crate::OMM_BRIDGE_ERR_IPC,
        })
    })
}

/// Waits up to `timeout_ns` (0 = just look) for the command answering
/// state `state_seq` and writes the actuation to apply into `*act`:
/// `OMM_BRIDGE_OK` when that command arrived (judged: `Hold`, non-finite,
/// or past `valid_until_ns` except in lockstep ⇒ zeros), `OMM_BRIDGE_TIMEOUT`
/// when not (the newest command while valid, else zeros; lockstep: zeros).
/// `verdict` (may be NULL) receives an `OMM_BRIDGE_VERDICT_*`; `cmd` (may be
/// NULL) the command that answered, when it arrived.
///
/// Real-time safe: no allocation, no lock (a `ppoll` on the command event).
///
/// # Safety
/// `port` is an open port; `act` is writable; `verdict` and `cmd` are NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_wait_command(
    port: *mut Port,
    state_seq: u64,
    timeout_ns: u64,
    act: *mut crate::runtime::CActuation,
    verdict: *mut u32,
    cmd: *mut Command,
) -> c_int {
    guard(|| {
        if port.is_null() || act.is_null() {
            return Err(Error::invalid(
                "omm_bridge_port_wait_command: port and act must not be NULL",
            ));
        }
        // SAFETY: non-NULL, the caller's contract.
        let p = unsafe { &mut *port };
        let (a, v, found) = p.wait_command(state_seq, timeout_ns);
        // SAFETY: non-NULL / NULL-checked, the caller's contract.
        unsafe {
            *act = crate::runtime::CActuation::from(&a);
            if !verdict.is_null() {
                *verdict = verdict_code(v);
            }
            if let (false, Some(c)) = (cmd.is_null(), found) {
                *cmd = c;
            }
        }
        Ok(if found.is_some() {
            OMM_BRIDGE_OK
        } else {
            crate::OMM_BRIDGE_TIMEOUT
        })
    })
}

/// 1 when a controller is connected to the robot (it publishes commands
/// and listens to the state), 0 when not or `port` is NULL. Real-time safe.
///
/// # Safety
/// `port` is NULL or an open port.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_controller_present(port: *const Port) -> c_int {
    guard(|| {
        if port.is_null() {
            return Ok(0);
        }
        // SAFETY: non-NULL, the caller's contract.
        Ok(c_int::from(unsafe { &*port }.controller_present()))
    })
}

/// Fills `*report` (its `struct_size` set) with the counters and
/// percentiles so far. Not real-time safe (reads the histogram's
/// percentiles).
///
/// # Safety
/// `port` is an open port; `report` is writable.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_report(port: *const Port, report: *mut Report) -> c_int {
    guard(|| {
        if port.is_null() || report.is_null() {
            return Err(Error::invalid(
                "omm_bridge_port_report: port and report must not be NULL",
            ));
        }
        check_report_ptr(report)?;
        // SAFETY: non-NULL, the caller's contract.
        unsafe { *report = (*port).report() };
        Ok(OMM_BRIDGE_OK)
    })
}

/// Closes the port: fills `*report` (when not NULL, its `struct_size`
/// set), writes the outputs (when the config named `out_dir`) and frees
/// everything. The port is gone even when this returns an error
/// (`OMM_BRIDGE_ERR_IO`: the outputs could not be written). NULL: no-op.
/// Not real-time safe.
///
/// # Safety
/// `port` is NULL or an open port, not used afterwards; `report` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn omm_bridge_port_close(port: *mut Port, report: *mut Report) -> c_int {
    guard(|| {
        if port.is_null() {
            return Ok(OMM_BRIDGE_OK);
        }
        // SAFETY: from Box::into_raw in omm_bridge_port_open, the caller's contract.
        let p = unsafe { Box::from_raw(port) };
        check_report_ptr(report)?;
        if !report.is_null() {
            // SAFETY: non-NULL, the caller's contract.
            unsafe { *report = p.report() };
        }
        match &p.out_dir {
            Some(d) => p.write_outputs(d).map(|()| OMM_BRIDGE_OK),
            None => Ok(OMM_BRIDGE_OK),
        }
    })
}
