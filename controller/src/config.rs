//! Configuration of the `omm-controller` process (`config/controller.toml`).
//!
//! Every field has a documented default, a unit and a range. A file writes
//! every field (`config/controller.toml` does), or says `defaults = true`
//! to take the default of each field it leaves out (then an empty file is
//! the default configuration); a missing field is an error naming the file,
//! the field and its form. [`ControllerConfig::validate`] checks every value
//! and its error names the field and the valid range. Unknown fields are
//! rejected.
//! Command-line flags override the file (see `omm-controller --help`).
//!
//! Not real-time safe: loaded once before the loop.

use omm_shared::abi::{validate_robot_name, DEFAULT_ROBOT};
use omm_shared::scenario::ControllerKind;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

pub use omm_shared::timing::TimingMode;

/// Plausibility limits of the state: a value beyond them puts the
/// controller in `Hold` (`HOLD_OUT_OF_RANGE`). Set them to the robot's
/// envelope; the defaults only reject garbage (the paper scenario's start-up
/// transient reaches about 30 m/s, 150 rad/s and 625 rad/s at the wheels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest `|x|`, `|y|` [m] (default 1000); finite, > 0.
    pub position_m: f64,
    /// Largest `|θb|`, `|θ1|`, `|θ2|`, `|θ3|` [rad] (default 1000; wound-up
    /// angles are legal); finite, > 0.
    pub angle_rad: f64,
    /// Largest `|ẋ|`, `|ẏ|` [m/s] (default 100); finite, > 0.
    pub linear_rate_m_s: f64,
    /// Largest `|θ̇b|`, `|θ̇1|`, `|θ̇2|`, `|θ̇3|` [rad/s] (default 1000); finite, > 0.
    pub angular_rate_rad_s: f64,
    /// Largest measured wheel rate `|ζ̇_i|` [rad/s] (default 10000); finite, > 0.
    /// The accumulated wheel angles `ζ` are only checked for finiteness.
    pub wheel_rate_rad_s: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            position_m: 1000.0,
            angle_rad: 1000.0,
            linear_rate_m_s: 100.0,
            angular_rate_rad_s: 1000.0,
            wheel_rate_rad_s: 10_000.0,
        }
    }
}

/// The reference the controller follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Reference {
    /// The scenario's built-in trajectory (the paper's sinusoids).
    #[default]
    Scenario,
    /// `omm::Trajectory.v1` messages on `omm/<robot>/trajectory`; before the
    /// first one, the pose measured when the controller first armed.
    Trajectory,
}

impl Reference {
    /// Every reference (help texts list their names).
    pub const ALL: [Self; 2] = [Self::Scenario, Self::Trajectory];

    /// `"scenario"` or `"trajectory"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Scenario => "scenario",
            Self::Trajectory => "trajectory",
        }
    }

    /// Parses `scenario` / `trajectory`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "scenario" => Some(Self::Scenario),
            "trajectory" => Some(Self::Trajectory),
            _ => None,
        }
    }
}

/// Limits a received trajectory is checked against (a message that breaks
/// one is refused whole). Axis order `x, y, θb, θ1, θ2, θ3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Lowest position of each axis [m, m, rad, rad, rad, rad]
    /// (default −100 each); finite, in −1e6..=1e6, below `position_max`.
    pub position_min: [f64; 6],
    /// Highest position of each axis [m, m, rad, rad, rad, rad]
    /// (default 100 each); finite, in −1e6..=1e6, above `position_min`.
    pub position_max: [f64; 6],
    /// Largest rate of each axis [m/s, m/s, rad/s, rad/s, rad/s, rad/s]: the
    /// secant rate between consecutive points and any given `qd`
    /// (default 2 m/s, 2 m/s, 2 rad/s, 3 rad/s each arm joint); finite, in (0, 1e4].
    pub max_rate: [f64; 6],
    /// Largest distance of a first point at `time_from_start = 0` from the
    /// desired state [m, m, rad, rad, rad, rad] (default 0.05 each); finite, in 0..=1e3.
    pub max_jump: [f64; 6],
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            position_min: [-100.0; 6],
            position_max: [100.0; 6],
            max_rate: [2.0, 2.0, 2.0, 3.0, 3.0, 3.0],
            max_jump: [0.05; 6],
        }
    }
}

