//! Deterministic replay of a controller record (`omm replay FILE.mcap`).
//!
//! The law, the safety state machine and the trajectory follower are a pure
//! function of the configuration and of what each cycle read: the instant
//! it read the state, the state (if any), the trajectory messages it took
//! and the instant it published. The record holds all of it, and the
//! configuration and scenario too, so [`replay`] rebuilds the controller
//! from the file, runs [`Controller::cycle`] over the recorded inputs and
//! compares every command it produces with the recorded one, bit for bit.
//! It works the same on realtime runs (with their Holds, re-arms and
//! repeated commands) as on lockstep and paced runs.

use crate::config::{ControllerConfig, Mode, Reference};
use crate::law::{ArmLaw, LawConfig};
use crate::runtime::{Clock, Controller, LoopConfig, LoopMode, Ports};
use crate::safety::SafetyConfig;
use omm_shared::abi::{Command, ControllerStatus, PlantState, Trajectory};
use omm_shared::record::file::{read_record, ReadInfo};
use omm_shared::record::{
    ControllerCycle, PlainRecord, TrajectoryEvent, CYCLE_RECEIVED, CYCLE_SHUTDOWN,
};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::collections::VecDeque;
use std::path::Path;

/// What to change before replaying (to see what a different law would have
/// done with the same inputs).
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Replace the recorded scenario (gains, trajectory) by this one.
    pub scenario: Option<Scenario>,
    /// Replace the recorded controller kind.
    pub controller: Option<ControllerKind>,
}

/// The first command that differs.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// Its cycle ([`ControllerCycle::seq`]).
    pub cycle: u64,
    /// The field (`arm_torque[1]`, `mode`, …).
    pub field: String,
    /// The recorded value.
    pub recorded: String,
    /// The replayed value.
    pub replayed: String,
}

/// The outcome of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// Commands replayed (one per recorded cycle, the final Hold included).
    pub commands: u64,
    /// Of those, bit-for-bit identical to the recorded ones.
    pub identical: u64,
    /// The first that is not.
    pub first_mismatch: Option<Mismatch>,
    /// Trajectory messages fed back.
    pub trajectories: u64,
    /// The recorded run's mode.
    pub mode: String,
    /// Why the file ended early, if it did (a killed run not yet recovered).
    pub cut_short: Option<String>,
    /// It ended at damage ([`ReadInfo::damaged`]): only the cycles before it
    /// were replayed.
    pub damaged: bool,
}

/// Fake clock: returns the instant the recorded cycle published.
#[derive(Debug, Default)]
struct ReplayClock(u64);

impl Clock for ReplayClock {
    fn now_ns(&mut self) -> u64 {
        self.0
    }
    fn sleep_until(&mut self, _abs_ns: u64) {}
}

/// Fake ports: hands out the recorded trajectory messages of the current cycle.
#[derive(Debug, Default)]
struct ReplayPorts {
    events: VecDeque<TrajectoryEvent>,
    cycle: u64,
    fed: u64,
}

impl Ports for ReplayPorts {
    fn newest_state(&mut self) -> Option<PlantState> {
        None
    }
    fn wait_state(&mut self, _timeout_ns: u64) -> bool {
        false
    }
    fn send_command(&mut self, _c: &Command) -> bool {
        true
    }
    fn send_status(&mut self, _s: &ControllerStatus) -> bool {
        true
    }
    fn next_trajectory(&mut self) -> Option<Trajectory> {
        match self.events.front() {
            Some(e) if e.cycle == self.cycle => {
                self.fed += 1;
                self.events.pop_front().map(|e| e.msg)
            }
            _ => None,
        }
    }
}

/// The recorded configuration and scenario (`omm.run` metadata).
pub fn recorded_setup(
    path: &Path,
    info: &ReadInfo,
) -> Result<(ControllerConfig, Scenario), String> {
    let p = path.display();
    let m = &info.run.metadata;
    if m.get("program").map(String::as_str) != Some("omm-controller") {
        return Err(format!(
            "{p}: not a controller record (program '{}'); replay needs <out>/controller/record.mcap",
            m.get("program").map_or("?", |s| s.as_str())
        ));
    }
    let cfg_text = m
        .get("config_toml")
        .ok_or_else(|| format!("{p}: metadata omm.run has no config_toml"))?;
    let cfg =
        ControllerConfig::from_recorded_toml(cfg_text, &format!("{p} (metadata config_toml)"))
            .map_err(|e| e.to_string())?;
    let scen_text = m
        .get("scenario_toml")
        .ok_or_else(|| format!("{p}: metadata omm.run has no scenario_toml"))?;
    let scenario =
        Scenario::from_recorded_toml(scen_text, &format!("{p} (metadata scenario_toml)"))
            .map_err(|e| e.to_string())?;
    Ok((cfg, scenario))
}

