//! Run folders: the one rule for where every omm process and command writes
//! its outputs, so no run ever overwrites another's files.
//!
//! * Without `--out`: a fresh folder `out/<command>/<UTC timestamp>/`
//!   (`20261221-164702`, with `-2`, `-3`, … when that second is taken),
//!   created exclusively, and `out/<command>/latest` (a symlink) pointing at
//!   it. Two runs started in the same second get two folders.
//! * With `--out DIR`: `DIR` is used only when it is absent or empty;
//!   otherwise the start is refused (a usage error naming `DIR`) unless
//!   `--force` is given. A refused start writes nothing anywhere.
//! * A process started by another one (`omm run` starts `omm-plant` and
//!   `omm-controller` with `--out RUN_DIR`) owns only its sub-folder
//!   (`RUN_DIR/plant/`, `RUN_DIR/controller/`): [`claim_sub`] applies the
//!   same empty-or-`--force` rule to that sub-folder, so a hand-started
//!   `omm-plant --out RUN_DIR` is refused instead of overwriting the run's
//!   `plant/` files.
//!
//! Used by `omm` (every subcommand that writes), `omm-controller` and
//! `omm-plant`.

use std::path::{Path, PathBuf};

/// Root of the default run folders (relative to the working directory).
pub const ROOT: &str = "out";
/// Name of the link to the newest run folder of a command.
pub const LATEST: &str = "latest";

/// Why a run folder cannot be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OutError {
    /// `DIR` holds files of another run and `--force` was not given.
    NotEmpty(PathBuf),
    /// The file system refused (create, read).
    Io(PathBuf, String),
}

impl std::fmt::Display for OutError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotEmpty(p) => write!(
                f,
                "{} is not empty (another run's outputs); choose an empty or new \
                 directory, omit --out for a fresh out/<command>/<timestamp>/ folder, \
                 or pass --force to write into it anyway",
                p.display()
            ),
            Self::Io(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for OutError {}

/// True when `dir` is absent or an empty directory.
fn is_empty_or_absent(dir: &Path) -> Result<bool, OutError> {
    match std::fs::read_dir(dir) {
        Ok(mut it) => Ok(it.next().is_none()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(true),
        Err(e) => Err(OutError::Io(dir.to_path_buf(), e.to_string())),
    }
}

/// `YYYYMMDD-HHMMSS` (UTC) of the Unix time `secs`.
pub fn timestamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

fn now_secs() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Environment variable: `OMM_OUT_FORCE=1` acts as `--force` for every
/// process that inherits it (a supervisor that restarts a process into the
/// same `--out`; the integration tests, which restart plants and
/// controllers into one folder).
pub const FORCE_ENV: &str = "OMM_OUT_FORCE";

/// True when [`FORCE_ENV`] is `1`.
pub fn force_from_env() -> bool {
    std::env::var_os(FORCE_ENV).is_some_and(|v| v == "1")
}

/// The run folder of `command`: `out` (given: empty, absent, or `force`)
/// or a fresh `root/<command>/<timestamp>/` with its `latest` link. The
/// folder exists when this returns.
pub fn run_dir(command: &str, out: Option<&Path>, force: bool) -> Result<PathBuf, OutError> {
    run_dir_in(Path::new(ROOT), command, out, force || force_from_env())
}

/// [`run_dir`] with another root than `out/` (tests).
pub fn run_dir_in(
    root: &Path,
    command: &str,
    out: Option<&Path>,
    force: bool,
) -> Result<PathBuf, OutError> {
    if let Some(dir) = out {
        if !force && !is_empty_or_absent(dir)? {
            return Err(OutError::NotEmpty(dir.to_path_buf()));
        }
        std::fs::create_dir_all(dir).map_err(|e| OutError::Io(dir.to_path_buf(), e.to_string()))?;
        return Ok(dir.to_path_buf());
    }
    let base = root.join(command);
    std::fs::create_dir_all(&base).map_err(|e| OutError::Io(base.clone(), e.to_string()))?;
    let stamp = timestamp(now_secs());
    let mut n = 1u32;
    let dir = loop {
        let name = if n == 1 {
            stamp.clone()
        } else {
            format!("{stamp}-{n}")
        };
        let d = base.join(&name);
        match std::fs::create_dir(&d) {
            Ok(()) => break d,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 10_000 => n += 1,
            Err(e) => return Err(OutError::Io(d, e.to_string())),
        }
    };
    link_latest(&base, &dir);
    Ok(dir)
}

/// Points `base/latest` at `dir` (atomically: a new link renamed over the
/// old one). Best effort: a file system without symlinks keeps no link.
fn link_latest(base: &Path, dir: &Path) {
    let Some(name) = dir.file_name() else { return };
    let tmp = base.join(format!(".{LATEST}.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    #[cfg(unix)]
    {
        if std::os::unix::fs::symlink(name, &tmp).is_ok()
            && std::fs::rename(&tmp, base.join(LATEST)).is_err()
        {
            let _ = std::fs::remove_file(&tmp);
        }
    }
}

/// Claims `parent/sub/` for a process whose outputs go there: refused when
/// it holds files, unless `force`; created. A process started with `--out
/// RUN_DIR` by `omm run` finds `RUN_DIR/<sub>/` absent and takes it.
pub fn claim_sub(parent: &Path, sub: &str, force: bool) -> Result<PathBuf, OutError> {
    let force = force || force_from_env();
    let dir = parent.join(sub);
    if !force && !is_empty_or_absent(&dir)? {
        return Err(OutError::NotEmpty(dir));
    }
    std::fs::create_dir_all(&dir).map_err(|e| OutError::Io(dir.clone(), e.to_string()))?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("omm-outdir-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn timestamps_are_utc_civil_dates() {
        assert_eq!(timestamp(0), "19700101-000000");
        // 2026-12-21 16:47:02 UTC
        assert_eq!(timestamp(1_797_871_622), "20261221-164702");
        // 2000-02-29 23:59:59 UTC (leap day)
        assert_eq!(timestamp(951_868_799), "20000229-235959");
    }

    #[test]
    fn default_folders_are_fresh_and_latest_follows() {
        let root = tmp("default");
        let a = run_dir_in(&root, "sim", None, false).unwrap();
        let b = run_dir_in(&root, "sim", None, false).unwrap();
        assert_ne!(a, b, "two runs in the same second get two folders");
        assert!(a.is_dir() && b.is_dir());
        let latest = std::fs::read_link(root.join("sim").join(LATEST)).unwrap();
        assert_eq!(Path::new(b.file_name().unwrap()), latest);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_non_empty_out_is_refused_unless_forced() {
        let root = tmp("given");
        let d = root.join("mine");
        assert_eq!(run_dir_in(&root, "run", Some(&d), false).unwrap(), d);
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        let e = run_dir_in(&root, "run", Some(&d), false).unwrap_err();
        assert_eq!(e, OutError::NotEmpty(d.clone()));
        assert!(e.to_string().contains("--force"), "{e}");
        assert_eq!(run_dir_in(&root, "run", Some(&d), true).unwrap(), d);
        assert!(claim_sub(&d, "plant", false).is_ok());
        std::fs::write(d.join("plant").join("summary.json"), "{}").unwrap();
        assert!(claim_sub(&d, "plant", false).is_err());
        assert!(claim_sub(&d, "plant", true).is_ok());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