impl TrajectoryConfig {
    /// The follower's limits.
    pub fn limits(&self) -> crate::trajectory::TrajLimits {
        crate::trajectory::TrajLimits {
            position_min: self.position_min,
            position_max: self.position_max,
            max_rate: self.max_rate,
            max_jump: self.max_jump,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        const AXES: [&str; 6] = ["x", "y", "theta_b", "theta1", "theta2", "theta3"];
        for i in 0..6 {
            let (lo, hi) = (self.position_min[i], self.position_max[i]);
            for (name, v) in [("position_min", lo), ("position_max", hi)] {
                if !(v.is_finite() && (-1e6..=1e6).contains(&v)) {
                    return Err(field_err(
                        &format!("trajectory.{name}[{i}]"),
                        format!(
                            "({}) = {v} must be finite and in -1e6..=1e6 [m or rad]",
                            AXES[i]
                        ),
                    ));
                }
            }
            if lo >= hi {
                return Err(field_err(
                    &format!("trajectory.position_min[{i}]"),
                    format!(
                        "({}) = {lo} must be below trajectory.position_max[{i}] = {hi}",
                        AXES[i]
                    ),
                ));
            }
            let r = self.max_rate[i];
            if !(r.is_finite() && r > 0.0 && r <= 1e4) {
                return Err(field_err(
                    &format!("trajectory.max_rate[{i}]"),
                    format!(
                        "({}) = {r} must be finite and in (0, 1e4] [m/s or rad/s]",
                        AXES[i]
                    ),
                ));
            }
            let j = self.max_jump[i];
            if !(j.is_finite() && (0.0..=1e3).contains(&j)) {
                return Err(field_err(
                    &format!("trajectory.max_jump[{i}]"),
                    format!(
                        "({}) = {j} must be finite and in 0..=1e3 [m or rad]",
                        AXES[i]
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Trajectory log (`trajectory.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Log every N-th state (decimation; default 10, i.e. 100 Hz at 1 kHz); 1..=1_000_000.
    pub every: u32,
    /// Rows kept in memory when the recorder is off (`record.enabled =
    /// false`): a ring of the last N rows, preallocated for any run length
    /// (232 B each; default 30_000 = 5 min at 100 Hz); 1..=10_000_000. With
    /// the recorder on, `trajectory.csv` is derived from the record and
    /// complete.
    pub ring_rows: usize,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            every: 10,
            ring_rows: 30_000,
        }
    }
}

/// The flight recorder (`docs/recording.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Record every cycle to `<out>/controller/record.mcap` (default true).
    /// Off: no ring, no MCAP, and `trajectory.csv` keeps only the last
    /// `log.ring_rows` rows.
    pub enabled: bool,
    /// Cycles the ring file holds (default 16_384 = 16.4 s at 1 kHz,
    /// 11.5 MiB); 2_048..=4_194_304. It bounds how far the writer thread may
    /// fall behind before records are lost, and how much `omm record
    /// recover` can restore after a crash (everything since the last chunk
    /// written, which is at most 1 s old).
    pub ring_cycles: u64,
    /// Trajectory messages the trajectory ring holds (default 256, 2.4 MiB); 16..=65_536.
    pub ring_trajectories: u64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            ring_cycles: 16_384,
            ring_trajectories: 256,
        }
    }
}

/// Latency histograms and the interval log (`latency.hlog`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatencyConfig {
    /// Length of one interval of the interval log [ms] (default 1000); 10..=3_600_000.
    pub interval_ms: u64,
    /// Preallocated intervals in flight to the writer thread (default 4); 2..=1024.
    pub interval_slots: usize,
}

impl Default for LatencyConfig {
    fn default() -> Self {
        Self {
            interval_ms: 1000,
            interval_slots: 4,
        }
    }
}

/// The whole configuration of `omm-controller`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Robot name in the service names `omm/<robot>/…` (default `"robot0"`);
    /// 1..=64 characters of `[A-Za-z0-9_-]`. CLI `--robot`.
    pub robot: String,
    /// `"realtime"` (default), `"paced"` or `"lockstep"`. CLI `--mode`.
    pub mode: TimingMode,
    /// `"ahc"` (default), `"ctc"`, `"tde"` or `"ahc-tde"`. CLI `--controller`.
    pub controller: ControllerKind,
    /// `"paper"` (default, built in) or a scenario TOML file (gains,
    /// trajectory, settle time). CLI `--scenario`.
    pub scenario: String,
    /// `"scenario"` (default: the scenario's trajectory) or `"trajectory"`
    /// (messages on `omm/<robot>/trajectory`). CLI `--reference`.
    pub reference: Reference,
    /// Loop period [ns] (default 1_000_000 = 1 kHz); 100_000..=100_000_000
    /// (`omm_shared::timing`).
    pub period_ns: u64,
    /// Run length [s]; 0 = until SIGINT/SIGTERM (default 0); 0..=1e7.
    /// Realtime: wall-clock time. Lockstep: `duration_s / period` states answered.
    /// CLI `--duration`.
    pub duration_s: f64,
    /// Output directory; files go to `<out>/controller/`, refused when that
    /// holds files (CLI `--force` overrides). Default `""`: a fresh
    /// `out/controller/<UTC timestamp>/` (`omm_shared::outdir`). CLI `--out`.
    pub out: String,
    /// `SCHED_FIFO` priority of the loop thread (default 80); 0..=99, 0 = stay
    /// `SCHED_OTHER`. CLI `--priority`.
    pub priority: i32,
    /// CPU the loop thread is pinned to (default 1); -1 = no pinning; -1..=1023.
    /// CLI `--cpu N` or `--cpu none`.
    pub cpu: i64,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` before the loop (default true).
    pub lock_memory: bool,
    /// Stack of the loop thread touched before the loop [KiB] (default 256); 0..=4096.
    pub prefault_stack_kib: usize,
    /// Realtime: a state older than this many periods, or whose seq did not
    /// advance for as long, puts the controller in `Hold` (default 3); 1..=10_000.
    pub state_timeout_periods: u32,
    /// Lockstep: wait this long for the next state before `Hold` [ms]
    /// (default 1000; it is also the staleness bound in lockstep, where the
    /// plant, not the wall clock, sets the pace); 1..=600_000.
    pub lockstep_timeout_ms: u64,
    /// Consecutive good states needed to leave `Hold` (also at start-up)
    /// (default 10); 1..=1_000_000.
    pub rearm_good_states: u32,
    /// `Command.valid_until_ns = stamp_ns + this × period` (default 3); 1..=10_000.
    pub command_validity_periods: u32,
    /// Rate at which the telemetry thread publishes `ControllerStatus` from
    /// the loop's newest snapshot [Hz] (default 10); 0.1..=1000.
    pub status_rate_hz: f64,
    /// Cycles before the allocation counter is armed (connection set-up
    /// allocates on the first sends; default 1000); 0..=1_000_000_000.
    pub alloc_warmup_cycles: u64,
    /// Plausibility limits of the state.
    pub limits: Limits,
    /// Limits of received trajectories.
    pub trajectory: TrajectoryConfig,
    /// Trajectory log.
    pub log: LogConfig,
    /// Latency histograms.
    pub latency: LatencyConfig,
    /// The flight recorder.
    pub record: RecordConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            robot: DEFAULT_ROBOT.to_string(),
            mode: TimingMode::Realtime,
            controller: ControllerKind::Ahc,
            scenario: "paper".to_string(),
            reference: Reference::Scenario,
            period_ns: 1_000_000,
            duration_s: 0.0,
            out: String::new(),
            priority: 80,
            cpu: 1,
            lock_memory: true,
            prefault_stack_kib: 256,
            state_timeout_periods: 3,
            lockstep_timeout_ms: 1000,
            rearm_good_states: 10,
            command_validity_periods: 3,
            status_rate_hz: 10.0,
            alloc_warmup_cycles: 1000,
            limits: Limits::default(),
            trajectory: TrajectoryConfig::default(),
            log: LogConfig::default(),
            latency: LatencyConfig::default(),
            record: RecordConfig::default(),
        }
    }
}

/// A configuration error: where (file or command line), which field, why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The file, `"command line"` or `"defaults"`.
    pub origin: String,
    /// Field name (TOML path), empty when the whole file is unreadable.
    pub field: String,
    /// What is wrong, with the valid range.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}: {}", self.origin, self.message)
        } else {
            write!(f, "{}: {}: {}", self.origin, self.field, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

fn field_err(field: &str, message: String) -> ConfigError {
    ConfigError {
        origin: String::new(),
        field: field.to_string(),
        message,
    }
}

fn int_range<T: PartialOrd + fmt::Display + Copy>(
    field: &str,
    v: T,
    lo: T,
    hi: T,
    unit: &str,
) -> Result<(), ConfigError> {
    if v < lo || v > hi {
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" [{unit}]")
        };
        return Err(field_err(
            field,
            format!("= {v} is out of range: must be in {lo}..={hi}{unit}"),
        ));
    }
    Ok(())
}

fn positive(field: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(field_err(
            field,
            format!("= {v} must be finite and > 0 [{unit}]"),
        ));
    }
    Ok(())
}

impl ControllerConfig {
    /// Parses and validates TOML text; `origin` names it in errors.
    ///
    /// Every field must be written unless the file says `defaults = true`
    /// (`omm_shared::strict`: the check walks the serialised defaults, so
    /// every field of the structure is covered).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse(text, origin, true)
    }

    /// [`ControllerConfig::from_toml_str`] as if the text said `defaults =
    /// true`: for a configuration written by omm itself (a record's
    /// metadata), whose newer fields take their defaults.
    pub fn from_recorded_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse(text, origin, false)
    }

