//! Child processes, the one type every omm launcher uses: `omm run`,
//! `omm bench` and the integration tests (`omm_tests::Spawned` wraps it).
//!
//! A [`Proc`] is spawned with stdout and stderr in a log file, stopped by
//! pid (a signal, then SIGKILL after a grace period), and always reaped —
//! also when the caller fails half-way (`Drop`). It dies with its parent
//! (`PR_SET_PDEATHSIG` = SIGTERM): a `kill -9` of `omm run` stops the
//! plant and the controller it started, within their clean-stop time.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How long a child gets after SIGTERM/SIGINT before SIGKILL.
pub const GRACE: Duration = Duration::from_secs(5);

/// What dropping a still running [`Proc`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnDrop {
    /// SIGTERM, [`GRACE`], then SIGKILL: the child can shut down cleanly.
    Stop,
    /// SIGKILL at once (tests: a failing test leaves nothing running, fast).
    Kill,
}

/// A running child process.
#[derive(Debug)]
pub struct Proc {
    /// Short name for messages.
    pub name: String,
    child: Child,
    /// Its stdout + stderr.
    pub log: PathBuf,
    status: Option<ExitStatus>,
    /// Own process group, signalled as a group.
    group: bool,
    on_drop: OnDrop,
}

impl Proc {
    /// Starts `exe args…`, stdout and stderr to `log`. `group`: in its own
    /// process group, signalled as a group (for tools that fork workers,
    /// e.g. stress-ng; also keeps a terminal's Ctrl-C from reaching it).
    pub fn spawn(
        name: &str,
        exe: &Path,
        args: &[String],
        log: PathBuf,
        group: bool,
    ) -> Result<Self, String> {
        let mut cmd = Command::new(exe);
        cmd.args(args);
        Self::spawn_command(name, cmd, log, group)
    }

    /// Starts a prepared `cmd` (arguments, environment, working directory
    /// already set), stdout and stderr to `log`; stdin is closed.
    pub fn spawn_command(
        name: &str,
        mut cmd: Command,
        log: PathBuf,
        group: bool,
    ) -> Result<Self, String> {
        let out = File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
        let err = out
            .try_clone()
            .map_err(|e| format!("{}: {e}", log.display()))?;
        cmd.stdin(Stdio::null()).stdout(out).stderr(err);
        if group {
            cmd.process_group(0);
        }
        // The child dies with its parent: SIGTERM (a clean stop: the
        // controller's final Hold, the outputs) when the thread that
        // spawned it ends — also when the parent is killed with kill -9.
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: the closure runs in the forked child before exec and calls
        // only async-signal-safe functions (prctl, getppid, raise).
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent died before the prctl: no signal will come.
                if libc::getppid() != parent {
                    libc::raise(libc::SIGTERM);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| {
            format!(
                "cannot start {name} ({}): {e}",
                cmd.get_program().to_string_lossy()
            )
        })?;
        Ok(Self {
            name: name.to_string(),
            child,
            log,
            status: None,
            group,
            on_drop: OnDrop::Stop,
        })
    }

    /// Chooses what `Drop` does to a child still running (default [`OnDrop::Stop`]).
    pub fn on_drop(mut self, what: OnDrop) -> Self {
        self.on_drop = what;
        self
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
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

    /// Sends `sig` to the child (or its process group), unless it has
    /// already been reaped.
    pub fn signal(&self, sig: i32) {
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

    /// Waits until the log contains `mark` (the child is ready), the child
    /// ends, `timeout` passes or `stop()` says so. The error names the child
    /// and quotes the end of its log.
    pub fn wait_for_mark(
        &mut self,
        mark: &str,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), String> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.poll() {
                return Err(format!(
                    "{} failed at start-up ({}): {}",
                    self.name,
                    describe(s),
                    self.tail()
                ));
            }
            if self.log_text().contains(mark) {
                return Ok(());
            }
            if stop() {
                return Err("interrupted".into());
            }
            if t0.elapsed() > timeout {
                return Err(format!(
                    "{} did not come up within {} s: {}",
                    self.name,
                    timeout.as_secs(),
                    self.tail()
                ));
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
        eprintln!(
            "{} did not stop within {} s of signal {sig}; sending SIGKILL",
            self.name,
            GRACE.as_secs()
        );
        self.kill()
    }

    /// SIGTERM, grace, SIGKILL.
    pub fn stop(&mut self) -> ExitStatus {
        self.stop_with(libc::SIGTERM)
    }

    /// SIGKILL and reap (what `kill -9` does to a crashed peer).
    pub fn kill(&mut self) -> ExitStatus {
        if let Some(s) = self.poll() {
            return s;
        }
        self.signal(libc::SIGKILL);
        let s = self.child.wait().expect("waiting for a killed child");
        self.status = Some(s);
        s
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The last `n` lines of the log, joined with `sep`.
    pub fn tail_lines(&self, n: usize, sep: &str) -> String {
        let text = self.log_text();
        let lines: Vec<&str> = text.lines().collect();
        let from = lines.len().saturating_sub(n);
        lines[from..].join(sep)
    }

    /// The last lines of the log, joined on one line for an error message.
    pub fn tail(&self) -> String {
        self.tail_lines(8, " | ")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.poll().is_none() {
            match self.on_drop {
                OnDrop::Stop => {
                    self.stop();
                }
                OnDrop::Kill => {
                    self.kill();
                }
            }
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

/// Stops `p` (as [`Proc::stop`]); `Err` names it, how it ended and the tail
/// of its output unless it ended successfully.
pub fn stopped_ok(p: &mut Proc) -> Result<(), String> {
    let s = p.stop();
    if s.success() {
        Ok(())
    } else {
        Err(format!("{} failed ({}): {}", p.name, describe(s), p.tail()))
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, log: &Path) -> Proc {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        Proc::spawn_command("sh", c, log.to_path_buf(), false).expect("sh")
    }

    #[test]
    fn a_child_is_waited_for_its_mark_stopped_and_described() {
        let dir = std::env::temp_dir().join(format!("omm-procs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut p = sh(
            "echo starting; echo ready now; exec sleep 30",
            &dir.join("a.log"),
        );
        p.wait_for_mark("ready", Duration::from_secs(20), &|| false)
            .expect("mark");
        assert!(p.poll().is_none());
        let s = p.stop();
        assert_eq!(describe(s), format!("killed by signal {}", libc::SIGTERM));
        assert_eq!(p.tail_lines(1, "\n"), "ready now");

        let mut q = sh("echo oops; exit 3", &dir.join("b.log"));
        let e = q
            .wait_for_mark("never", Duration::from_secs(20), &|| false)
            .unwrap_err();
        assert!(e.contains("exit status 3") && e.contains("oops"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
