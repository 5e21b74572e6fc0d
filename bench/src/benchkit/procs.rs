//! Child processes of `omm bench`: spawned with their output in a log
//! file, stopped by pid (SIGTERM, then SIGKILL after a grace period), and
//! always reaped — also when the benchmark fails half-way (Drop).

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How long a child gets after SIGTERM/SIGINT before SIGKILL.
pub const GRACE: Duration = Duration::from_secs(5);

/// A running child process.
#[derive(Debug)]
pub struct Proc {
    /// Short name for messages.
    pub name: String,
    child: Child,
    /// Its stdout + stderr.
    pub log: PathBuf,
    status: Option<ExitStatus>,
    /// Own process group (killed as a group: the tool forks workers).
    group: bool,
}

impl Proc {
    /// Starts `exe args…`, stdout and stderr to `log`. `group`: in its own
    /// process group (for tools that fork workers, e.g. stress-ng).
    pub fn spawn(
        name: &str,
        exe: &Path,
        args: &[String],
        log: PathBuf,
        group: bool,
    ) -> Result<Self, String> {
        let out = File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
        let err = out
            .try_clone()
            .map_err(|e| format!("{}: {e}", log.display()))?;
        let mut cmd = Command::new(exe);
        cmd.args(args).stdin(Stdio::null()).stdout(out).stderr(err);
        if group {
            cmd.process_group(0);
        }
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
        Ok(Self {
            name: name.to_string(),
            child,
            log,
            status: None,
            group,
        })
    }

    /// The exit status once the child has ended (non-blocking).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status
    }

    fn signal(&self, sig: i32) {
        if self.status.is_none() {
            let pid = self.child.id() as libc::pid_t;
            // SAFETY: kill(2) on our own, not yet reaped child (or its own
            // process group, which it leads): the pid cannot be reused.
            unsafe { libc::kill(if self.group { -pid } else { pid }, sig) };
        }
    }

    /// Waits up to `timeout` for the child to end by itself.
    pub fn wait_for(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.poll() {
                return Some(s);
            }
            if t0.elapsed() >= timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Sends `sig` (SIGTERM, SIGINT), waits [`GRACE`], then SIGKILL.
    pub fn stop_with(&mut self, sig: i32) -> ExitStatus {
        if let Some(s) = self.poll() {
            return s;
        }
        self.signal(sig);
        if let Some(s) = self.wait_for(GRACE) {
            return s;
        }
        self.signal(libc::SIGKILL);
        let s = self.child.wait().expect("waiting for a killed child");
        self.status = Some(s);
        s
    }

    /// SIGTERM, grace, SIGKILL.
    pub fn stop(&mut self) -> ExitStatus {
        self.stop_with(libc::SIGTERM)
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The last lines of the log, joined for an error message.
    pub fn tail(&self) -> String {
        let text = self.log_text();
        let lines: Vec<&str> = text.lines().collect();
        let from = lines.len().saturating_sub(8);
        lines[from..].join(" | ")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.poll().is_none() {
            self.stop();
        }
    }
}

/// `DIR_OF_THIS_EXE/<name>` when it exists.
pub fn sibling(name: &str) -> Option<PathBuf> {
    let me = std::env::current_exe().ok()?;
    let p = me.parent()?.join(name);
    p.is_file().then_some(p)
}

/// The first `name` on `PATH` (and in /usr/sbin, /sbin, where Debian puts
/// some tools), if any.
pub fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/local/sbin", "/usr/sbin", "/sbin"].map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// A short description of an exit status.
pub fn describe(s: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "ended".into(),
    }
}