    fn parse(text: &str, origin: &str, strict: bool) -> Result<Self, ConfigError> {
        use omm_shared::strict;
        let err = |field: &str, message: String| ConfigError {
            origin: origin.to_string(),
            field: field.to_string(),
            message,
        };
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err("", strict::humanize(&e.to_string())))?;
        let defaults =
            strict::take_defaults(&mut table).map_err(|m| err(strict::DEFAULTS_KEY, m))?;
        if strict && !defaults {
            let reference =
                toml::Table::try_from(Self::default()).map_err(|e| err("", e.to_string()))?;
            if let Some(m) = strict::first_missing(&table, &reference, &[]) {
                return Err(err(&m.path, m.to_string()));
            }
        }
        let text = strict::without_defaults_line(text);
        let cfg: Self =
            toml::from_str(&text).map_err(|e| err("", strict::humanize(&e.to_string())))?;
        cfg.validate().map_err(|mut e| {
            e.origin = origin.to_string();
            e
        })?;
        Ok(cfg)
    }

    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            origin: origin.clone(),
            field: String::new(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Checks every field; the error names the field and its valid range
    /// (its `origin` is left empty for the caller to fill).
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_robot_name(&self.robot).map_err(|m| field_err("robot", m))?;
        if self.scenario.is_empty() {
            return Err(field_err(
                "scenario",
                "must be \"paper\" or a scenario file".into(),
            ));
        }
        int_range(
            "period_ns",
            self.period_ns,
            omm_shared::timing::PERIOD_NS_MIN,
            omm_shared::timing::PERIOD_NS_MAX,
            "ns",
        )?;
        if !(self.duration_s.is_finite() && (0.0..=1e7).contains(&self.duration_s)) {
            return Err(field_err(
                "duration_s",
                format!(
                    "= {} is out of range: must be in 0..=1e7 [s] (0 = until SIGINT/SIGTERM)",
                    self.duration_s
                ),
            ));
        }
        int_range("priority", self.priority, 0, 99, "")?;
        int_range("cpu", self.cpu, -1, 1023, "-1 = no pinning")?;
        int_range(
            "prefault_stack_kib",
            self.prefault_stack_kib,
            0,
            omm_shared::rt::MAX_PREFAULT_KIB,
            "KiB",
        )?;
        int_range(
            "state_timeout_periods",
            self.state_timeout_periods,
            1,
            10_000,
            "periods",
        )?;
        int_range(
            "lockstep_timeout_ms",
            self.lockstep_timeout_ms,
            1,
            600_000,
            "ms",
        )?;
        int_range(
            "rearm_good_states",
            self.rearm_good_states,
            1,
            1_000_000,
            "states",
        )?;
        int_range(
            "command_validity_periods",
            self.command_validity_periods,
            1,
            10_000,
            "periods",
        )?;
        if !self.status_rate_hz.is_finite() {
            return Err(field_err(
                "status_rate_hz",
                format!("= {} must be finite [Hz]", self.status_rate_hz),
            ));
        }
        int_range("status_rate_hz", self.status_rate_hz, 0.1, 1000.0, "Hz")?;
        int_range(
            "alloc_warmup_cycles",
            self.alloc_warmup_cycles,
            0,
            1_000_000_000,
            "cycles",
        )?;
        let l = &self.limits;
        positive("limits.position_m", l.position_m, "m")?;
        positive("limits.angle_rad", l.angle_rad, "rad")?;
        positive("limits.linear_rate_m_s", l.linear_rate_m_s, "m/s")?;
        positive("limits.angular_rate_rad_s", l.angular_rate_rad_s, "rad/s")?;
        positive("limits.wheel_rate_rad_s", l.wheel_rate_rad_s, "rad/s")?;
        self.trajectory.validate()?;
        int_range("log.every", self.log.every, 1, 1_000_000, "states")?;
        int_range("log.ring_rows", self.log.ring_rows, 1, 10_000_000, "rows")?;
        int_range(
            "record.ring_cycles",
            self.record.ring_cycles,
            2_048,
            4_194_304,
            "cycles",
        )?;
        int_range(
            "record.ring_trajectories",
            self.record.ring_trajectories,
            16,
            65_536,
            "messages",
        )?;
        int_range(
            "latency.interval_ms",
            self.latency.interval_ms,
            10,
            3_600_000,
            "ms",
        )?;
        int_range(
            "latency.interval_slots",
            self.latency.interval_slots,
            2,
            1024,
            "",
        )?;
        Ok(())
    }

    /// The pinning CPU, `None` for no pinning.
    pub fn cpu(&self) -> Option<usize> {
        usize::try_from(self.cpu).ok()
    }

    /// Staleness bound [ns]: `state_timeout_periods × period_ns` in realtime
    /// and paced mode, `lockstep_timeout_ms` in lockstep mode.
    pub fn state_timeout_ns(&self) -> u64 {
        match self.mode {
            TimingMode::Realtime | TimingMode::Paced => {
                u64::from(self.state_timeout_periods) * self.period_ns
            }
            TimingMode::Lockstep => self.lockstep_timeout_ms * 1_000_000,
        }
    }

    /// `valid_until_ns − stamp_ns` of every command [ns].
    pub fn command_validity_ns(&self) -> u64 {
        u64::from(self.command_validity_periods) * self.period_ns
    }

    /// Bounded run length in periods: cycles (realtime), states answered
    /// (lockstep; paced also stops after this many periods of wall time
    /// from its first state); `None` = unbounded.
    pub fn duration_periods(&self) -> Option<u64> {
        (self.duration_s > 0.0)
            .then(|| ((self.duration_s * 1e9 / self.period_ns as f64).round() as u64).max(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short file that takes the defaults of what it leaves out.
    fn partial(text: &str, origin: &str) -> Result<ControllerConfig, ConfigError> {
        ControllerConfig::from_toml_str(&format!("defaults = true\n{text}"), origin)
    }

    #[test]
    fn a_missing_field_is_named_unless_the_file_takes_the_defaults() {
        let e = ControllerConfig::from_toml_str("period_ns = 1000000\n", "c.toml").unwrap_err();
        let s = e.to_string();
        assert!(
            s.starts_with(&format!("c.toml: {}: is missing: expected ", e.field))
                && s.contains("defaults = true")
                && s.contains("limits"),
            "{s}"
        );
        let e = ControllerConfig::from_toml_str(
            &toml::to_string(&ControllerConfig::default())
                .unwrap()
                .replace("robot = \"robot0\"", ""),
            "c.toml",
        )
        .unwrap_err();
        assert_eq!(e.field, "robot");
        assert!(
            e.to_string()
                .contains("expected a string, e.g. `robot = \"robot0\"`"),
            "{e}"
        );
        // Every field of the shipped file, removed in turn, is named.
        let full = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/controller.toml"
        ))
        .unwrap();
        let c = ControllerConfig::from_toml_str(&full, "controller.toml").unwrap();
        let table = toml::Table::try_from(&c).unwrap();
        let mut n = 0;
        for (key, v) in &table {
            if v.is_table() {
                continue;
            }
            let cut: String = full
                .lines()
                .filter(|l| !l.starts_with(&format!("{key} =")))
                .map(|l| format!("{l}\n"))
                .collect();
            let e = ControllerConfig::from_toml_str(&cut, "c.toml").unwrap_err();
            assert_eq!(&e.field, key, "{e}");
            n += 1;
        }
        assert!(n > 15, "{n} top-level fields");
        let e = ControllerConfig::from_toml_str(&full.replace("[limits]", "[limitz]"), "c.toml")
            .unwrap_err();
        assert!(e.to_string().contains("limits"), "{e}");
        let e = ControllerConfig::from_toml_str("defaults = 1\n", "c.toml").unwrap_err();
        assert!(e.to_string().contains("defaults"), "{e}");
        let e = partial("period_ns = \"fast\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(!e.contains("u64") && e.contains("whole number"), "{e}");
    }

    #[test]
    fn the_record_ring_lengths_are_checked_with_their_range() {
        let e = partial("[record]\nring_cycles = 100\n", "c.toml").unwrap_err();
        assert_eq!(e.field, "record.ring_cycles");
        assert!(e.to_string().contains("2048..=4194304"), "{e}");
        let e = partial("[record]\nring_trajectories = 1\n", "c.toml").unwrap_err();
        assert_eq!(e.field, "record.ring_trajectories");
        let c = partial("[record]\nenabled = false\n", "c.toml").unwrap();
        assert!(!c.record.enabled);
        assert_eq!(c.record.ring_cycles, 16_384);
    }

    #[test]
    fn empty_file_is_the_defaults() {
        let c = partial("", "x.toml").unwrap();
        assert_eq!(c, ControllerConfig::default());
        assert_eq!(c.period_ns, 1_000_000);
        assert_eq!(c.state_timeout_ns(), 3_000_000);
        assert_eq!(c.command_validity_ns(), 3_000_000);
        assert_eq!(c.cpu(), Some(1));
        assert_eq!(c.duration_periods(), None);
    }

    #[test]
    fn errors_name_the_file_the_field_and_the_range() {
        let e = partial("period_ns = 0\n", "c.toml").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("c.toml: period_ns: = 0"), "{s}");
        assert!(s.contains("100000..=100000000"), "{s}");
        let e = partial("bogus_field = 1\n", "c.toml").unwrap_err();
        assert!(e.to_string().contains("bogus_field"), "{e}");
        let e = partial("[limits]\nposition_m = -1.0\n", "c.toml").unwrap_err();
        assert_eq!(e.field, "limits.position_m");
        let e = partial("robot = \"a/b\"\n", "c.toml").unwrap_err();
        assert_eq!(e.field, "robot");
        let e = partial("mode = \"fast\"\n", "c.toml").unwrap_err();
        assert!(
            e.to_string().contains("mode") || e.to_string().contains("fast"),
            "{e}"
        );
        let e = partial("priority = 120\n", "c.toml").unwrap_err();
        assert!(e.to_string().contains("0..=99"), "{e}");
    }

    #[test]
    fn trajectory_limits_and_reference_are_validated() {
        let c = partial("reference = \"trajectory\"\n", "c.toml").unwrap();
        assert_eq!(c.reference, Reference::Trajectory);
        let e = partial("reference = \"teleop\"\n", "c.toml").unwrap_err();
        assert!(e.to_string().contains("teleop"), "{e}");
        let e = partial(
            "[trajectory]\nmax_rate = [1.0, 1.0, 1.0, 0.0, 1.0, 1.0]\n",
            "c.toml",
        )
        .unwrap_err();
        assert_eq!(e.field, "trajectory.max_rate[3]");
        assert!(e.to_string().contains("(0, 1e4]"), "{e}");
        let e = partial(
            "[trajectory]\nposition_min = [5.0, -1.0, -1.0, -1.0, -1.0, -1.0]\nposition_max = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n",
            "c.toml",
        )
        .unwrap_err();
        assert_eq!(e.field, "trajectory.position_min[0]");
        let e = partial(
            "[trajectory]\nmax_jump = [0.1, 0.1, 0.1, 0.1, 0.1, -0.1]\n",
            "c.toml",
        )
        .unwrap_err();
        assert_eq!(e.field, "trajectory.max_jump[5]");
    }

    #[test]
    fn lockstep_timeout_and_duration() {
        let c = partial(
            "mode = \"lockstep\"\nduration_s = 20.0\ncpu = -1\n",
            "c.toml",
        )
        .unwrap();
        assert_eq!(c.state_timeout_ns(), 1_000_000_000);
        assert_eq!(c.duration_periods(), Some(20_000));
        assert_eq!(c.cpu(), None);
    }

    #[test]
    fn the_example_config_is_valid_and_documents_every_field() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/controller.toml");
        let c = ControllerConfig::load(Path::new(path)).unwrap();
        assert_eq!(
            c,
            ControllerConfig::default(),
            "the example shows the defaults"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let v = toml::Value::try_from(ControllerConfig::default()).unwrap();
        for (k, val) in v.as_table().unwrap() {
            match val.as_table() {
                Some(t) => {
                    assert!(text.contains(&format!("[{k}]")), "section [{k}] missing");
                    for k2 in t.keys() {
                        assert!(text.contains(&format!("{k2} =")), "{k}.{k2} missing");
                    }
                }
                None => assert!(text.contains(&format!("{k} =")), "{k} missing"),
            }
        }
    }
}
