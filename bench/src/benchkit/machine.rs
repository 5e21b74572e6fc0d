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

/// What the kernel says about its preemption model at run time.
#[derive(Debug, Default)]
struct PreemptFiles {
    /// `/sys/kernel/realtime` (`1` on PREEMPT_RT).
    realtime: Option<String>,
    /// `/sys/kernel/debug/sched/preempt` (dynamic preemption switch).
    debug_preempt: Option<String>,
    /// `/proc/cmdline`.
    cmdline: String,
}

impl PreemptFiles {
    fn read() -> Self {
        Self {
            realtime: read("/sys/kernel/realtime"),
            debug_preempt: read("/sys/kernel/debug/sched/preempt"),
            cmdline: read("/proc/cmdline").unwrap_or_default(),
        }
    }
}

/// Describes the preemption model of this machine (see [`preemption_from`]).
fn preemption(version: &str, cfg: Option<&str>) -> String {
    preemption_from(&PreemptFiles::read(), version, cfg)
}

/// Describes the preemption model from `/sys/kernel/realtime`, the dynamic
/// preemption switch in debugfs, `preempt=` on the command line, the kernel
/// configuration and `uname -v`, in that order of authority.
fn preemption_from(files: &PreemptFiles, version: &str, cfg: Option<&str>) -> String {
    if files.realtime.as_deref() == Some("1") {
        return "PREEMPT_RT (/sys/kernel/realtime = 1)".into();
    }
    let mut parts = Vec::new();
    if let Some(dynamic) = &files.debug_preempt {
        // e.g. "none (voluntary) full": the current mode is in parentheses.
        if let Some(cur) = dynamic
            .split_whitespace()
            .find(|w| w.starts_with('('))
            .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_string())
        {
            return format!("PREEMPT_DYNAMIC, current mode {cur} (/sys/kernel/debug/sched/preempt); not PREEMPT_RT");
        }
    }
    let preempt_arg = files
        .cmdline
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
    fn preemption_from_each_source_in_order_of_authority() {
        let none = PreemptFiles::default();
        let cfg = "CONFIG_PREEMPT_NONE=y\nCONFIG_PREEMPT_DYNAMIC=y\n# CONFIG_PREEMPT is not set\n";
        let uname = "#1 SMP PREEMPT_DYNAMIC";
        // Build default of a dynamic kernel, nothing on the command line.
        let p = preemption_from(&none, uname, Some(cfg));
        assert!(
            p.starts_with("PREEMPT_DYNAMIC, mode none (build default CONFIG_PREEMPT_NONE=y"),
            "{p}"
        );
        assert!(p.ends_with("not PREEMPT_RT"), "{p}");
        // preempt= on the command line overrides the build default.
        let cmdline = PreemptFiles {
            cmdline: "root=/dev/vda preempt=full quiet".into(),
            ..PreemptFiles::default()
        };
        let p = preemption_from(&cmdline, uname, Some(cfg));
        assert!(
            p.starts_with("PREEMPT_DYNAMIC, mode full (preempt=full"),
            "{p}"
        );
        // The debugfs switch names the current mode, above both.
        let debugfs = PreemptFiles {
            debug_preempt: Some("none (voluntary) full".into()),
            ..cmdline
        };
        let p = preemption_from(&debugfs, uname, Some(cfg));
        assert!(
            p.starts_with("PREEMPT_DYNAMIC, current mode voluntary"),
            "{p}"
        );
        // /sys/kernel/realtime = 1 is PREEMPT_RT, whatever else says.
        let rt = PreemptFiles {
            realtime: Some("1".into()),
            ..debugfs
        };
        assert_eq!(
            preemption_from(&rt, uname, Some(cfg)),
            "PREEMPT_RT (/sys/kernel/realtime = 1)"
        );
        // CONFIG_PREEMPT_RT without the sysfs flag.
        let p = preemption_from(&none, uname, Some("CONFIG_PREEMPT_RT=y\n"));
        assert_eq!(p, "PREEMPT_RT (CONFIG_PREEMPT_RT=y)");
        // No configuration: only uname -v is left.
        let p = preemption_from(&none, uname, None);
        assert_eq!(
            p,
            "PREEMPT_DYNAMIC (mode unknown), from uname -v; not PREEMPT_RT"
        );
        let p = preemption_from(&none, "#1 SMP", None);
        assert!(p.starts_with("none or voluntary"), "{p}");
    }

    #[test]
    fn describe_reads_this_machine() {
        let m = describe();
        assert!(m.cpus >= 1 && !m.kernel_release.is_empty(), "{m:?}");
        assert!(
            m.preemption.contains("PREEMPT") || m.preemption.contains("none"),
            "{m:?}"
        );
    }
}
