//! Best-effort real-time set-up of a process and its loop thread, the
//! absolute-deadline sleep, the SIGINT/SIGTERM stop flag and memory read-outs.
//!
//! Each set-up step is *best effort*: when the kernel refuses it (not root,
//! no `CAP_SYS_NICE`, no such CPU, …) the step is reported as refused with the
//! reason and a one-line warning, and the process carries on. [`RtReport`]
//! says what was granted (it is serialised into `summary.json`).
//!
//! Which call applies to what:
//!
//! * [`lock_memory`] (`mlockall(MCL_CURRENT | MCL_FUTURE)`) is process-wide;
//!   call it once, early.
//! * [`set_fifo_priority`], [`pin_to_cpu`], [`set_thread_name`] and
//!   [`prefault_stack`] act on the **calling thread**: call them (or
//!   [`setup_thread`]) from the loop thread itself, before its loop.
//!
//! None of the set-up functions is real-time safe (they allocate strings for
//! the report); [`sleep_until`], [`stop_requested`] and [`request_stop`] are.

use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

/// One set-up step: whether it was asked for, whether it was granted, and why not.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Step {
    /// What the step does, e.g. `"mlockall"`.
    pub name: &'static str,
    /// False when the configuration did not ask for it.
    pub requested: bool,
    /// True when the kernel granted it.
    pub granted: bool,
    /// What was granted, or why it was refused.
    pub detail: String,
}

impl Step {
    fn granted(name: &'static str, detail: impl Into<String>) -> Self {
        Self {
            name,
            requested: true,
            granted: true,
            detail: detail.into(),
        }
    }

    fn refused(name: &'static str, detail: impl Into<String>) -> Self {
        Self {
            name,
            requested: true,
            granted: false,
            detail: detail.into(),
        }
    }

    /// A step the configuration did not ask for.
    pub fn not_requested(name: &'static str, detail: impl Into<String>) -> Self {
        Self {
            name,
            requested: false,
            granted: false,
            detail: detail.into(),
        }
    }

    /// `Some("warning: …")` when the step was requested and refused.
    pub fn warning(&self) -> Option<String> {
        (self.requested && !self.granted).then(|| {
            format!(
                "warning: real-time set-up step '{}' refused: {} (continuing without it)",
                self.name, self.detail
            )
        })
    }
}

fn errno_text(code: i32) -> String {
    std::io::Error::from_raw_os_error(code).to_string()
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: every page of the process, present
/// and future, stays resident (no page faults from swapping in the loop).
/// Also tells glibc malloc never to give memory back to the kernel
/// (`M_TRIM_THRESHOLD = -1`) nor to serve allocations with `mmap`
/// (`M_MMAP_MAX = 0`), so freed and re-allocated memory stays locked.
///
/// Needs root or `CAP_IPC_LOCK` (or a large enough `RLIMIT_MEMLOCK`).
pub fn lock_memory() -> Step {
    const NAME: &str = "mlockall";
    // SAFETY: plain libc calls with constant arguments.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r != 0 {
        let e = last_errno();
        let hint = if e == libc::EPERM || e == libc::ENOMEM {
            " (needs root, CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK: `ulimit -l unlimited`)"
        } else {
            ""
        };
        return Step::refused(NAME, format!("{}{hint}", errno_text(e)));
    }
    // SAFETY: mallopt only changes glibc allocator parameters.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
    Step::granted(
        NAME,
        "MCL_CURRENT|MCL_FUTURE; malloc trimming and mmap disabled",
    )
}

