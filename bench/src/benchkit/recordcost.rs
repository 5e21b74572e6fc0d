//! The flight recorder's cost (`omm bench`, `record_cost.md` and
//! `record_cost.json`): the time of one controller cycle
//! (`Controller::cycle`: safety, law, publish, and with the recorder the
//! copy of the cycle into the ring) without and with the recorder, in
//! interleaved windows of the same run (A, B, B, A, …), in closed loop with
//! the simulated robot; the writer thread drains the ring into an MCAP file
//! meanwhile, as in `omm-controller`. Then the size of that file per hour
//! at 1 kHz, and the speed of `omm replay` over it.

use super::hist::{new_hist, Hist};
use omm_controller::recorder::CycleRecorder;
use omm_controller::replay::{replay, ReplayOptions};
use omm_controller::runtime::{Controller, LoopConfig, MonotonicClock, Ports};
use omm_controller::safety::SafetyConfig;
use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::abi::{Command, ControllerStatus, PlantState};
use omm_shared::ipc::monotonic_ns;
use omm_shared::record::file::{Recorder, RecorderTiming, RunInfo};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Ports that publish nowhere (the bench times the cycle, not IPC).
#[derive(Debug, Default)]
struct NullPorts;

impl Ports for NullPorts {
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
}

struct Loop {
    ctl: Controller<NullPorts, MonotonicClock>,
    plant: SimPlant,
}

impl Loop {
    fn new(s: &Scenario) -> Result<Self, String> {
        let law = ArmLaw::new(
            LawConfig::new(
                ControllerKind::Ahc,
                &s.controller,
                &s.trajectory,
                s.period_s,
            )
            .map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())?;
        let ctl = Controller::new(
            NullPorts,
            MonotonicClock,
            LoopConfig {
                mode: omm_shared::timing::TimingMode::Lockstep,
                period_ns: 1_000_000,
                command_validity_ns: 3_000_000,
                lockstep_timeout_ns: 1_000_000_000,
                status_every: 100,
                max_periods: None,
                alloc_warmup_cycles: u64::MAX,
                log_every: 10,
                log_rows: 1,
                settle_s: s.settle_s,
            },
            law,
            SafetyConfig {
                state_timeout_ns: 1_000_000_000,
                rearm_good_states: 10,
                limits: Default::default(),
            },
            None,
        );
        let plant = SimPlant::new(&s.plant, &s.initial, s.period_s).map_err(|e| e.to_string())?;
        Ok(Self { ctl, plant })
    }

    /// `n` cycles, each timed alone into `h` (the plant step is not timed).
    fn run(&mut self, n: usize, seq: &mut u64, h: Option<&mut Hist>) {
        let mut h = h;
        for _ in 0..n {
            let mut st = self.plant.state();
            *seq += 1;
            st.seq = *seq;
            st.stamp_ns = monotonic_ns();
            let t0 = monotonic_ns();
            let cmd = std::hint::black_box(self.ctl.cycle(t0, Some(st)));
            let t1 = monotonic_ns();
            if let Some(h) = h.as_mut() {
                h.saturating_record((t1 - t0).max(1));
            }
            self.plant.step(&Actuation::from_command(&cmd));
        }
    }
}

/// What was measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordCost {
    /// Windows per configuration.
    pub windows: usize,
    /// Cycles per window.
    pub cycles_per_window: usize,
    /// Cycle time without the recorder [ns]: p50, p99, p99.9.
    pub without_ns: [u64; 3],
    /// With the recorder [ns].
    pub with_ns: [u64; 3],
    /// Cycles recorded and the MCAP bytes written for them.
    pub recorded_cycles: u64,
    /// Bytes of the MCAP file.
    pub mcap_bytes: u64,
    /// MCAP bytes per hour at 1 kHz [MB = 1e6 B].
    pub mb_per_hour_1khz: f64,
    /// Replay: cycles per second of wall time.
    pub replay_cycles_per_s: f64,
    /// Replay: all commands identical.
    pub replay_identical: bool,
}

fn pct(h: &Hist) -> [u64; 3] {
    [
        h.value_at_quantile(0.5),
        h.value_at_quantile(0.99),
        h.value_at_quantile(0.999),
    ]
}

