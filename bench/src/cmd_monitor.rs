//! `omm monitor`: watch a running robot live (docs/monitor.md).
//!
//! ```text
//! omm monitor [--robot R] [--json] [--once] [--domain NAME] [--state]
//! ```
//!
//! Subscribes to `omm/<robot>/status` (published by the controller's
//! telemetry thread at `status_rate_hz`) and, with `--state`, to
//! `omm/<robot>/state` for the plant's status bits, the state rate and age.
//! It never subscribes to `omm/<robot>/command`. Without `--robot` it lists
//! the robots that have omm services in the domain and watches the only one.
//!
//! * TUI (default): ratatui on crossterm; `q` (or Esc, Ctrl-C) quits.
//! * `--json`: one JSON object per status sample on stdout, with the
//!   `ControllerStatus` field names plus `robot`; notes on stderr.
//! * `--once`: the first sample, then exit (0; 1 if none within `--wait`).

use crate::cli::CliError;
use omm_bench::holds::hold_reason_text;
use omm_shared::abi::{
    qos, state_service, status_service, ControllerStatus, PlantState, CONTROLLER_AHC,
    CONTROLLER_AHC_TDE, CONTROLLER_CTC, CONTROLLER_TDE, MODE_RUN, REFERENCE_TRAJECTORY,
    STATUS_ACTUATOR_FAULT, STATUS_ESTOP, STATUS_SAFE_STATE, STATUS_SIMULATED,
};
use omm_shared::ipc::{self, Channel, Ipc, Node, Receiver};
use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// `omm monitor` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Robot to watch [default: the only robot with omm services in the domain].
    #[arg(long, value_name = "NAME")]
    robot: Option<String>,
    /// One JSON object per status sample on stdout instead of the TUI.
    #[arg(long)]
    json: bool,
    /// Print one sample (JSON) and exit.
    #[arg(long)]
    once: bool,
    /// iceoryx2 domain (file prefix) to watch [default: OMM_IOX_PREFIX, else iceoryx2's].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// Also subscribe to omm/<robot>/state for the plant's status bits and the
    /// state's age. Costs the plant's loop about 105 allocations and the
    /// shared-memory set-up each time a monitor attaches and leaves
    /// (iceoryx2 0.9.3 sets connections up on the publisher's thread;
    /// docs/monitor.md), so it is off by default.
    #[arg(long)]
    state: bool,
    /// --json/--once: longest wait for a robot and for its first sample [s]; 0 = forever.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    wait: f64,
    /// --json: stop after this many seconds [s]; 0 = until SIGINT/SIGTERM.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    duration: f64,
}

/// Status samples kept for the sparklines and the latency percentiles
/// (60 s at the default 10 Hz).
const WINDOW: usize = 600;

/// How often the robot list and the publisher count are checked.
const CHECK_EVERY: Duration = Duration::from_millis(500);

pub fn run(args: Args) -> Result<ExitCode, CliError> {
    if let Some(d) = &args.domain {
        ipc::set_domain(d).map_err(|e| CliError::arg("--domain", e))?;
    }
    if let Some(r) = &args.robot {
        omm_shared::abi::validate_robot_name(r).map_err(|e| CliError::arg("--robot", e))?;
    }
    for (name, v) in [("--wait", args.wait), ("--duration", args.duration)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CliError::arg(
                name,
                format!("{v} must be finite and >= 0 [s]"),
            ));
        }
    }
    ipc::init_logging();
    omm_shared::rt::install_stop_handler().map_err(CliError::msg)?;
    let cfg = ipc::config().map_err(CliError::msg)?;
    if args.json || args.once {
        run_json(&args, &cfg)
    } else {
        tui::run(&args, &cfg)
    }
}

/// What the domain holds: one robot, several, or none yet.
enum Found {
    One(String),
    Several(Vec<String>),
    None,
}

