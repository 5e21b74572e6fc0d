//! ABI v1 drift test: the C header `shared/include/omm_abi.h` (compiled as C11
//! and as C++11) and the Python module `shared/python/omm_abi.py` must agree
//! with the Rust types of `omm_shared::abi` on every struct size and
//! alignment, every field (name, order, offset, size, element type and
//! length), every constant and every string (type names, default robot,
//! service names).
//!
//! How each side is made to report its *full* lists, not only what Rust knows:
//!
//! * Rust: the struct table below is checked at compile time to name every
//!   field with its exact type (a struct literal), the fields must tile the
//!   struct (no implicit padding), and `abi.rs` is scanned for `pub const`,
//!   `pub struct` and `pub fn` items that this test does not compare.
//! * C / C++: a generated program prints `offsetof` / `sizeof` / the type of
//!   every field (a field missing or renamed in the header fails to compile),
//!   the header is compiled with `-Wpadded -Werror` (no implicit padding, so
//!   the matching fields tile the struct and an extra field would change its
//!   size; C++ `-pedantic` also rejects a flexible array member), and
//!   `cc -dM -E` lists every `OMM_*` macro so an extra constant is caught.
//! * Python: the script walks `_fields_` of every `ctypes.Structure` in the
//!   module and every public upper-case constant, so extra or missing fields
//!   and constants show up as differences.
//!
//! Needs `cc`, `c++` and `python3` on `PATH` (the compilers can be overridden
//! with `CC` / `CXX`). When one is missing the test fails with a message
//! saying so; it never skips.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Output};

use omm_shared::abi::{self, qos, Command, ControllerStatus, PlantState, Trajectory};

// ---------------------------------------------------------------------------
// The one table of the ABI as Rust defines it
// ---------------------------------------------------------------------------

/// One field as a language reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Field {
    name: String,
    offset: usize,
    size: usize,
    /// Rust spelling: `u64`, `[f64; 6]`.
    ty: String,
}

/// One ABI struct as Rust defines it.
#[derive(Debug)]
struct AbiStruct {
    /// Rust and Python name.
    name: &'static str,
    /// C typedef name.
    c_name: &'static str,
    /// C macro holding the type name string.
    c_type_name_macro: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

/// Builds an [`AbiStruct`] from `Type, "c_typedef", "C_TYPE_NAME_MACRO", { field: type, ... }`.
///
/// The closure is never called: it only has to compile, which proves the
/// list names every field of the Rust struct, each with its exact type
/// (a struct literal must initialise all fields, the parameters have the
/// listed types). Order is checked by the offsets.
macro_rules! abi_struct {
    ($t:ident, $c:literal, $tn:literal, { $($f:ident: $ty:ty),+ $(,)? }) => {{
        let _every_field_listed_with_its_type = |$($f: $ty),+| $t { $($f),+ };
        AbiStruct {
            name: stringify!($t),
            c_name: $c,
            c_type_name_macro: $tn,
            type_name: $t::TYPE_NAME,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f).to_string(),
                offset: offset_of!($t, $f),
                size: size_of::<$ty>(),
                ty: stringify!($ty).to_string(),
            }),+],
        }
    }};
}

/// THE table: adding a field to an ABI struct means one edit here (plus the
/// field itself in abi.rs, omm_abi.h and omm_abi.py).
fn abi_structs() -> Vec<AbiStruct> {
    vec![
        abi_struct!(PlantState, "omm_PlantState", "OMM_PLANT_STATE_TYPE_NAME", {
            seq: u64,
            sim_time_ns: u64,
            stamp_ns: u64,
            applied_command_seq: u64,
            q: [f64; 6],
            qd: [f64; 6],
            wheel: [f64; 6],
            wheel_rate: [f64; 6],
            status: u32,
            _pad: u32,
        }),
        abi_struct!(Command, "omm_Command", "OMM_COMMAND_TYPE_NAME", {
            seq: u64,
            state_seq: u64,
            stamp_ns: u64,
            valid_until_ns: u64,
            wheel_rate: [f64; 6],
            arm_torque: [f64; 3],
            mode: u32,
            _pad: u32,
        }),
        abi_struct!(ControllerStatus, "omm_ControllerStatus", "OMM_CONTROLLER_STATUS_TYPE_NAME", {
            seq: u64,
            stamp_ns: u64,
            state_seq: u64,
            sim_time_ns: u64,
            cycles: u64,
            overruns: u64,
            hold_cycles: u64,
            seq_gaps: u64,
            faults: u64,
            error: [f64; 6],
            rho_hat: [f64; 3],
            w_norm: f64,
            compute_ns_last: u64,
            compute_ns_max: u64,
            wake_latency_ns_max: u64,
            mode: u32,
            controller: u32,
            hold_reason: u32,
            _pad: u32,
            traj_active_seq: u64,
            traj_time_left_ns: u64,
            traj_accepted: u64,
            traj_last_accepted_seq: u64,
            traj_last_refused_seq: u64,
            traj_refused: [u64; 9],
            traj_last_refusal: u32,
            reference: u32,
            traj_pending: u32,
            _pad2: u32,
            foreign_samples: u64,
            seq_resets: u64,
        }),
        abi_struct!(Trajectory, "omm_Trajectory", "OMM_TRAJECTORY_TYPE_NAME", {
            seq: u64,
            stamp_ns: u64,
            start_time_ns: u64,
            n_points: u32,
            flags: u32,
            time_from_start_ns: [u64; 64],
            q: [[f64; 6]; 64],
            qd: [[f64; 6]; 64],
            qdd: [[f64; 6]; 64],
        }),
    ]
}