fn compare(cycle: u64, rec: &Command, rep: &Command) -> Option<Mismatch> {
    let m = |field: String, a: String, b: String| {
        Some(Mismatch {
            cycle,
            field,
            recorded: a,
            replayed: b,
        })
    };
    let ints = [
        ("seq", rec.seq, rep.seq),
        ("state_seq", rec.state_seq, rep.state_seq),
        ("stamp_ns", rec.stamp_ns, rep.stamp_ns),
        ("valid_until_ns", rec.valid_until_ns, rep.valid_until_ns),
        ("mode", u64::from(rec.mode), u64::from(rep.mode)),
    ];
    for (f, a, b) in ints {
        if a != b {
            return m(f.into(), a.to_string(), b.to_string());
        }
    }
    for i in 0..6 {
        let (a, b) = (rec.wheel_rate[i], rep.wheel_rate[i]);
        if a.to_bits() != b.to_bits() {
            return m(
                format!("wheel_rate[{i}]"),
                format!("{a:e}"),
                format!("{b:e}"),
            );
        }
    }
    for i in 0..3 {
        let (a, b) = (rec.arm_torque[i], rep.arm_torque[i]);
        if a.to_bits() != b.to_bits() {
            return m(
                format!("arm_torque[{i}]"),
                format!("{a:e}"),
                format!("{b:e}"),
            );
        }
    }
    None
}

/// Replays the controller record `path` (see the module docs).
pub fn replay(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, String> {
    let p = path.display().to_string();
    // Pass 1: the run's description and the trajectory messages.
    let mut events = Vec::new();
    let info = read_record(path, |m| {
        if m.topic == TrajectoryEvent::TOPIC {
            let e = TrajectoryEvent::from_bytes(m.record).ok_or_else(|| {
                format!(
                    "{} message of {} bytes, expected {}",
                    m.topic,
                    m.record.len(),
                    std::mem::size_of::<TrajectoryEvent>()
                )
            })?;
            events.push(e);
        }
        Ok(())
    })?;
    events.sort_by_key(|e| e.seq);
    let (cfg, recorded_scenario) = recorded_setup(path, &info)?;
    let scenario = opts.scenario.clone().unwrap_or(recorded_scenario);
    let kind = opts.controller.unwrap_or(cfg.controller);
    let period_s = cfg.period_ns as f64 * 1e-9;
    let law_cfg = LawConfig::new(kind, &scenario.controller, &scenario.trajectory, period_s)
        .map_err(|e| format!("{p}: scenario: {e}"))?;
    let law = ArmLaw::new(law_cfg).map_err(|e| format!("{p}: scenario: {e}"))?;
    let mode = match cfg.mode {
        Mode::Realtime => LoopMode::Realtime,
        Mode::Paced => LoopMode::Paced,
        Mode::Lockstep => LoopMode::Lockstep,
    };
    let loop_cfg = LoopConfig {
        mode,
        period_ns: cfg.period_ns,
        command_validity_ns: cfg.command_validity_ns(),
        lockstep_timeout_ns: cfg.lockstep_timeout_ms * 1_000_000,
        // As omm-controller: a status snapshot every cycle (not part of the comparison).
        status_every: 1,
        max_periods: None,
        alloc_warmup_cycles: u64::MAX,
        log_every: cfg.log.every,
        log_rows: 1,
        settle_s: scenario.settle_s,
    };
    let safety = SafetyConfig {
        state_timeout_ns: cfg.state_timeout_ns(),
        rearm_good_states: cfg.rearm_good_states,
        limits: cfg.limits,
    };
    let n_events = events.len() as u64;
    let ports = ReplayPorts {
        events: events.into(),
        ..ReplayPorts::default()
    };
    let mut ctl = Controller::new(ports, ReplayClock::default(), loop_cfg, law, safety, None);
    if cfg.reference == Reference::Trajectory {
        ctl.follow_trajectories(cfg.trajectory.limits());
    }
    // Pass 2: every cycle, in order.
    let mut report = ReplayReport {
        commands: 0,
        identical: 0,
        first_mismatch: None,
        trajectories: n_events,
        mode: cfg.mode.name().into(),
        cut_short: info.cut_short.clone(),
        damaged: info.damaged,
    };
    let mut expect = 1u64;
    read_record(path, |m| {
        if m.topic != ControllerCycle::TOPIC {
            return Ok(());
        }
        let c = ControllerCycle::from_bytes(m.record).ok_or_else(|| {
            format!(
                "{} message of {} bytes, expected {}",
                m.topic,
                m.record.len(),
                std::mem::size_of::<ControllerCycle>()
            )
        })?;
        if c.seq != expect {
            return Err(format!(
                "cycle {} follows cycle {}: the record lost cycles {}..{}, and replay needs every one",
                c.seq,
                expect - 1,
                expect,
                c.seq
            ));
        }
        expect += 1;
        ctl.clock_mut().0 = c.command.stamp_ns;
        ctl.ports_mut().cycle = c.seq;
        let out = if c.flags & CYCLE_SHUTDOWN != 0 {
            ctl.shutdown()
        } else {
            let received = (c.flags & CYCLE_RECEIVED != 0).then_some(c.state);
            ctl.cycle(c.t_read_ns, received)
        };
        report.commands += 1;
        match compare(c.seq, &c.command, &out) {
            None => report.identical += 1,
            Some(mm) => {
                if report.first_mismatch.is_none() {
                    report.first_mismatch = Some(mm);
                }
            }
        }
        Ok(())
    })?;
    if report.first_mismatch.is_none() && ctl.ports().fed != n_events {
        return Err(format!(
            "{p}: {} of {n_events} recorded trajectory messages were taken in replay: the record and this omm disagree",
            ctl.ports().fed
        ));
    }
    Ok(report)
}