fn find_robot(args: &Args, cfg: &ipc::IoxConfig) -> Result<Found, CliError> {
    if let Some(r) = &args.robot {
        return Ok(Found::One(r.clone()));
    }
    let robots = ipc::list_robots(cfg).map_err(CliError::msg)?;
    Ok(match robots.len() {
        0 => Found::None,
        1 => Found::One(robots[0].clone()),
        _ => Found::Several(robots),
    })
}

fn several(robots: &[String]) -> CliError {
    CliError::msg(format!(
        "several robots have omm services in this domain: {}; choose one with --robot NAME",
        robots.join(", ")
    ))
}

/// The connection to one robot's telemetry.
struct Feed {
    status_ch: Channel<ControllerStatus>,
    status_rx: Receiver<ControllerStatus>,
    state: Option<(Channel<PlantState>, Receiver<PlantState>)>,
    _node: Node<Ipc>,
    cfg: ipc::IoxConfig,
    /// Last status sample, when it arrived.
    last: Option<(ControllerStatus, Instant)>,
    /// Last state sample, when it arrived.
    last_state: Option<(PlantState, Instant)>,
    /// (arrival, state seq) of a state about 1 s ago, for the rate.
    state_rate_base: Option<(Instant, u64)>,
    state_rate_hz: Option<f64>,
    /// (stamp_ns, cycles, state_seq) of the status about 1 s ago.
    status_rate_base: Option<(u64, u64, u64)>,
    command_rate_hz: Option<f64>,
    status_state_rate_hz: Option<f64>,
    next_check: Instant,
    publishers: usize,
    pub history: VecDeque<ControllerStatus>,
}

/// A change of the robot's presence, said on screen (or on stderr).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Presence {
    /// No status publisher yet.
    Waiting,
    /// Status samples arrive.
    Live,
    /// The status publisher went away.
    Stopped,
    /// The status seq went back: a new controller process.
    Restarted,
}

impl Feed {
    fn open(robot: &str, cfg: &ipc::IoxConfig, with_state: bool) -> Result<Self, CliError> {
        let node = ipc::create_node("omm-monitor", cfg).map_err(CliError::msg)?;
        let status_ch =
            Channel::<ControllerStatus>::open(&node, &status_service(robot), qos::MAX_PUBLISHERS)
                .map_err(CliError::msg)?;
        let status_rx = status_ch.receiver().map_err(CliError::msg)?;
        let state = if with_state {
            let ch = Channel::<PlantState>::open(&node, &state_service(robot), qos::MAX_PUBLISHERS)
                .map_err(CliError::msg)?;
            let rx = ch.receiver().map_err(CliError::msg)?;
            Some((ch, rx))
        } else {
            None
        };
        Ok(Self {
            status_ch,
            status_rx,
            state,
            _node: node,
            cfg: cfg.clone(),
            last: None,
            last_state: None,
            state_rate_base: None,
            state_rate_hz: None,
            status_rate_base: None,
            command_rate_hz: None,
            status_state_rate_hz: None,
            next_check: Instant::now(),
            publishers: 0,
            history: VecDeque::with_capacity(WINDOW),
        })
    }

    /// Waits up to `timeout` for a status sample; returns the new one, if
    /// any, and a presence change, if any.
    fn poll(&mut self, timeout: Duration) -> (Option<ControllerStatus>, Option<Presence>) {
        let mut change = None;
        let now = Instant::now();
        if now >= self.next_check {
            self.next_check = now + CHECK_EVERY;
            // A robot killed with SIGKILL leaves its publisher registered
            // until someone removes the dead node's resources.
            ipc::cleanup_dead_nodes(&self.cfg);
            let n = self.status_ch.number_of_publishers();
            if n == 0 && self.publishers > 0 {
                change = Some(Presence::Stopped);
            }
            self.publishers = n;
        }
        self.poll_state();
        let got = match self.status_rx.newest() {
            Some(s) => Some(s),
            None => {
                self.status_rx.wait(timeout);
                self.status_rx.newest()
            }
        };
        if let Some(s) = got {
            let prev = self.last.map(|(p, _)| p);
            if prev.is_some_and(|p| s.seq < p.seq || s.cycles < p.cycles) {
                change = Some(Presence::Restarted);
                self.history.clear();
                self.status_rate_base = None;
            } else if prev.is_none() || matches!(change, Some(Presence::Stopped)) {
                change = Some(Presence::Live);
            }
            self.rates_from_status(&s);
            if self.history.len() == WINDOW {
                self.history.pop_front();
            }
            self.history.push_back(s);
            self.last = Some((s, Instant::now()));
            self.publishers = self.publishers.max(1);
        }
        (got, change)
    }