/// Integer constants: (name, value). C spells them `OMM_<name>`, Python
/// `<name>`; the `qos` module's items get the prefix `QOS_`.
fn abi_constants() -> Vec<(&'static str, u64)> {
    macro_rules! constants {
        ($($n:ident),+ ; qos: $($q:ident),+) => {
            vec![
                $((stringify!($n), abi::$n as u64),)+
                $((concat!("QOS_", stringify!($q)), qos::$q as u64),)+
            ]
        };
    }
    constants!(
        STATUS_SAFE_STATE,
        STATUS_ESTOP,
        STATUS_ACTUATOR_FAULT,
        STATUS_SIMULATED,
        MODE_RUN,
        MODE_HOLD,
        HOLD_NO_STATE,
        HOLD_STALE,
        HOLD_SEQ_STUCK,
        HOLD_NON_FINITE,
        HOLD_OUT_OF_RANGE,
        HOLD_REARMING,
        HOLD_PLANT_FAULT,
        HOLD_SHUTDOWN,
        HOLD_FOREIGN,
        CONTROLLER_AHC,
        CONTROLLER_CTC,
        REFERENCE_SCENARIO,
        REFERENCE_TRAJECTORY,
        TRAJ_MAX_POINTS,
        TRAJ_FLAG_QD,
        TRAJ_FLAG_QDD,
        TRAJ_REFUSED_N_POINTS,
        TRAJ_REFUSED_NON_FINITE,
        TRAJ_REFUSED_TIMES,
        TRAJ_REFUSED_ENVELOPE,
        TRAJ_REFUSED_RATE,
        TRAJ_REFUSED_PAST,
        TRAJ_REFUSED_JUMP,
        TRAJ_REFUSED_QUEUE_FULL,
        TRAJ_REFUSED_NOT_FOLLOWING,
        TRAJ_REFUSAL_REASONS,
        CONTROLLER_TDE,
        CONTROLLER_AHC_TDE,
        MAX_ROBOT_NAME_LEN;
        qos: HISTORY_SIZE,
        SUBSCRIBER_BUFFER,
        MAX_SUBSCRIBERS,
        MAX_NODES,
        COMMAND_MAX_PUBLISHERS,
        MAX_PUBLISHERS,
        TRAJECTORY_MAX_PUBLISHERS,
        TRAJECTORY_HISTORY_SIZE,
        TRAJECTORY_SUBSCRIBER_BUFFER
    )
}

/// String constants other than the type names: (name, value), C `OMM_<name>`.
const ABI_STRINGS: [(&str, &str); 1] = [("DEFAULT_ROBOT", abi::DEFAULT_ROBOT)];

/// Service-name builders: `<name>_service` in Rust and Python,
/// `OMM_<NAME>_SERVICE_FMT` (printf) and `OMM_<NAME>_SERVICE(literal)` in C.
type ServiceFn = fn(&str) -> String;
const SERVICES: [(&str, ServiceFn); 4] = [
    ("state", abi::state_service),
    ("command", abi::command_service),
    ("status", abi::status_service),
    ("trajectory", abi::trajectory_service),
];

/// Robot names the service builders are evaluated with.
const SERVICE_ROBOTS: [&str; 2] = [abi::DEFAULT_ROBOT, "r1"];

