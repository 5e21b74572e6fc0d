//! The machine a benchmark ran on: CPU, kernel, preemption model, timer
//! frequency, clock source, virtualisation (everything best effort: a
//! missing file gives "unknown", never an error).

use serde::Serialize;
use std::path::Path;

/// What `omm bench` reports about the machine.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of `/proc/cpuinfo`.
    pub cpu_model: String,
    /// CPUs available to this process.
    pub cpus: usize,
    /// True when `/proc/cpuinfo` has the `hypervisor` flag (a guest VM).
    pub virtualized: bool,
    /// `uname -r`.
    pub kernel_release: String,
    /// `uname -v`.
    pub kernel_version: String,
    /// The preemption model, with how it was found.
    pub preemption: String,
    /// `CONFIG_HZ` when the kernel configuration is readable.
    pub hz: Option<u32>,
    /// `/sys/devices/system/clocksource/clocksource0/current_clocksource`.
    pub clocksource: String,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

/// The kernel configuration from `/proc/config.gz` (via `zcat`) or
/// `/boot/config-<release>`.
fn kernel_config(release: &str) -> Option<String> {
    if Path::new("/proc/config.gz").exists() {
        if let Ok(out) = std::process::Command::new("zcat")
            .arg("/proc/config.gz")
            .output()
        {
            if out.status.success() {
                return Some(String::from_utf8_lossy(&out.stdout).into_owned());
            }
        }
    }
    std::fs::read_to_string(format!("/boot/config-{release}")).ok()
}

fn config_set(cfg: &str, key: &str) -> bool {
    cfg.lines().any(|l| l.trim() == format!("{key}=y"))
}

/// Describes the preemption model from `/sys/kernel/realtime`, the dynamic
/// preemption switch in debugfs, `preempt=` on the command line, the kernel
/// configuration and `uname -v`, in that order of authority.
fn preemption(version: &str, cfg: Option<&str>) -> String {
    if read("/sys/kernel/realtime").as_deref() == Some("1") {
        return "PREEMPT_RT (/sys/kernel/realtime = 1)".into();
    }
    let mut parts = Vec::new();
    if let Some(dynamic) = read("/sys/kernel/debug/sched/preempt") {
        // e.g. "none (voluntary) full": the current mode is in parentheses.
        if let Some(cur) = dynamic
            .split_whitespace()
            .find(|w| w.starts_with('('))
            .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_string())
        {
            return format!("PREEMPT_DYNAMIC, current mode {cur} (/sys/kernel/debug/sched/preempt); not PREEMPT_RT");
        }
    }
    let cmdline = read("/proc/cmdline").unwrap_or_default();
    let preempt_arg = cmdline
        .split_whitespace()
        .take_while(|w| *w != "--")
        .find_map(|w| w.strip_prefix("preempt="))
        .map(str::to_string);
    if let Some(cfg) = cfg {
        let base = [
            ("CONFIG_PREEMPT_RT", "full real-time"),
            ("CONFIG_PREEMPT_NONE", "none"),
            ("CONFIG_PREEMPT_VOLUNTARY", "voluntary"),
            ("CONFIG_PREEMPT_LAZY", "lazy"),
            ("CONFIG_PREEMPT", "full"),
        ]
        .iter()
        .find(|(k, _)| config_set(cfg, k))
        .map(|(k, v)| (*k, *v));
        if config_set(cfg, "CONFIG_PREEMPT_RT") {
            return "PREEMPT_RT (CONFIG_PREEMPT_RT=y)".into();
        }
        let dynamic = config_set(cfg, "CONFIG_PREEMPT_DYNAMIC");
        match (dynamic, base, &preempt_arg) {
            (true, _, Some(arg)) => parts.push(format!(
                "PREEMPT_DYNAMIC, mode {arg} (preempt={arg} on the kernel command line)"
            )),
            (true, Some((k, v)), None) => parts.push(format!(
                "PREEMPT_DYNAMIC, mode {v} (build default {k}=y, no preempt= on the command line)"
            )),
            (false, Some((k, v)), _) => parts.push(format!("{v} ({k}=y)")),
            _ => {}
        }
    }
    if parts.is_empty() {
        let v = version;
        let model = if v.contains("PREEMPT_RT") {
            "PREEMPT_RT"
        } else if v.contains("PREEMPT_DYNAMIC") {
            "PREEMPT_DYNAMIC (mode unknown)"
        } else if v.contains("PREEMPT") {
            "PREEMPT (full)"
        } else {
            "none or voluntary (no PREEMPT in uname -v)"
        };
        parts.push(format!("{model}, from uname -v"));
    }
    parts.push("not PREEMPT_RT".into());
    parts.join("; ")
}

/// Collects the description of this machine.
pub fn describe() -> Machine {
    let cpuinfo = read("/proc/cpuinfo").unwrap_or_default();
    let cpu_model = cpuinfo
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == "model name").then(|| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let virtualized = cpuinfo
        .lines()
        .filter(|l| l.starts_with("flags"))
        .any(|l| l.split_whitespace().any(|f| f == "hypervisor"));
    let kernel_release = read("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into());
    let kernel_version = read("/proc/sys/kernel/version").unwrap_or_else(|| "unknown".into());
    let cfg = kernel_config(&kernel_release);
    let hz = cfg.as_deref().and_then(|c| {
        c.lines()
            .find_map(|l| l.strip_prefix("CONFIG_HZ="))
            .and_then(|v| v.trim().parse().ok())
    });
    Machine {
        cpu_model,
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        virtualized,
        preemption: preemption(&kernel_version, cfg.as_deref()),
        kernel_release,
        kernel_version,
        hz,
        clocksource: read("/sys/devices/system/clocksource/clocksource0/current_clocksource")
            .unwrap_or_else(|| "unknown".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preemption_from_config_and_uname() {
        let cfg = "CONFIG_PREEMPT_NONE=y\nCONFIG_PREEMPT_DYNAMIC=y\n# CONFIG_PREEMPT is not set\n";
        let p = preemption("#1 SMP PREEMPT_DYNAMIC", Some(cfg));
        if read("/sys/kernel/realtime").is_none()
            && read("/sys/kernel/debug/sched/preempt").is_none()
            && !read("/proc/cmdline")
                .unwrap_or_default()
                .contains("preempt=")
        {
            assert!(p.starts_with("PREEMPT_DYNAMIC, mode none"), "{p}");
            let p = preemption("#1 SMP PREEMPT_DYNAMIC", None);
            assert!(p.contains("from uname -v"), "{p}");
        }
        let m = describe();
        assert!(m.cpus >= 1 && !m.kernel_release.is_empty());
    }
}