    fn poll_state(&mut self) {
        let Some((_, rx)) = &self.state else { return };
        let Some(st) = rx.newest() else { return };
        rx.drain_events();
        let now = Instant::now();
        if self.last_state.is_some_and(|(p, _)| st.seq < p.seq) {
            self.state_rate_base = None;
        }
        match self.state_rate_base {
            Some((t0, s0)) if now.duration_since(t0) >= Duration::from_secs(1) => {
                let dt = now.duration_since(t0).as_secs_f64();
                self.state_rate_hz = Some(st.seq.saturating_sub(s0) as f64 / dt);
                self.state_rate_base = Some((now, st.seq));
            }
            None => self.state_rate_base = Some((now, st.seq)),
            _ => {}
        }
        self.last_state = Some((st, now));
    }

    /// Command rate (one command per loop cycle) and state rate from two
    /// status samples about a second apart, on the controller's own clock.
    fn rates_from_status(&mut self, s: &ControllerStatus) {
        match self.status_rate_base {
            Some((t0, c0, q0)) if s.stamp_ns >= t0 + 1_000_000_000 => {
                let dt = (s.stamp_ns - t0) as f64 * 1e-9;
                self.command_rate_hz = Some(s.cycles.saturating_sub(c0) as f64 / dt);
                self.status_state_rate_hz = Some(s.state_seq.saturating_sub(q0) as f64 / dt);
                self.status_rate_base = Some((s.stamp_ns, s.cycles, s.state_seq));
            }
            None => self.status_rate_base = Some((s.stamp_ns, s.cycles, s.state_seq)),
            _ => {}
        }
    }

    /// State rate [Hz]: from the state samples when subscribed, else from
    /// the `state_seq` of the status samples.
    fn state_rate(&self) -> Option<f64> {
        self.state_rate_hz.or(self.status_state_rate_hz)
    }

    /// Age of the newest state [ms]: now − its `stamp_ns` (same machine).
    fn state_age_ms(&self) -> Option<f64> {
        self.last_state
            .map(|(s, _)| ipc::monotonic_ns().saturating_sub(s.stamp_ns) as f64 * 1e-6)
    }
}

/// The verdict of a status sample ([`omm_shared::health::verdict`], the
/// rule `omm run` prints): the controller's counters; `period_ns` (0 =
/// unknown) makes a compute time over the period a finding.
fn status_verdict(s: &ControllerStatus, period_ns: u64) -> omm_shared::health::Verdict {
    omm_shared::health::verdict(&omm_shared::health::Counters {
        faults: s.faults,
        overruns: s.overruns,
        seq_gaps: s.seq_gaps,
        compute_max_ns: s.compute_ns_max,
        period_ns,
        ..Default::default()
    })
}

/// One status sample as JSON: the `ControllerStatus` fields plus `robot`
/// and `verdict` (period unknown: compute is not judged).
fn to_json(robot: &str, s: &ControllerStatus) -> String {
    let mut v = serde_json::to_value(s).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("robot".into(), robot.into());
        o.insert("verdict".into(), status_verdict(s, 0).to_string().into());
    }
    v.to_string()
}