/// Robot names run through `validate_robot_name` in Rust and Python.
fn robot_names_to_validate() -> Vec<String> {
    [
        "robot0", "r1", "R_2-b", "", "a/b", "robot 0", "a.b", "a\n", "rö",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(["x".repeat(64), "x".repeat(65), "ö".repeat(40)])
    .collect()
}

/// Public items of abi.rs this test knows it compares (besides the tables).
const KNOWN_FUNCTIONS: [&str; 6] = [
    "validate_robot_name",
    "state_service",
    "command_service",
    "status_service",
    "trajectory_service",
    "refusal_reason_name",
];

/// Codes run through `refusal_reason_name` in Rust and Python (0 and 10 are unknown).
const REFUSAL_CODES: [u32; 11] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];

// ---------------------------------------------------------------------------
// What a language reports
// ---------------------------------------------------------------------------

/// Everything one language reports, parsed from tab-separated lines:
/// `struct N size align`, `field N f offset size type`, `const K v`,
/// `str K v`, `error message`.
#[derive(Debug, Default)]
struct Report {
    structs: BTreeMap<String, (usize, usize)>,
    fields: BTreeMap<String, Vec<Field>>,
    consts: BTreeMap<String, u64>,
    strings: BTreeMap<String, String>,
    errors: Vec<String>,
}

impl Report {
    fn parse(text: &str) -> Self {
        let mut r = Report::default();
        for line in text.lines().filter(|l| !l.is_empty()) {
            let parts: Vec<&str> = line.split('\t').collect();
            let num = |s: &str| s.parse::<usize>().ok();
            match parts.as_slice() {
                ["struct", name, size, align] => match (num(size), num(align)) {
                    (Some(s), Some(a)) => {
                        if r.structs.insert(name.to_string(), (s, a)).is_some() {
                            r.errors.push(format!("struct {name} reported twice"));
                        }
                        r.fields.entry(name.to_string()).or_default();
                    }
                    _ => r.errors.push(format!("unparsable line: {line:?}")),
                },
                ["field", s, f, offset, size, ty] => match (num(offset), num(size)) {
                    (Some(offset), Some(size)) => {
                        r.fields.entry(s.to_string()).or_default().push(Field {
                            name: f.to_string(),
                            offset,
                            size,
                            ty: ty.to_string(),
                        })
                    }
                    _ => r.errors.push(format!("unparsable line: {line:?}")),
                },
                ["const", k, v] => match v.parse::<u64>() {
                    Ok(v) => {
                        if r.consts.insert(k.to_string(), v).is_some() {
                            r.errors.push(format!("constant {k} reported twice"));
                        }
                    }
                    Err(_) => r.errors.push(format!("unparsable line: {line:?}")),
                },
                ["str", k, v] => {
                    if r.strings.insert(k.to_string(), v.to_string()).is_some() {
                        r.errors.push(format!("string {k} reported twice"));
                    }
                }
                ["error", msg] => r.errors.push(msg.to_string()),
                _ => r.errors.push(format!("unparsable line: {line:?}")),
            }
        }
        r
    }

    /// What every binding must report, from the Rust definitions.
    fn expected(with_robot_validation: bool) -> Self {
        let mut r = Report::default();
        for s in abi_structs() {
            r.structs.insert(s.name.into(), (s.size, s.align));
            r.fields.insert(s.name.into(), s.fields.clone());
            r.strings
                .insert(format!("{}.type_name", s.name), s.type_name.into());
        }
        for (k, v) in abi_constants() {
            r.consts.insert(k.into(), v);
        }
        for (k, v) in ABI_STRINGS {
            r.strings.insert(k.into(), v.into());
        }
        for robot in SERVICE_ROBOTS {
            for (svc, f) in SERVICES {
                r.strings
                    .insert(format!("{svc}_service({robot})"), f(robot));
            }
        }
        if with_robot_validation {
            for code in REFUSAL_CODES {
                r.strings.insert(
                    format!("refusal_reason_name({code})"),
                    abi::refusal_reason_name(code).into(),
                );
            }
            for (i, name) in robot_names_to_validate().iter().enumerate() {
                let verdict = match abi::validate_robot_name(name) {
                    Ok(()) => "ok",
                    Err(_) => "err",
                };
                r.strings
                    .insert(format!("validate_robot_name[{i}]"), verdict.into());
            }
        }
        r
    }