/// Measures (`windows` × `n` cycles per configuration) in `dir/record-cost/`.
pub fn measure(dir: &Path, windows: usize, n: usize) -> Result<RecordCost, String> {
    let s = Scenario::paper();
    let rdir = dir.join("record-cost");
    std::fs::create_dir_all(&rdir).map_err(|e| format!("{}: {e}", rdir.display()))?;
    let mut a = Loop::new(&s)?;
    let mut b = Loop::new(&s)?;
    let rec = CycleRecorder::create(&rdir, 16_384, 16).map_err(|e| e.to_string())?;
    // The configuration replay rebuilds the loop above from.
    let cfg = omm_controller::config::ControllerConfig {
        mode: omm_shared::timing::TimingMode::Lockstep,
        lockstep_timeout_ms: 1000,
        rearm_good_states: 10,
        ..Default::default()
    };
    let mut meta = std::collections::BTreeMap::new();
    for (k, v) in [
        ("program", "omm-controller".to_string()),
        ("mode", "lockstep".to_string()),
        ("log_every", "10".to_string()),
        ("settle_s", s.settle_s.to_string()),
        (
            "config_toml",
            toml::to_string(&cfg).map_err(|e| e.to_string())?,
        ),
        (
            "scenario_toml",
            toml::to_string(&s).map_err(|e| e.to_string())?,
        ),
    ] {
        meta.insert(k.to_string(), v);
    }
    let info = RunInfo {
        metadata: meta,
        attachments: Vec::new(),
    };
    // The process's writer thread (`start_writer`) minus the CSV, counting
    // the cycle records it has written, so each window can wait for it.
    let written = Arc::new(AtomicU64::new(0));
    let counter = written.clone();
    let mcap = rdir.join(omm_controller::recorder::files::MCAP);
    let writer = Recorder::start(
        &mcap,
        rec.sources(),
        &info,
        RecorderTiming::default(),
        Box::new(move |ch, _| {
            if ch == 0 {
                counter.fetch_add(1, Ordering::Relaxed);
            }
        }),
    )?;
    b.ctl.set_recorder(rec);
    let (mut ha, mut hb) = (new_hist(), new_hist());
    let (mut sa, mut sb) = (0u64, 0u64);
    for w in 0..windows {
        if w % 2 == 0 {
            a.run(n, &mut sa, Some(&mut ha));
            b.run(n, &mut sb, Some(&mut hb));
        } else {
            b.run(n, &mut sb, Some(&mut hb));
            a.run(n, &mut sa, Some(&mut ha));
        }
        // The writer thread drains at its own pace, as in the process; the
        // cycles here run ~500× faster than 1 kHz, so wait until it has
        // caught up (on a loaded machine it could otherwise fall a whole
        // ring behind, lose records, and the replay below would refuse the gap).
        let t0 = std::time::Instant::now();
        while written.load(Ordering::Relaxed) < sb {
            if t0.elapsed() > std::time::Duration::from_secs(60) {
                return Err(format!(
                    "flight-recorder cost: the writer thread wrote {} of {sb} cycle records in 60 s",
                    written.load(Ordering::Relaxed)
                ));
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }
    b.ctl.shutdown();
    let wr = writer.finish();
    if let Some(e) = wr.error {
        return Err(e);
    }
    let recorded = sb + 1;
    let t0 = std::time::Instant::now();
    let r = replay(&mcap, &ReplayOptions::default())?;
    let wall = t0.elapsed().as_secs_f64();
    Ok(RecordCost {
        windows,
        cycles_per_window: n,
        without_ns: pct(&ha),
        with_ns: pct(&hb),
        recorded_cycles: recorded,
        mcap_bytes: wr.bytes,
        mb_per_hour_1khz: wr.bytes as f64 / recorded as f64 * 3.6e6 / 1e6,
        replay_cycles_per_s: r.commands as f64 / wall,
        replay_identical: r.commands == r.identical && r.commands == recorded,
    })
}

/// The Markdown section.
pub fn table(c: &RecordCost) -> String {
    let mut s = String::new();
    writeln!(
        s,
        "| controller cycle (AHC, in process) | p50 [ns] | p99 [ns] | p99.9 [ns] |\n|---|---|---|---|"
    )
    .unwrap();
    for (label, v) in [
        ("without recorder", c.without_ns),
        ("with recorder", c.with_ns),
    ] {
        writeln!(s, "| {label} | {} | {} | {} |", v[0], v[1], v[2]).unwrap();
    }
    let ratio = |i: usize| c.with_ns[i] as f64 / c.without_ns[i].max(1) as f64;
    writeln!(
        s,
        "| ratio with / without | {:.2} | {:.2} | {:.2} |\n",
        ratio(0),
        ratio(1),
        ratio(2)
    )
    .unwrap();
    writeln!(
        s,
        "{} interleaved windows of {} cycles each per configuration. Record: {} cycles, {} bytes of MCAP = {:.0} MB per hour at 1 kHz. Replay: {:.0} cycles/s ({:.0}× real time at 1 kHz), {}.",
        c.windows,
        c.cycles_per_window,
        c.recorded_cycles,
        c.mcap_bytes,
        c.mb_per_hour_1khz,
        c.replay_cycles_per_s,
        c.replay_cycles_per_s / 1000.0,
        if c.replay_identical { "every command identical" } else { "NOT identical" }
    )
    .unwrap();
    s
}

/// Measures, prints the section and writes `record_cost.json` and `record_cost.md` into `dir`.
pub fn report(dir: &Path, windows: usize, n: usize) -> Result<RecordCost, String> {
    let c = measure(dir, windows, n)?;
    let md = table(&c);
    println!("omm bench: flight recorder\n{md}");
    let json = serde_json::to_string_pretty(&c).map_err(|e| e.to_string())? + "\n";
    for (name, text) in [("record_cost.json", json), ("record_cost.md", md)] {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(c)
}