fn run_json(args: &Args, cfg: &ipc::IoxConfig) -> Result<ExitCode, CliError> {
    use std::io::Write;
    let start = Instant::now();
    let wait = (args.wait > 0.0).then(|| Duration::from_secs_f64(args.wait));
    let out_of_time = |since: Instant| wait.is_some_and(|w| since.elapsed() > w);
    let robot = loop {
        match find_robot(args, cfg)? {
            Found::One(r) => break r,
            Found::Several(v) => return Err(several(&v)),
            Found::None => {
                if out_of_time(start) {
                    return Err(CliError::msg(format!(
                        "no robot has omm services in this domain{} after {} s (is omm-controller running? --domain?)",
                        domain_note(),
                        args.wait
                    )));
                }
                if omm_shared::rt::stop_requested() {
                    return Ok(ExitCode::SUCCESS);
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    };
    let mut feed = Feed::open(&robot, cfg, args.state)?;
    let end =
        (args.duration > 0.0).then(|| Instant::now() + Duration::from_secs_f64(args.duration));
    let waiting_since = Instant::now();
    let mut stdout = std::io::stdout().lock();
    loop {
        if omm_shared::rt::stop_requested() || end.is_some_and(|e| Instant::now() >= e) {
            return Ok(ExitCode::SUCCESS);
        }
        let (s, change) = feed.poll(Duration::from_millis(100));
        match change {
            Some(Presence::Stopped) => {
                eprintln!("omm monitor: {robot}: stopped (no status publisher)")
            }
            Some(Presence::Restarted) => {
                eprintln!("omm monitor: {robot}: restarted (status seq went back)")
            }
            _ => {}
        }
        if let Some(s) = s {
            let line = to_json(&robot, &s);
            if writeln!(stdout, "{line}")
                .and_then(|_| stdout.flush())
                .is_err()
            {
                // The reader went away (e.g. `| head -1`): done.
                return Ok(ExitCode::SUCCESS);
            }
            if args.once {
                return Ok(ExitCode::SUCCESS);
            }
        } else if feed.last.is_none() && out_of_time(waiting_since) {
            return Err(CliError::msg(format!(
                "no status sample on omm/{robot}/status within {} s",
                args.wait
            )));
        }
    }
}

fn domain_note() -> String {
    ipc::domain().map_or(String::new(), |d| format!(" '{d}'"))
}

fn controller_name(c: u32) -> &'static str {
    match c {
        CONTROLLER_AHC => "AHC",
        CONTROLLER_CTC => "CTC",
        CONTROLLER_TDE => "TDE",
        CONTROLLER_AHC_TDE => "AHC-TDE",
        _ => "?",
    }
}

fn plant_bits(status: u32) -> Vec<(&'static str, bool)> {
    vec![
        ("safe state", status & STATUS_SAFE_STATE != 0),
        ("e-stop", status & STATUS_ESTOP != 0),
        ("actuator fault", status & STATUS_ACTUATOR_FAULT != 0),
        ("simulated", status & STATUS_SIMULATED != 0),
    ]
}

/// p-th percentile (0..=100) of `v` (nearest rank); None when empty.
fn percentile(v: &mut [u64], p: f64) -> Option<u64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    Some(v[rank.clamp(1, v.len()) - 1])
}

mod tui {
    use super::*;
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    use ratatui::layout::{Constraint, Layout, Rect};
    use ratatui::style::{Color, Modifier, Style};
    use ratatui::text::{Line, Span};
    use ratatui::widgets::{Block, Borders, Paragraph, Sparkline};
    use ratatui::Frame;

    const AXES: [&str; 6] = ["x", "y", "θb", "θ1", "θ2", "θ3"];

    struct App {
        robot: Option<String>,
        domain: String,
        note: String,
        note_at: Instant,
        presence: Presence,
        feed: Option<Feed>,
        others: Vec<String>,
    }

    pub fn run(args: &Args, cfg: &ipc::IoxConfig) -> Result<ExitCode, CliError> {
        let mut app = App {
            robot: None,
            domain: ipc::domain().unwrap_or_else(|| "iceoryx2 default".into()),
            note: String::new(),
            note_at: Instant::now(),
            presence: Presence::Waiting,
            feed: None,
            others: Vec::new(),
        };
        // Fail before taking over the terminal when the choice is ambiguous.
        if let Found::Several(v) = find_robot(args, cfg)? {
            return Err(several(&v));
        }
        let mut terminal = ratatui::try_init()
            .map_err(|e| CliError::msg(format!("cannot set up the terminal: {e}")))?;
        let r = event_loop(&mut terminal, &mut app, args, cfg);
        ratatui::restore();
        r.map(|_| ExitCode::SUCCESS)
    }

    fn event_loop(
        terminal: &mut ratatui::DefaultTerminal,
        app: &mut App,
        args: &Args,
        cfg: &ipc::IoxConfig,
    ) -> Result<(), CliError> {
        let mut next_find = Instant::now();
        loop {
            if app.feed.is_none() && Instant::now() >= next_find {
                next_find = Instant::now() + Duration::from_secs(1);
                match find_robot(args, cfg)? {
                    Found::One(r) => {
                        app.feed = Some(Feed::open(&r, cfg, args.state)?);
                        app.robot = Some(r);
                        app.others.clear();
                    }
                    Found::Several(v) => app.others = v,
                    Found::None => {}
                }
            }
            if let Some(feed) = app.feed.as_mut() {
                let (_, change) = feed.poll(Duration::from_millis(20));
                if let Some(c) = change {
                    app.presence = c;
                    app.note_at = Instant::now();
                    app.note = match c {
                        Presence::Live => "robot is up: status samples arrive".into(),
                        Presence::Stopped => {
                            "robot stopped: no status publisher (waiting for it to come back)"
                                .into()
                        }
                        Presence::Restarted => {
                            "robot restarted: a new controller process (history cleared)".into()
                        }
                        Presence::Waiting => String::new(),
                    };
                }
                // Status samples stopped without the publisher leaving (e.g. a hung process).
                if app.presence == Presence::Live
                    && feed
                        .last
                        .is_some_and(|(_, t)| t.elapsed() > Duration::from_secs(2))
                {
                    app.presence = Presence::Stopped;
                    app.note = "no status sample for 2 s".into();
                    app.note_at = Instant::now();
                }
            }
            terminal
                .draw(|f| draw(f, app))
                .map_err(|e| CliError::msg(format!("terminal: {e}")))?;
            if omm_shared::rt::stop_requested() {
                return Ok(());
            }
            if event::poll(Duration::from_millis(80))
                .map_err(|e| CliError::msg(format!("terminal: {e}")))?
            {
                if let Event::Key(k) =
                    event::read().map_err(|e| CliError::msg(format!("terminal: {e}")))?
                {
                    let ctrl_c =
                        k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                    if k.kind == KeyEventKind::Press
                        && (matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c)
                    {
                        return Ok(());
                    }
                }
            }
        }
    }

    fn kv(k: &str, v: String) -> Vec<Span<'static>> {
        vec![
            Span::styled(format!("{k} "), Style::default().fg(Color::DarkGray)),
            Span::styled(
                format!("{v}   "),
                Style::default().add_modifier(Modifier::BOLD),
            ),
        ]
    }

    fn fmt_us(ns: u64) -> String {
        format!("{:.1} µs", ns as f64 / 1000.0)
    }

    fn draw(f: &mut Frame, app: &App) {
        let area = f.area();
        let [head, body, foot] = Layout::vertical([
            Constraint::Length(5),
            Constraint::Min(10),
            Constraint::Length(1),
        ])
        .areas(area);
        let robot = app.robot.clone().unwrap_or_else(|| "—".into());
        let last = app.feed.as_ref().and_then(|fd| fd.last.map(|(s, _)| s));
        let (mode_text, mode_style) = match (app.presence, last) {
            (Presence::Live | Presence::Restarted, Some(s)) if s.mode == MODE_RUN => (
                "RUN".to_string(),
                Style::default().fg(Color::Black).bg(Color::Green),
            ),
            (Presence::Live | Presence::Restarted, Some(s)) => (
                format!("HOLD ({})", hold_reason_text(s.hold_reason)),
                Style::default().fg(Color::Black).bg(Color::Yellow),
            ),
            (Presence::Stopped, _) => (
                "STOPPED".into(),
                Style::default().fg(Color::White).bg(Color::Red),
            ),
            _ => (
                "WAITING".into(),
                Style::default().fg(Color::Black).bg(Color::Gray),
            ),
        };
        let mut l1 = vec![Span::styled(
            format!(" omm monitor  robot {robot} "),
            Style::default().add_modifier(Modifier::BOLD),
        )];
        l1.push(Span::styled(format!(" {mode_text} "), mode_style));
        l1.push(Span::raw(format!("   domain {}", app.domain)));
        let mut lines = vec![Line::from(l1)];
        let note = if app.feed.is_none() {
            if app.others.is_empty() {
                "waiting for a robot with omm services in this domain…".to_string()
            } else {
                format!(
                    "several robots: {} — restart with --robot NAME",
                    app.others.join(", ")
                )
            }
        } else if app.note.is_empty() {
            "waiting for the first status sample…".into()
        } else {
            format!("{} ({} s ago)", app.note, app.note_at.elapsed().as_secs())
        };
        lines.push(Line::from(Span::styled(
            format!(" {note}"),
            Style::default().fg(Color::Cyan),
        )));
        if let Some(s) = last {
            let mut c = vec![Span::raw(" ")];
            c.extend(kv("controller", controller_name(s.controller).into()));
            c.extend(kv("cycles", s.cycles.to_string()));
            c.extend(kv("overruns", s.overruns.to_string()));
            c.extend(kv("hold cycles", s.hold_cycles.to_string()));
            c.extend(kv("faults", s.faults.to_string()));
            c.extend(kv("seq gaps", s.seq_gaps.to_string()));
            c.extend(kv("seq resets", s.seq_resets.to_string()));
            c.extend(kv("foreign", s.foreign_samples.to_string()));
            c.extend(kv("sim t", format!("{:.2} s", s.sim_time_ns as f64 * 1e-9)));
            lines.push(Line::from(c));
            // The cycle rate gives the period: a compute time over it is a finding.
            let period_ns = app
                .feed
                .as_ref()
                .and_then(|fd| fd.command_rate_hz)
                .filter(|hz| *hz > 0.0)
                .map_or(0, |hz| (1e9 / hz) as u64);
            let v = status_verdict(&s, period_ns);
            let style = if v.healthy() {
                Style::default().fg(Color::Green)
            } else {
                Style::default().fg(Color::Yellow)
            };
            lines.push(Line::from(Span::styled(format!(" verdict: {v}"), style)));
        }
        f.render_widget(Paragraph::new(lines), head);
        f.render_widget(
            Paragraph::new(" q quit   (omm/<robot>/status; with --state also omm/<robot>/state)")
                .style(Style::default().fg(Color::DarkGray)),
            foot,
        );
        let Some(feed) = app.feed.as_ref() else {
            return;
        };
        let [left, right] =
            Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)])
                .areas(body);
        draw_tracking(f, left, feed);
        draw_side(f, right, feed);
    }

    fn draw_tracking(f: &mut Frame, area: Rect, feed: &Feed) {
        let block = Block::default()
            .borders(Borders::ALL)
            .title(" tracking error q_d − q (last 60 s) ");
        let inner = block.inner(area);
        f.render_widget(block, area);
        let rows = Layout::vertical([Constraint::Length(2); 7]).split(inner);
        for (i, name) in AXES.iter().enumerate() {
            let [label, spark] =
                Layout::horizontal([Constraint::Length(22), Constraint::Min(5)]).areas(rows[i]);
            let cur = feed.last.map_or(0.0, |(s, _)| s.error[i]);
            let unit = if i < 2 { "m" } else { "rad" };
            f.render_widget(Paragraph::new(format!("{name:>3} {cur:+.5} {unit}")), label);
            // |error| in µ-units, the newest on the right.
            let width = spark.width as usize;
            let data: Vec<u64> = feed
                .history
                .iter()
                .rev()
                .take(width)
                .rev()
                .map(|s| (s.error[i].abs() * 1e6).min(u64::MAX as f64) as u64)
                .collect();
            f.render_widget(
                Sparkline::default()
                    .data(&data)
                    .style(Style::default().fg(Color::Cyan)),
                spark,
            );
        }
        if let Some((s, _)) = feed.last {
            f.render_widget(
                Paragraph::new(format!(
                    " ρ̂ [{:+.4}, {:+.4}, {:+.4}] rad/s²   ‖Ŵ‖ {:.4}",
                    s.rho_hat[0], s.rho_hat[1], s.rho_hat[2], s.w_norm
                )),
                rows[6],
            );
        }
    }

    fn draw_side(f: &mut Frame, area: Rect, feed: &Feed) {
        let [lat, plant, traj] = Layout::vertical([
            Constraint::Length(6),
            Constraint::Length(7),
            Constraint::Min(4),
        ])
        .areas(area);
        let mut compute: Vec<u64> = feed.history.iter().map(|s| s.compute_ns_last).collect();
        let n = compute.len();
        let p = |v: &mut Vec<u64>, q: f64| percentile(v, q).map_or("—".into(), fmt_us);
        let (p50, p99, pmax) = (
            p(&mut compute, 50.0),
            p(&mut compute, 99.0),
            p(&mut compute, 100.0),
        );
        let mut l = Vec::new();
        if let Some((s, _)) = feed.last {
            l.push(Line::from(
                [
                    kv("compute last", fmt_us(s.compute_ns_last)),
                    kv("max", fmt_us(s.compute_ns_max)),
                ]
                .concat(),
            ));
            // Paced and lockstep wake on the plant's state: no own clock to be late.
            l.push(Line::from(if s.wake_latency_ns_max == 0 && s.cycles > 0 {
                kv(
                    "wake latency max",
                    "— (realtime mode only: paced/lockstep wake on the state)".into(),
                )
            } else {
                kv("wake latency max", fmt_us(s.wake_latency_ns_max))
            }));
        }
        l.push(Line::from(
            [kv("compute p50", p50), kv("p99", p99), kv("max", pmax)].concat(),
        ));
        l.push(Line::from(Span::styled(
            format!("  (over the last {n} status samples' compute_ns_last)"),
            Style::default().fg(Color::DarkGray),
        )));
        f.render_widget(
            Paragraph::new(l).block(Block::default().borders(Borders::ALL).title(" latency ")),
            lat,
        );

        let mut l = Vec::new();
        match feed.last_state {
            Some((st, _)) => {
                let mut spans = vec![Span::raw(" ")];
                for (name, on) in plant_bits(st.status) {
                    let style = if on && name != "simulated" {
                        Style::default().fg(Color::Black).bg(Color::Red)
                    } else if on {
                        Style::default().fg(Color::Black).bg(Color::Blue)
                    } else {
                        Style::default().fg(Color::DarkGray)
                    };
                    let mark = if on { "●" } else { "○" };
                    spans.push(Span::styled(format!("{mark} {name}"), style));
                    spans.push(Span::raw("  "));
                }
                l.push(Line::from(spans));
            }
            None => l.push(Line::from(if feed.state.is_some() {
                " no state sample yet"
            } else {
                " plant bits not watched (--state watches omm/<robot>/state)"
            })),
        }
        let hz = |v: Option<f64>| v.map_or("—".into(), |x| format!("{x:.0} Hz"));
        l.push(Line::from(
            [
                kv("state rate", hz(feed.state_rate())),
                kv("command rate", hz(feed.command_rate_hz)),
            ]
            .concat(),
        ));
        l.push(Line::from(kv(
            "state age",
            feed.state_age_ms()
                .map_or("—".into(), |a| format!("{a:.2} ms")),
        )));
        if let Some((s, _)) = feed.last {
            l.push(Line::from(kv("state seq", s.state_seq.to_string())));
        }
        f.render_widget(
            Paragraph::new(l).block(Block::default().borders(Borders::ALL).title(" plant ")),
            plant,
        );

        let mut l = Vec::new();
        if let Some((s, _)) = feed.last {
            if s.reference == REFERENCE_TRAJECTORY {
                l.push(Line::from(
                    [
                        kv(
                            "in force",
                            if s.traj_active_seq == 0 {
                                "none (holding)".into()
                            } else {
                                format!("seq {}", s.traj_active_seq)
                            },
                        ),
                        kv(
                            "left",
                            format!("{:.2} s", s.traj_time_left_ns as f64 * 1e-9),
                        ),
                    ]
                    .concat(),
                ));
                l.push(Line::from(
                    [
                        kv("pending", s.traj_pending.to_string()),
                        kv("accepted", s.traj_accepted.to_string()),
                        kv("refused", s.traj_refused.iter().sum::<u64>().to_string()),
                    ]
                    .concat(),
                ));
                if s.traj_last_refusal != 0 {
                    l.push(Line::from(kv(
                        "last refusal",
                        format!(
                            "seq {} ({})",
                            s.traj_last_refused_seq,
                            omm_shared::abi::refusal_reason_name(s.traj_last_refusal)
                        ),
                    )));
                }
            } else {
                l.push(Line::from(" the scenario's built-in trajectory"));
            }
        }
        f.render_widget(
            Paragraph::new(l).block(Block::default().borders(Borders::ALL).title(" trajectory ")),
            traj,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut v: Vec<u64> = (1..=100).rev().collect();
        assert_eq!(percentile(&mut v, 50.0), Some(50));
        assert_eq!(percentile(&mut v, 99.0), Some(99));
        assert_eq!(percentile(&mut v, 100.0), Some(100));
        assert_eq!(percentile(&mut [], 50.0), None);
    }

    #[test]
    fn json_has_the_status_field_names_and_the_robot() {
        let mut s = ControllerStatus::zeroed();
        s.cycles = 42;
        s.hold_reason = 2;
        s.error[3] = 0.5;
        let v: serde_json::Value = serde_json::from_str(&to_json("r1", &s)).unwrap();
        assert_eq!(v["cycles"], 42);
        assert_eq!(v["hold_reason"], 2);
        assert_eq!(v["error"][3], 0.5);
        assert_eq!(v["robot"], "r1");
        assert_eq!(v["verdict"], "healthy");
        assert!(v.get("traj_refused").is_some() && v.get("mode").is_some());
        // ControllerStatus.v3's counters.
        s.foreign_samples = 7;
        s.seq_resets = 2;
        let v: serde_json::Value = serde_json::from_str(&to_json("r1", &s)).unwrap();
        assert_eq!(
            (v["foreign_samples"].as_u64(), v["seq_resets"].as_u64()),
            (Some(7), Some(2))
        );
    }

    #[test]
    fn a_compute_time_over_the_period_is_a_finding_not_silence() {
        let mut s = ControllerStatus::zeroed();
        s.compute_ns_max = 2_219_000;
        assert!(status_verdict(&s, 0).healthy(), "period unknown");
        let v = status_verdict(&s, 1_000_000).to_string();
        assert!(
            v.contains("2219 µs, over the 1000 µs period") && v.contains("docs/deploy.md"),
            "{v}"
        );
    }
}