    /// Every difference between `self` (Rust) and `other` (a binding).
    fn diff(&self, other: &Report) -> Vec<String> {
        let mut out = Vec::new();
        diff_maps(
            "struct (size, align)",
            &self.structs,
            &other.structs,
            &mut out,
        );
        let names: BTreeSet<&String> = self.fields.keys().chain(other.fields.keys()).collect();
        for name in names {
            let (a, b) = (self.fields.get(name), other.fields.get(name));
            let (Some(a), Some(b)) = (a, b) else {
                continue; // already reported as a missing / extra struct
            };
            if a == b {
                continue;
            }
            out.push(format!("{name}: field lists differ (rust | binding):"));
            for i in 0..a.len().max(b.len()) {
                let show = |f: Option<&Field>| match f {
                    Some(f) => format!("{} @{} {}B {}", f.name, f.offset, f.size, f.ty),
                    None => "<none>".to_string(),
                };
                let (fa, fb) = (a.get(i), b.get(i));
                let mark = if fa == fb { "  " } else { "!!" };
                out.push(format!("  {mark} #{i}: {} | {}", show(fa), show(fb)));
            }
        }
        diff_maps("constant", &self.consts, &other.consts, &mut out);
        diff_maps("string", &self.strings, &other.strings, &mut out);
        out.extend(other.errors.iter().map(|e| format!("reported error: {e}")));
        out
    }

    fn summary(&self) -> String {
        format!(
            "{} structs, {} fields, {} constants, {} strings",
            self.structs.len(),
            self.fields.values().map(Vec::len).sum::<usize>(),
            self.consts.len(),
            self.strings.len()
        )
    }
}

fn diff_maps<V: PartialEq + std::fmt::Debug>(
    what: &str,
    rust: &BTreeMap<String, V>,
    other: &BTreeMap<String, V>,
    out: &mut Vec<String>,
) {
    for (k, v) in rust {
        match other.get(k) {
            None => out.push(format!("{what} {k}: missing in the binding (rust {v:?})")),
            Some(o) if o != v => out.push(format!("{what} {k}: rust {v:?}, binding {o:?}")),
            Some(_) => {}
        }
    }
    for (k, o) in other {
        if !rust.contains_key(k) {
            out.push(format!(
                "{what} {k}: only in the binding ({o:?}), not in Rust"
            ));
        }
    }
}

fn assert_matches(lang: &str, report: &Report, with_robot_validation: bool) {
    let diff = Report::expected(with_robot_validation).diff(report);
    assert!(
        diff.is_empty(),
        "ABI drift between Rust (shared/src/abi.rs) and {lang}:\n{}\n\
         Fix the binding (or the table in tests/tests/abi_bindings.rs) so all agree.",
        diff.join("\n")
    );
    println!("{lang}: matches Rust ({})", report.summary());
}

// ---------------------------------------------------------------------------
// Tools, paths
// ---------------------------------------------------------------------------

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

fn include_dir() -> PathBuf {
    repo_root().join("shared").join("include")
}

fn python_dir() -> PathBuf {
    repo_root().join("shared").join("python")
}

/// A fresh scratch directory for one test.
fn scratch_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("abi_bindings-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the scratch directory");
    dir
}

/// `$var` if set and non-empty, else `default`.
fn tool(var: &str, default: &str) -> String {
    std::env::var(var)
        .ok()
        .filter(|v| !v.trim().is_empty())
        .unwrap_or_else(|| default.to_string())
}