/// Process-wide allocator set-up, first thing in `main` (before any
/// thread exists): one malloc arena for all threads (`M_ARENA_MAX = 1`).
///
/// glibc otherwise gives each thread that allocates its own arena, which
/// reserves 64 MiB of address space; under `mlockall` each reserve counts
/// toward `VmLck` (five of them made 326 MB of the controller's 425 MB
/// locked). The loop allocates nothing, so it never waits on the shared
/// arena's lock. Real-time safe: no (it is set-up).
pub fn one_malloc_arena() {
    // SAFETY: mallopt only changes glibc allocator parameters.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

/// The CPUs the process could use before [`place_helpers`] narrowed them.
static PROCESS_CPUS: std::sync::OnceLock<Vec<usize>> = std::sync::OnceLock::new();

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity
    // fills at most size_of::<cpu_set_t>() bytes of it.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    let r =
        unsafe { libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `c` is below CPU_SETSIZE, the set's capacity.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Where a process's helper threads (telemetry, recorder and interval-log
/// writers) run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HelperCpus {
    /// Every CPU the process may use but this one (the loop's), so that no
    /// helper's system call or cache traffic sits on the loop's core when
    /// its timer fires. With only that CPU allowed, they stay there.
    AllBut(usize),
    /// This CPU only.
    On(usize),
    /// Wherever the scheduler puts them.
    Anywhere,
}

/// Sets the calling thread's CPUs for `helpers`; the threads it spawns from
/// now on inherit them (call it on the main thread before spawning any
/// helper; a loop thread then pins itself with [`pin_to_cpu`]). Best
/// effort, like the other steps.
pub fn place_helpers(helpers: HelperCpus) -> Step {
    const NAME: &str = "helper_cpus";
    let allowed = allowed_cpus();
    // The loop thread pins itself later from the narrowed mask this call
    // leaves; [`pin_to_cpu`] checks against the set the process had.
    let _ = PROCESS_CPUS.set(allowed.clone());
    let cpus: Vec<usize> = match helpers {
        HelperCpus::Anywhere => return Step::not_requested(NAME, "anywhere"),
        HelperCpus::AllBut(c) => allowed.iter().copied().filter(|&x| x != c).collect(),
        HelperCpus::On(c) => vec![c],
    };
    if cpus.is_empty() {
        return Step::refused(
            NAME,
            "no CPU left for the helper threads beside the loop's; they share it",
        );
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays below
    // CPU_SETSIZE (checked).
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for &c in &cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Step::refused(NAME, format!("cpu {c} is out of range"));
        }
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: valid set of the size passed.
    let r = unsafe { libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) };
    let list: Vec<String> = cpus.iter().map(|c| c.to_string()).collect();
    if r == 0 {
        Step::granted(NAME, format!("helper threads on cpu {}", list.join(",")))
    } else {
        Step::refused(
            NAME,
            format!("cpu {}: {}", list.join(","), errno_text(last_errno())),
        )
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1..=99 on Linux).
///
/// Needs root, `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least `priority`.
pub fn set_fifo_priority(priority: i32) -> Step {
    const NAME: &str = "sched_fifo";
    // SAFETY: plain libc queries.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if priority < lo || priority > hi {
        return Step::refused(
            NAME,
            format!("priority {priority} outside the SCHED_FIFO range {lo}..={hi}"),
        );
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: valid thread handle (self) and parameter.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if r != 0 {
        let hint = if r == libc::EPERM {
            " (needs root, CAP_SYS_NICE or RLIMIT_RTPRIO)"
        } else {
            ""
        };
        return Step::refused(
            NAME,
            format!("priority {priority}: {}{hint}", errno_text(r)),
        );
    }
    Step::granted(NAME, format!("SCHED_FIFO priority {priority}"))
}

/// Returns the calling thread to `SCHED_OTHER` (always permitted). Used by
/// helper threads that must not inherit a real-time priority.
pub fn set_normal_priority() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid thread handle (self) and parameter.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
}

/// Pins the calling thread to CPU `cpu` (`core_affinity`).
pub fn pin_to_cpu(cpu: usize) -> Step {
    const NAME: &str = "cpu_affinity";
    // The process's CPUs as they were before [`place_helpers`] narrowed the
    // calling thread's mask (which the loop thread inherits), else this
    // thread's own.
    let ids: Vec<core_affinity::CoreId> = match PROCESS_CPUS.get() {
        Some(v) => v.iter().map(|&id| core_affinity::CoreId { id }).collect(),
        None => match core_affinity::get_core_ids() {
            Some(v) => v,
            None => return Step::refused(NAME, "cannot read the CPUs available to this process"),
        },
    };
    let Some(id) = ids.iter().copied().find(|c| c.id == cpu) else {
        let have: Vec<String> = ids.iter().map(|c| c.id.to_string()).collect();
        return Step::refused(
            NAME,
            format!(
                "cpu {cpu} is not available (available: {})",
                have.join(", ")
            ),
        );
    };
    if core_affinity::set_for_current(id) {
        Step::granted(NAME, format!("pinned to cpu {cpu}"))
    } else {
        Step::refused(NAME, format!("cpu {cpu}: {}", errno_text(last_errno())))
    }
}

/// Largest stack pre-fault accepted by [`prefault_stack`] [KiB].
pub const MAX_PREFAULT_KIB: usize = 4096;

#[inline(never)]
fn touch_stack(pages: usize) -> u8 {
    let mut page = [0u8; 4096];
    // Writing through black_box forces the page to be materialised.
    std::hint::black_box(&mut page)[0] = 1;
    std::hint::black_box(&mut page)[4095] = 1;
    let below = if pages > 1 { touch_stack(pages - 1) } else { 0 };
    std::hint::black_box(page[0]).wrapping_add(below)
}

/// Touches `kib` KiB of the calling thread's stack so that those pages are
/// resident (with `mlockall`, they stay so): the loop's deepest call chain
/// then never page-faults. `kib` must leave room in the thread's stack
/// (the main thread has 8 MiB by default, spawned threads what they were
/// given); at most [`MAX_PREFAULT_KIB`].
pub fn prefault_stack(kib: usize) -> Step {
    const NAME: &str = "stack_prefault";
    if kib == 0 {
        return Step::not_requested(NAME, "0 KiB");
    }
    if kib > MAX_PREFAULT_KIB {
        return Step::refused(
            NAME,
            format!("{kib} KiB exceeds the limit of {MAX_PREFAULT_KIB} KiB"),
        );
    }
    std::hint::black_box(touch_stack(kib.div_ceil(4)));
    Step::granted(NAME, format!("{kib} KiB touched"))
}

/// Longest thread name Linux keeps (without the terminating NUL).
pub const MAX_THREAD_NAME: usize = 15;

/// Names the calling thread (`prctl(PR_SET_NAME)`, shown by `ps -L`, `top -H`,
/// `/proc/<pid>/task/<tid>/comm`). Names longer than 15 bytes are cut.
pub fn set_thread_name(name: &str) -> Step {
    const NAME: &str = "thread_name";
    let mut bytes: Vec<u8> = name
        .bytes()
        .filter(|b| *b != 0)
        .take(MAX_THREAD_NAME)
        .collect();
    let shown = String::from_utf8_lossy(&bytes).into_owned();
    bytes.push(0);
    // SAFETY: NUL-terminated buffer of at most 16 bytes, alive during the call.
    let r = unsafe { libc::prctl(libc::PR_SET_NAME, bytes.as_ptr() as libc::c_ulong, 0, 0, 0) };
    if r == 0 {
        Step::granted(NAME, shown)
    } else {
        Step::refused(NAME, format!("'{shown}': {}", errno_text(last_errno())))
    }
}

/// The name of the calling thread as the kernel knows it.
pub fn current_thread_name() -> String {
    let mut buf = [0u8; 16];
    // SAFETY: PR_GET_NAME writes at most 16 bytes.
    unsafe {
        libc::prctl(
            libc::PR_GET_NAME,
            buf.as_mut_ptr() as libc::c_ulong,
            0,
            0,
            0,
        )
    };
    let end = buf.iter().position(|b| *b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// What a loop thread asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtRequest {
    /// Thread name (≤ 15 bytes), e.g. `"omm-control"`; `None` = leave it.
    pub thread_name: Option<String>,
    /// Call [`lock_memory`] (process-wide).
    pub lock_memory: bool,
    /// `SCHED_FIFO` priority; 0 = stay `SCHED_OTHER`.
    pub priority: i32,
    /// Core to pin to; `None` = no pinning.
    pub cpu: Option<usize>,
    /// Stack to pre-fault [KiB]; 0 = none.
    pub prefault_stack_kib: usize,
}

impl Default for RtRequest {
    fn default() -> Self {
        Self {
            thread_name: None,
            lock_memory: true,
            priority: 80,
            cpu: None,
            prefault_stack_kib: 256,
        }
    }
}

/// What [`setup_thread`] obtained.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RtReport {
    /// `prctl(PR_SET_NAME)`.
    pub thread_name: Step,
    /// `mlockall`.
    pub memory_locked: Step,
    /// `core_affinity` pinning.
    pub cpu_pinned: Step,
    /// `SCHED_FIFO`.
    pub sched_fifo: Step,
    /// Stack pre-fault.
    pub stack_prefaulted: Step,
}

impl RtReport {
    /// The steps in the order they were applied.
    pub fn steps(&self) -> [&Step; 5] {
        [
            &self.thread_name,
            &self.memory_locked,
            &self.cpu_pinned,
            &self.sched_fifo,
            &self.stack_prefaulted,
        ]
    }

    /// One warning line per refused step.
    pub fn warnings(&self) -> Vec<String> {
        self.steps().iter().filter_map(|s| s.warning()).collect()
    }

    /// True when every requested step was granted.
    pub fn all_granted(&self) -> bool {
        self.steps().iter().all(|s| !s.requested || s.granted)
    }

    /// One line: `granted: a, b; refused: c; not requested: d`.
    pub fn one_line(&self) -> String {
        let pick = |f: &dyn Fn(&Step) -> bool| -> Vec<&str> {
            self.steps()
                .iter()
                .filter(|s| f(s))
                .map(|s| s.name)
                .collect()
        };
        let g = pick(&|s| s.requested && s.granted);
        let r = pick(&|s| s.requested && !s.granted);
        let n = pick(&|s| !s.requested);
        let mut out = format!(
            "granted: {}",
            if g.is_empty() {
                "-".into()
            } else {
                g.join(", ")
            }
        );
        if !r.is_empty() {
            out.push_str(&format!("; refused: {}", r.join(", ")));
        }
        if !n.is_empty() {
            out.push_str(&format!("; not requested: {}", n.join(", ")));
        }
        out
    }
}

/// Applies `req` to the calling thread (and `mlockall` to the process), in
/// the order name → memory lock → pinning → `SCHED_FIFO` → stack pre-fault.
/// Never fails: refused steps are reported (see [`RtReport::warnings`]).
pub fn setup_thread(req: &RtRequest) -> RtReport {
    let thread_name = match &req.thread_name {
        Some(n) => set_thread_name(n),
        None => Step::not_requested("thread_name", "unchanged"),
    };
    let memory_locked = if req.lock_memory {
        lock_memory()
    } else {
        Step::not_requested("mlockall", "lock_memory = false")
    };
    let cpu_pinned = match req.cpu {
        Some(cpu) => pin_to_cpu(cpu),
        None => Step::not_requested("cpu_affinity", "no cpu configured"),
    };
    let sched_fifo = if req.priority > 0 {
        set_fifo_priority(req.priority)
    } else {
        Step::not_requested("sched_fifo", "priority 0: SCHED_OTHER")
    };
    let stack_prefaulted = prefault_stack(req.prefault_stack_kib);
    RtReport {
        thread_name,
        memory_locked,
        cpu_pinned,
        sched_fifo,
        stack_prefaulted,
    }
}

/// `CLOCK_MONOTONIC` now [ns] (the time base of every `*_ns` ABI field).
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` instant `abs_ns`
/// (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`), resuming after
/// signals (`EINTR`). Returns at once when `abs_ns` has passed.
///
/// Real-time safe: no allocation, no lock.
#[inline]
pub fn sleep_until(abs_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (abs_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (abs_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; no remainder needed with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// The schedule of a periodic loop on absolute `CLOCK_MONOTONIC` deadlines,
/// and the project's one definition of an **overrun**: a deadline is missed
/// when the loop comes back to wait for it after it has passed. Missed
/// deadlines are skipped and counted, never caught up (no burst), as
/// cyclictest does. Used by every periodic loop (controller, plant/bridge
/// runtime, `omm-pingpong`), so their `overruns` counters mean the same.
///
/// Real-time safe: plain arithmetic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pacer {
    period_ns: u64,
    next_ns: u64,
    overruns: u64,
}

impl Pacer {
    /// A schedule whose first deadline is `first_ns`; `period_ns` ≥ 1.
    pub fn new(first_ns: u64, period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            next_ns: first_ns,
            overruns: 0,
        }
    }

    /// The deadline the loop waits for next [ns].
    #[inline]
    pub fn deadline(&self) -> u64 {
        self.next_ns
    }

    /// The period [ns].
    #[inline]
    pub fn period(&self) -> u64 {
        self.period_ns
    }

    /// Deadlines missed so far.
    #[inline]
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Sleeps until the current deadline ([`sleep_until`]).
    #[inline]
    pub fn sleep(&self) {
        sleep_until(self.next_ns);
    }

    /// Called when the cycle's work is done, at `now_ns`: moves to the next
    /// deadline, skipping (and counting) every deadline that has already
    /// passed. Returns the number skipped this time.
    #[inline]
    pub fn advance(&mut self, now_ns: u64) -> u64 {
        self.next_ns = self.next_ns.saturating_add(self.period_ns);
        if now_ns < self.next_ns {
            return 0;
        }
        let missed = (now_ns - self.next_ns) / self.period_ns + 1;
        self.overruns += missed;
        self.next_ns = self
            .next_ns
            .saturating_add(missed.saturating_mul(self.period_ns));
        missed
    }
}

static STOP: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_stop_signal(sig: libc::c_int) {
    // Async-signal-safe: two lock-free atomic stores, nothing else.
    LAST_SIGNAL.store(sig, Ordering::Relaxed);
    STOP.store(true, Ordering::Release);
}

/// Installs `sigaction` handlers for SIGINT and SIGTERM that set the stop
/// flag (the handler only stores to atomics: async-signal-safe). No
/// `SA_RESTART`: a blocking `ppoll` returns early so the loop notices soon.
pub fn install_stop_handler() -> Result<(), String> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: zeroed sigaction is a valid starting point; the handler is
        // an `extern "C" fn(c_int)`, matching sa_handler without SA_SIGINFO.
        let r = unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_stop_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, core::ptr::null_mut())
        };
        if r != 0 {
            return Err(format!(
                "sigaction({sig}): {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}

/// True once SIGINT/SIGTERM arrived or [`request_stop`] was called.
///
/// Real-time safe.
#[inline]
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Acquire)
}

/// Sets the stop flag (as the signal handler does).
pub fn request_stop() {
    STOP.store(true, Ordering::Release);
}

/// The signal that set the stop flag (0 = none yet, or [`request_stop`]).
pub fn stop_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::Relaxed)
}