/// Runs a tool; panics with a clear message when it is not installed or fails.
fn run(program: &str, args: &[&str], what: &str) -> Output {
    let out = match Process::new(program).args(args).output() {
        Ok(out) => out,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => panic!(
            "`{program}` not found on PATH: the ABI drift test needs it to check {what} \
             (install gcc/g++ and python3 >= 3.11; CI installs them). This test does not skip."
        ),
        Err(e) => panic!("cannot run `{program}` for {what}: {e}"),
    };
    assert!(
        out.status.success(),
        "`{program} {}` failed ({}) while checking {what}:\n--- stdout\n{}\n--- stderr\n{}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

// ---------------------------------------------------------------------------
// C and C++
// ---------------------------------------------------------------------------

/// Prints the ABI as C or C++ sees it; generated from the Rust table so a
/// field or macro missing in the header is a compile error.
fn c_program() -> String {
    let mut c = String::from(
        r#"/* Generated by tests/tests/abi_bindings.rs. */
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "omm_abi.h"

#define OMM_TEST_TYPES(X) \
    X(uint8_t, "u8") X(uint16_t, "u16") X(uint32_t, "u32") X(uint64_t, "u64") \
    X(int8_t, "i8") X(int16_t, "i16") X(int32_t, "i32") X(int64_t, "i64") \
    X(float, "f32") X(double, "f64")

#ifdef __cplusplus
#include <type_traits>
template <typename T> struct Kind {
    static const char *name() { return "?"; }
    enum { is_array = 0 };
    static size_t elem() { return sizeof(T); }
};
#define OMM_TEST_SCALAR(T, N) \
    template <> struct Kind<T> { \
        static const char *name() { return N; } \
        enum { is_array = 0 }; \
        static size_t elem() { return sizeof(T); } \
    };
OMM_TEST_TYPES(OMM_TEST_SCALAR)
template <typename T, size_t N> struct Kind<T[N]> {
    static const char *name() { return Kind<T>::name(); }
    enum { is_array = 1 };
    static size_t elem() { return sizeof(T); }
};
#define FIELD_KIND(S, f) (Kind<decltype(((S *)0)->f)>::name())
#define FIELD_IS_ARRAY(S, f) ((int)Kind<decltype(((S *)0)->f)>::is_array)
#define FIELD_ELEM(S, f) (Kind<decltype(((S *)0)->f)>::elem())
#define FIELD_KIND2(S, f) (Kind<std::remove_reference<decltype(((S *)0)->f[0][0])>::type>::name())
#else
/* Arrays decay to pointers in a _Generic controlling expression. */
#define OMM_TEST_NAME_CASE(T, N) T: N, T *: N,
#define OMM_TEST_PTR_CASE(T, N) T *: 0,
#define OMM_TEST_SIZE_CASE(T, N) T: sizeof(T), T *: sizeof(T),
#define FIELD_KIND(S, f) _Generic((((S *)0)->f), OMM_TEST_TYPES(OMM_TEST_NAME_CASE) default: "?")
#define FIELD_IS_ARRAY(S, f) _Generic((&((S *)0)->f), OMM_TEST_TYPES(OMM_TEST_PTR_CASE) default: 1)
#define FIELD_ELEM(S, f) \
    _Generic((((S *)0)->f), OMM_TEST_TYPES(OMM_TEST_SIZE_CASE) default: (size_t)1)
#define FIELD_KIND2(S, f) \
    _Generic((((S *)0)->f[0][0]), OMM_TEST_TYPES(OMM_TEST_NAME_CASE) default: "?")
#endif

static void field(const char *s, const char *f, size_t offset, size_t size, const char *kind,
                  int is_array, size_t elem) {
    if (is_array) {
        printf("field\t%s\t%s\t%zu\t%zu\t[%s; %zu]\n", s, f, offset, size, kind, size / elem);
    } else {
        printf("field\t%s\t%s\t%zu\t%zu\t%s\n", s, f, offset, size, kind);
    }
}

#define FIELD(name, S, f) \
    field(name, #f, offsetof(S, f), sizeof(((S *)0)->f), FIELD_KIND(S, f), FIELD_IS_ARRAY(S, f), \
          FIELD_ELEM(S, f))

/* A two-dimensional array field `T f[N][M]`, reported as `[[T; M]; N]`. */
#define FIELD2(name, S, f) \
    printf("field\t%s\t%s\t%zu\t%zu\t[[%s; %zu]; %zu]\n", name, #f, offsetof(S, f), \
           sizeof(((S *)0)->f), FIELD_KIND2(S, f), \
           sizeof(((S *)0)->f[0]) / sizeof(((S *)0)->f[0][0]), \
           sizeof(((S *)0)->f) / sizeof(((S *)0)->f[0]))

static void service(const char *key, const char *from_fmt, const char *from_literal,
                    const char *literal_macro) {
    printf("str\t%s\t%s\n", key, from_fmt);
    if (strcmp(from_fmt, from_literal) != 0) {
        printf("error\t%s gives %s but the _FMT macro gives %s\n", literal_macro, from_literal,
               from_fmt);
    }
}

int main(void) {
    char buf[256];
"#,
    );
    for s in abi_structs() {
        let (n, c_name) = (s.name, s.c_name);
        writeln!(
            c,
            "    printf(\"struct\\t%s\\t%zu\\t%zu\\n\", \"{n}\", sizeof({c_name}), \
             (size_t)OMM_ALIGNOF({c_name}));"
        )
        .unwrap();
        for f in &s.fields {
            let m = if f.ty.starts_with("[[") {
                "FIELD2"
            } else {
                "FIELD"
            };
            writeln!(c, "    {m}(\"{n}\", {c_name}, {});", f.name).unwrap();
        }
        writeln!(
            c,
            "    printf(\"str\\t%s\\t%s\\n\", \"{n}.type_name\", {});",
            s.c_type_name_macro
        )
        .unwrap();
    }
    for (k, _) in abi_constants() {
        writeln!(
            c,
            "    printf(\"const\\t%s\\t%llu\\n\", \"{k}\", (unsigned long long)(OMM_{k}));"
        )
        .unwrap();
    }
    for (k, _) in ABI_STRINGS {
        writeln!(c, "    printf(\"str\\t%s\\t%s\\n\", \"{k}\", OMM_{k});").unwrap();
    }
    for robot in SERVICE_ROBOTS {
        for (svc, _) in SERVICES {
            let m = format!("OMM_{}_SERVICE", svc.to_uppercase());
            writeln!(
                c,
                "    snprintf(buf, sizeof buf, {m}_FMT, \"{robot}\");\n    \
                 service(\"{svc}_service({robot})\", buf, {m}(\"{robot}\"), \"{m}(\\\"{robot}\\\")\");"
            )
            .unwrap();
        }
    }
    c.push_str("    return 0;\n}\n");
    c
}

/// Compiles the generated program with `compiler` (C or C++), runs it and
/// parses what it prints.
fn c_report(lang: &str, compiler: &str, std_flag: &str, test: &str) -> Report {
    let dir = scratch_dir(test);
    let src = dir.join("abi_print.c");
    std::fs::write(&src, c_program()).expect("write the C program");
    let exe = dir.join("abi_print");
    let include = include_dir();
    let mut args = vec![
        std_flag,
        "-Wall",
        "-Wextra",
        "-Wpadded",
        "-pedantic",
        "-Werror",
        "-I",
        include.to_str().expect("UTF-8 path"),
    ];
    if lang.starts_with("C++") {
        args.extend(["-x", "c++"]);
    }
    args.extend([
        src.to_str().expect("UTF-8 path"),
        "-o",
        exe.to_str().expect("UTF-8 path"),
    ]);
    run(
        compiler,
        &args,
        &format!("shared/include/omm_abi.h as {lang}"),
    );
    let out = run(
        exe.to_str().expect("UTF-8 path"),
        &[],
        &format!("omm_abi.h as {lang}"),
    );
    let report = Report::parse(&String::from_utf8_lossy(&out.stdout));
    let _ = std::fs::remove_dir_all(&dir);
    report
}

#[test]
fn c_header_matches_rust_as_c11() {
    let cc = tool("CC", "cc");
    let report = c_report("C11", &cc, "-std=c11", "c11");
    assert_matches(&format!("C11 ({cc} -std=c11)"), &report, false);
}

#[test]
fn c_header_matches_rust_as_cxx11() {
    let cxx = tool("CXX", "c++");
    let report = c_report("C++11", &cxx, "-std=c++11", "cxx11");
    assert_matches(&format!("C++11 ({cxx} -std=c++11)"), &report, false);
}

/// `cc -dM -E` lists every macro the header defines: each object-like
/// `OMM_*` macro must be one this test compares with Rust.
#[test]
fn c_header_defines_no_macro_rust_does_not_have() {
    let dir = scratch_dir("macros");
    let src = dir.join("macros.c");
    std::fs::write(&src, "#include \"omm_abi.h\"\n").expect("write the C file");
    let include = include_dir();
    let cc = tool("CC", "cc");
    let out = run(
        &cc,
        &[
            "-std=c11",
            "-dM",
            "-E",
            "-I",
            include.to_str().expect("UTF-8 path"),
            src.to_str().expect("UTF-8 path"),
        ],
        "the macros of shared/include/omm_abi.h",
    );
    let _ = std::fs::remove_dir_all(&dir);

    let mut known: BTreeSet<String> = BTreeSet::new();
    known.extend(abi_constants().iter().map(|(k, _)| format!("OMM_{k}")));
    known.extend(ABI_STRINGS.iter().map(|(k, _)| format!("OMM_{k}")));
    known.extend(
        abi_structs()
            .iter()
            .map(|s| s.c_type_name_macro.to_string()),
    );
    known.extend(
        SERVICES
            .iter()
            .map(|(svc, _)| format!("OMM_{}_SERVICE_FMT", svc.to_uppercase())),
    );

    let text = String::from_utf8_lossy(&out.stdout);
    let mut object_like = BTreeSet::new();
    let mut function_like = BTreeSet::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("#define OMM_") else {
            continue;
        };
        let end = rest.find([' ', '(']).unwrap_or(rest.len());
        let name = format!("OMM_{}", &rest[..end]);
        if rest[end..].starts_with('(') {
            function_like.insert(name);
        } else {
            object_like.insert(name);
        }
    }
    let extra: Vec<&String> = object_like.difference(&known).collect();
    let missing: Vec<&String> = known.difference(&object_like).collect();
    assert!(
        extra.is_empty() && missing.is_empty(),
        "omm_abi.h macros differ from the Rust ABI:\n  only in C (add them to abi.rs and the \
         tables of this test, or remove them): {extra:?}\n  missing in C: {missing:?}"
    );
    let expected_fn: BTreeSet<String> = SERVICES
        .iter()
        .map(|(svc, _)| format!("OMM_{}_SERVICE", svc.to_uppercase()))
        .chain(["OMM_STATIC_ASSERT".into(), "OMM_ALIGNOF".into()])
        .collect();
    assert_eq!(
        function_like, expected_fn,
        "function-like OMM_* macros of omm_abi.h"
    );
    println!(
        "omm_abi.h: {} object-like and {} function-like OMM_* macros, all accounted for",
        object_like.len(),
        function_like.len()
    );
}

// ---------------------------------------------------------------------------
// Python
// ---------------------------------------------------------------------------

/// Prints the ABI as ctypes sees it: every `ctypes.Structure` of the module
/// with all of `_fields_`, every public upper-case constant, the service
/// builders and the robot-name check.
const PYTHON_SCRIPT: &str = r#"
import ctypes, inspect, json, sys

sys.path.insert(0, sys.argv[1])
import omm_abi as m

args = json.loads(sys.argv[2])
out = []

def emit(*parts):
    out.append("\t".join(str(p) for p in parts))

def error(msg):
    emit("error", msg)

UNSIGNED = (ctypes.c_ubyte, ctypes.c_ushort, ctypes.c_uint, ctypes.c_ulong, ctypes.c_ulonglong)
SIGNED = (ctypes.c_byte, ctypes.c_short, ctypes.c_int, ctypes.c_long, ctypes.c_longlong)

def kind(t):
    if isinstance(t, type) and issubclass(t, ctypes.Array):
        return f"[{kind(t._type_)}; {t._length_}]"
    if t in UNSIGNED:
        return f"u{8 * ctypes.sizeof(t)}"
    if t in SIGNED:
        return f"i{8 * ctypes.sizeof(t)}"
    if t is ctypes.c_float:
        return "f32"
    if t is ctypes.c_double:
        return "f64"
    return "?" + getattr(t, "__name__", repr(t))

if "iceoryx2" in sys.modules:
    error("importing omm_abi imported iceoryx2; it must stay importable without it")

if sys.byteorder != "little":
    error(f"host byte order is {sys.byteorder}; ABI v1 is little-endian")

for name in getattr(m, "__all__", []):
    if not hasattr(m, name):
        error(f"__all__ names {name}, which the module does not define")

structs = [
    v for v in vars(m).values()
    if inspect.isclass(v) and issubclass(v, ctypes.Structure) and v.__module__ == m.__name__
]
for S in structs:
    n = S.__name__
    if S.__bases__ != (ctypes.Structure,):
        error(f"{n} must derive directly from ctypes.Structure, not {S.__bases__}")
    if "_pack_" in vars(S):
        error(f"{n} sets _pack_; ABI v1 uses natural alignment with explicit padding")
    emit("struct", n, ctypes.sizeof(S), ctypes.alignment(S))
    for entry in S._fields_:
        if len(entry) != 2:
            error(f"{n}.{entry[0]} is a bit field")
        f, t = entry[0], entry[1]
        d = getattr(S, f)
        emit("field", n, f, d.offset, d.size, kind(t))
    if not isinstance(vars(S).get("type_name"), staticmethod):
        error(f"{n}.type_name must be a @staticmethod (iceoryx2 calls {n}.type_name())")
    emit("str", f"{n}.type_name", S.type_name())

for k, v in sorted(vars(m).items()):
    if k.startswith("_") or not k.isupper():
        continue
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        error(f"public constant {k} has unexpected type {type(v).__name__}")
    elif isinstance(v, int):
        emit("const", k, v)
    else:
        emit("str", k, v)

for robot in args["service_robots"]:
    for svc in args["services"]:
        emit("str", f"{svc}_service({robot})", getattr(m, f"{svc}_service")(robot))

for code in args["refusal_codes"]:
    emit("str", f"refusal_reason_name({code})", m.refusal_reason_name(code))

for i, name in enumerate(args["validate"]):
    try:
        m.validate_robot_name(name)
        verdict = "ok"
    except ValueError:
        verdict = "err"
    emit("str", f"validate_robot_name[{i}]", verdict)

print("\n".join(out))
"#;

#[test]
fn python_module_matches_rust() {
    let args = serde_json::json!({
        "service_robots": SERVICE_ROBOTS,
        "services": SERVICES.iter().map(|(s, _)| *s).collect::<Vec<_>>(),
        "validate": robot_names_to_validate(),
        "refusal_codes": REFUSAL_CODES,
    })
    .to_string();
    let dir = python_dir();
    // -I: isolated (no user site, no PYTHON* variables); -B: no __pycache__ in the tree.
    let out = run(
        "python3",
        &[
            "-I",
            "-B",
            "-c",
            PYTHON_SCRIPT,
            dir.to_str().expect("UTF-8 path"),
            &args,
        ],
        "shared/python/omm_abi.py",
    );
    let version = run(
        "python3",
        &["-I", "-c", "import sys; print(sys.version.split()[0])"],
        "the Python version",
    );
    let report = Report::parse(&String::from_utf8_lossy(&out.stdout));
    assert_matches(
        &format!(
            "Python {} (ctypes)",
            String::from_utf8_lossy(&version.stdout).trim()
        ),
        &report,
        true,
    );
}

// ---------------------------------------------------------------------------
// Rust: the table itself is complete
// ---------------------------------------------------------------------------

/// The fields of every struct tile it exactly (explicit padding only), so
/// a binding whose matching fields have the same offsets and sizes and whose
/// struct has the same size cannot hide another field.
#[test]
fn rust_table_tiles_every_struct() {
    for s in abi_structs() {
        let mut end = 0;
        for f in &s.fields {
            assert_eq!(
                f.offset, end,
                "{}.{} starts at {} but the previous field ends at {end}: implicit padding",
                s.name, f.name, f.offset
            );
            end = f.offset + f.size;
        }
        assert_eq!(end, s.size, "{}: implicit padding at the end", s.name);
        assert_eq!(s.size % s.align, 0);
    }
}

/// Every public `const`, `struct` and `fn` of abi.rs is in this test's tables,
/// so a constant added to Rust alone makes this test fail.
#[test]
fn rust_table_covers_every_public_item_of_abi_rs() {
    const SOURCE: &str = include_str!("../../shared/src/abi.rs");
    let mut consts = BTreeSet::new();
    let mut strs = BTreeSet::new();
    let mut structs = BTreeSet::new();
    let mut fns = BTreeSet::new();
    let mut in_qos = false;
    for line in SOURCE.lines() {
        if line.starts_with("pub mod qos") {
            in_qos = true;
            continue;
        }
        if line.starts_with('}') {
            in_qos = false;
        }
        let top_level = !line.starts_with(char::is_whitespace);
        let t = line.trim_start();
        if let Some(rest) = t
            .strip_prefix("pub const ")
            .filter(|r| !r.starts_with("fn "))
        {
            let (name, ty) = rest.split_once(':').expect("`pub const NAME: T`");
            let ty = ty.split('=').next().unwrap_or("").trim();
            let name = if in_qos {
                format!("QOS_{name}")
            } else if top_level {
                name.to_string()
            } else if name == "TYPE_NAME" {
                continue; // associated const of a struct, compared as `<S>.type_name`
            } else {
                panic!("abi.rs: associated const {name} is not compared by this test");
            };
            if ty.contains("str") {
                strs.insert(name);
            } else {
                consts.insert(name);
            }
        } else if let Some(rest) = t.strip_prefix("pub struct ") {
            structs.insert(
                rest.split([' ', '{', '<', '('])
                    .next()
                    .unwrap_or("")
                    .to_string(),
            );
        } else if let Some(rest) = t.strip_prefix("pub fn ").filter(|_| top_level) {
            fns.insert(rest.split(['(', '<']).next().unwrap_or("").to_string());
        }
    }
    let table_consts: BTreeSet<String> =
        abi_constants().iter().map(|(k, _)| k.to_string()).collect();
    let table_strs: BTreeSet<String> = ABI_STRINGS.iter().map(|(k, _)| k.to_string()).collect();
    let table_structs: BTreeSet<String> =
        abi_structs().iter().map(|s| s.name.to_string()).collect();
    let table_fns: BTreeSet<String> = KNOWN_FUNCTIONS.iter().map(|f| f.to_string()).collect();
    assert!(
        !consts.is_empty() && !structs.is_empty(),
        "scanning abi.rs found nothing"
    );
    let hint = "update the tables of tests/tests/abi_bindings.rs (and omm_abi.h / omm_abi.py)";
    assert_eq!(consts, table_consts, "integer constants of abi.rs: {hint}");
    assert_eq!(strs, table_strs, "string constants of abi.rs: {hint}");
    assert_eq!(structs, table_structs, "structs of abi.rs: {hint}");
    assert_eq!(fns, table_fns, "public functions of abi.rs: {hint}");
    // The service builders of the table are the ones named `<svc>_service`.
    for (svc, f) in SERVICES {
        assert!(fns.contains(&format!("{svc}_service")));
        assert_eq!(f("x"), format!("omm/x/{svc}"));
    }
}