/// Resident memory of this process, from `/proc/self/status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct MemUsage {
    /// `VmRSS` [KiB]: resident now.
    pub rss_kb: u64,
    /// `VmHWM` [KiB]: peak resident.
    pub hwm_kb: u64,
    /// `VmLck` [KiB]: locked by `mlock`.
    pub locked_kb: u64,
}

/// Reads [`MemUsage`]; zeros when `/proc` is unavailable. Not real-time safe.
pub fn mem_usage() -> MemUsage {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |key: &str| -> u64 {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    MemUsage {
        rss_kb: field("VmRSS:"),
        hwm_kb: field("VmHWM:"),
        locked_kb: field("VmLck:"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacer_skips_and_counts_missed_deadlines_without_bursting() {
        let mut p = Pacer::new(1_000, 1_000);
        // Work done before the next deadline (2000): no overrun.
        assert_eq!(p.advance(1_500), 0);
        assert_eq!(p.deadline(), 2_000);
        // Done exactly at the next deadline (3000): that one is missed.
        assert_eq!(p.advance(3_000), 1);
        assert_eq!(p.deadline(), 4_000);
        // A 3.5-period stall after the 4000 wake: 5000, 6000, 7000 missed.
        assert_eq!(p.advance(7_500), 3);
        assert_eq!(p.deadline(), 8_000);
        assert_eq!(p.overruns(), 4);
        // The schedule stays on the original grid.
        assert_eq!(p.deadline() % 1_000, 0);
    }

    #[test]
    fn thread_name_is_set_and_cut_to_15_bytes() {
        std::thread::spawn(|| {
            let s = set_thread_name("omm-control-with-a-long-tail");
            assert!(s.granted, "{s:?}");
            assert_eq!(current_thread_name(), "omm-control-wit");
            assert_eq!(s.detail, "omm-control-wit");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn refused_steps_warn_and_unrequested_do_not() {
        let bad_cpu = pin_to_cpu(100_000);
        assert!(bad_cpu.requested && !bad_cpu.granted);
        let w = bad_cpu.warning().unwrap();
        assert!(w.contains("cpu_affinity") && w.contains("100000"), "{w}");
        let bad_prio = set_fifo_priority(1000);
        assert!(!bad_prio.granted);
        assert!(bad_prio.detail.contains("range"), "{}", bad_prio.detail);
        assert!(Step::not_requested("x", "y").warning().is_none());
    }

    /// A CPU this process may run on (its cpuset need not contain CPU 0).
    fn allowed_cpu() -> usize {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity
        // fills at most size_of::<cpu_set_t>() bytes of it.
        let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
        let r = unsafe {
            libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set)
        };
        assert_eq!(r, 0, "sched_getaffinity: {}", errno_text(last_errno()));
        (0..libc::CPU_SETSIZE as usize)
            // SAFETY: `c` is below CPU_SETSIZE, the set's capacity.
            .find(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .expect("the process may run on at least one CPU")
    }

    #[test]
    fn setup_reports_every_step() {
        let cpu = allowed_cpu();
        let report = std::thread::spawn(move || {
            setup_thread(&RtRequest {
                thread_name: Some("omm-rt-test".into()),
                lock_memory: false,
                priority: 0,
                cpu: Some(cpu),
                prefault_stack_kib: 64,
            })
        })
        .join()
        .unwrap();
        assert!(report.thread_name.granted);
        assert!(!report.memory_locked.requested);
        assert!(!report.sched_fifo.requested);
        assert!(report.cpu_pinned.granted, "{:?}", report.cpu_pinned);
        assert!(report.stack_prefaulted.granted);
        assert!(report.one_line().starts_with("granted: thread_name"));
    }

    #[test]
    fn sleep_until_reaches_the_deadline() {
        let t0 = monotonic_ns();
        sleep_until(t0 + 2_000_000);
        assert!(monotonic_ns() >= t0 + 2_000_000);
        sleep_until(t0); // in the past: returns at once
    }

    #[test]
    fn stop_flag_and_memory_readouts() {
        install_stop_handler().unwrap();
        // SAFETY: raising a signal whose handler was just installed.
        unsafe { libc::raise(libc::SIGTERM) };
        assert!(stop_requested());
        assert_eq!(stop_signal(), libc::SIGTERM);
        let m = mem_usage();
        assert!(m.rss_kb > 0 && m.hwm_kb >= m.rss_kb, "{m:?}");
    }
}
