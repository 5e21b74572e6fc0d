//! Drift test of the hand-kept header `plant/capi/include/omm_bridge.h`
//! against the Rust library `omm_bridge` (crate `omm-bridge-capi`):
//!
//! * every struct: size, alignment, and each field's offset, size and C type
//!   (the Rust tables below are checked at compile time to name every field
//!   with its exact type; a C program prints `offsetof`/`sizeof` and
//!   `_Static_assert`s each field's type);
//! * every constant: the set of `OMM_BRIDGE_*` macros (`cc -dM -E`) equals
//!   the Rust table, and each value matches;
//! * every function: the set declared in the header equals the set of
//!   `#[no_mangle]` functions in `plant/capi/src/`, and each C signature is
//!   the one the Rust function has (Rust: coercion to the spelled-out
//!   function-pointer type; C: `__builtin_types_compatible_p`; C++:
//!   `std::is_same`);
//! * the program links against `libomm_bridge.so` and checks
//!   `omm_bridge_api_version()` and `omm_bridge_config_init`'s defaults, and
//!   `omm_bridge.hpp` compiles as C++17 with `-Wall -Wextra -Werror`.
//!
//! Needs `cc` and `c++` (or `CC` / `CXX`); fails, never skips, without them.

use omm_bridge::port::{self, Port};
use omm_bridge::runtime::{self, BackendVtable, CActuation, Config, Latency, Report, Stats};
use omm_shared::abi::{Command, PlantState};
use omm_tests::{capi_lib_dir, repo_root, temp_dir};
use std::collections::BTreeSet;
use std::ffi::{c_char, c_int, c_void};
use std::fmt::Write as _;
use std::mem::{align_of, offset_of, size_of};
use std::path::Path;
use std::process::Command as Process;

/// The C spelling of a Rust type of the API (as `stringify!` prints it).
fn c_type(rust: &str) -> String {
    let t: String = rust.split_whitespace().collect::<Vec<_>>().join(" ");
    let t = t
        .replace(" :: ", "::")
        .replace(" <", "<")
        .replace("< ", "<")
        .replace(" >", ">")
        .replace(" ;", ";")
        .replace("omm_bridge::runtime::", "");
    match t.as_str() {
        "u32" => "uint32_t",
        "i32" => "int32_t",
        "u64" => "uint64_t",
        "f64" => "double",
        "c_int" => "int",
        "()" => "void",
        "[f64; 6]" => "double[6]",
        "[f64; 3]" => "double[3]",
        "*const c_char" => "const char *",
        "*mut c_void" => "void *",
        "*const Config" => "const omm_bridge_config *",
        "*mut Config" => "omm_bridge_config *",
        "*const BackendVtable" => "const omm_bridge_backend *",
        "*const c_int" => "const int *",
        "*mut c_int" => "int *",
        "*mut Report" => "omm_bridge_report *",
        "*mut Port" => "omm_bridge_port *",
        "*const Port" => "const omm_bridge_port *",
        "*mut PlantState" => "omm_PlantState *",
        "*mut CActuation" => "omm_bridge_actuation *",
        "*mut u32" => "uint32_t *",
        "*mut Command" => "omm_Command *",
        "Stats" => "omm_bridge_stats",
        "Latency" => "omm_bridge_latency",
        "Option<runtime::ReadFn>" | "Option<ReadFn>" => "void (*)(void *, omm_PlantState *)",
        "Option<runtime::WriteFn>" | "Option<WriteFn>" => {
            "void (*)(void *, const omm_bridge_actuation *)"
        }
        "Option<runtime::AdvanceFn>" | "Option<AdvanceFn>" => "void (*)(void *, uint64_t)",
        "Option<runtime::StatusBitsFn>" | "Option<StatusBitsFn>" => "uint32_t (*)(void *)",
        other => panic!("no C spelling for the Rust type `{other}`: add it to c_type()"),
    }
    .to_string()
}

/// One field: name, offset, size, C type.
type Field = (&'static str, usize, usize, String);

/// One struct: C name, size, alignment, fields.
struct CStruct {
    c_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

/// `Type, "c_name", { field: type, ... }`; the closure proves at compile
/// time that the list names every field with its exact type.
macro_rules! c_struct {
    ($t:ident, $c:literal, { $($f:ident: $ty:ty),+ $(,)? }) => {{
        let _every_field_listed_with_its_type = |$($f: $ty),+| $t { $($f),+ };
        CStruct {
            c_name: $c,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((stringify!($f), offset_of!($t, $f), size_of::<$ty>(), c_type(stringify!($ty)))),+],
        }
    }};
}

fn structs() -> Vec<CStruct> {
    vec![
        c_struct!(Config, "omm_bridge_config", {
            struct_size: u32,
            mode: u32,
            robot: *const c_char,
            period_ns: u64,
            deadline_ns: u64,
            duration_ns: u64,
            lockstep_timeout_ns: u64,
            priority: i32,
            cpu: i32,
            lock_memory: u32,
            handle_signals: u32,
            out_dir: *const c_char,
        }),
        c_struct!(CActuation, "omm_bridge_actuation", {
            wheel_rate: [f64; 6],
            arm_torque: [f64; 3],
        }),
        c_struct!(BackendVtable, "omm_bridge_backend", {
            user: *mut c_void,
            read: Option<runtime::ReadFn>,
            write: Option<runtime::WriteFn>,
            advance: Option<runtime::AdvanceFn>,
            status_bits: Option<runtime::StatusBitsFn>,
        }),
        c_struct!(Latency, "omm_bridge_latency", {
            p50: u64, p90: u64, p99: u64, p999: u64, p9999: u64, max: u64, count: u64, mean: u64,
        }),
        c_struct!(Stats, "omm_bridge_stats", {
            cycles: u64,
            overruns: u64,
            late_answers: u64,
            unanswered_periods: u64,
            safe_state_cycles: u64,
            stale_commands: u64,
            hold_commands: u64,
            non_finite_commands: u64,
            commands_received: u64,
            states_answered: u64,
            unmatched_commands: u64,
            discarded_commands: u64,
            lockstep_timeouts: u64,
            peer_waits: u64,
            states_published: u64,
            send_errors: u64,
        }),
        c_struct!(Report, "omm_bridge_report", {
            struct_size: u32,
            mode: u32,
            stats: Stats,
            round_trip: Latency,
            sense_to_actuate: Latency,
            sim_time_s: f64,
            wall_s: f64,
        }),
    ]
}

/// Every `OMM_BRIDGE_*` constant: (name, value).
fn constants() -> Vec<(&'static str, i64)> {
    macro_rules! c {
        ($($p:path),+ $(,)?) => {
            vec![$((stringify!($p).rsplit("::").next().unwrap().trim(), $p as i64)),+]
        };
    }
    c![
        omm_bridge::OMM_BRIDGE_API_VERSION,
        omm_bridge::OMM_BRIDGE_OK,
        omm_bridge::OMM_BRIDGE_TIMEOUT,
        omm_bridge::OMM_BRIDGE_ERR_INVALID_ARGUMENT,
        omm_bridge::OMM_BRIDGE_ERR_CONFIG,
        omm_bridge::OMM_BRIDGE_ERR_ROBOT_TAKEN,
        omm_bridge::OMM_BRIDGE_ERR_IPC,
        omm_bridge::OMM_BRIDGE_ERR_IO,
        omm_bridge::OMM_BRIDGE_ERR_PANIC,
        runtime::OMM_BRIDGE_MODE_REALTIME,
        runtime::OMM_BRIDGE_MODE_PACED,
        runtime::OMM_BRIDGE_MODE_LOCKSTEP,
        port::OMM_BRIDGE_VERDICT_APPLY,
        port::OMM_BRIDGE_VERDICT_NO_COMMAND,
        port::OMM_BRIDGE_VERDICT_HOLD,
        port::OMM_BRIDGE_VERDICT_STALE,
        port::OMM_BRIDGE_VERDICT_NON_FINITE,
    ]
}

/// Every exported function: (name, C function-pointer type). Each entry
/// coerces the Rust function to the spelled-out Rust type (a compile error
/// when they differ) and derives the C type from the same spelling.
fn functions() -> Vec<(&'static str, String)> {
    macro_rules! f {
        ($($path:path => fn($($a:ty),*) -> $r:ty;)+) => {{
            let mut v = Vec::new();
            $(
                let _: unsafe extern "C" fn($($a),*) -> $r = $path;
                let args: Vec<String> = vec![$(c_type(stringify!($a))),*];
                let args = if args.is_empty() { "void".to_string() } else { args.join(", ") };
                v.push((
                    stringify!($path).rsplit("::").next().unwrap().trim(),
                    format!("{} (*)({args})", c_type(stringify!($r))),
                ));
            )+
            v
        }};
    }
    f! {
        omm_bridge::omm_bridge_api_version => fn() -> u32;
        omm_bridge::omm_bridge_last_error => fn() -> *const c_char;
        omm_bridge::omm_bridge_status_name => fn(c_int) -> *const c_char;
        runtime::omm_bridge_config_init => fn(*mut Config) -> c_int;
        runtime::omm_bridge_run => fn(*const Config, *const BackendVtable, *const c_int, *mut Report) -> c_int;
        runtime::omm_bridge_request_stop => fn() -> ();
        port::omm_bridge_port_open => fn(*const Config, *mut c_int) -> *mut Port;
        port::omm_bridge_port_publish => fn(*mut Port, *mut PlantState) -> c_int;
        port::omm_bridge_port_wait_command => fn(*mut Port, u64, u64, *mut CActuation, *mut u32, *mut Command) -> c_int;
        port::omm_bridge_port_controller_present => fn(*const Port) -> c_int;
        port::omm_bridge_port_report => fn(*const Port, *mut Report) -> c_int;
        port::omm_bridge_port_close => fn(*mut Port, *mut Report) -> c_int;
    }
}

fn include_dirs() -> [std::path::PathBuf; 2] {
    [
        repo_root().join("plant").join("capi").join("include"),
        repo_root().join("shared").join("include"),
    ]
}

fn compiler(var: &str, default: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| default.to_string())
}

fn run(cmd: &mut Process, what: &str) -> String {
    let o = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {what} (install gcc/g++; .ci/run does): {e}"));
    assert!(
        o.status.success(),
        "{what} failed ({}):\n{}{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The header's field, struct, constant and function checks as C (or C++) source.
fn program(cpp: bool) -> String {
    let mut s =
        String::from("#include \"omm_bridge.h\"\n#include <stdio.h>\n#include <stddef.h>\n");
    let same = |a: &str, b: &str| {
        if cpp {
            format!("static_assert(std::is_same<{a}, {b}>::value, \"{a} is not {b}\");\n")
        } else {
            format!("_Static_assert(__builtin_types_compatible_p({a}, {b}), \"{a} is not {b}\");\n")
        }
    };
    if cpp {
        s += "#include <type_traits>\n";
    }
    for st in structs() {
        for (f, _, _, ty) in &st.fields {
            let member = if cpp {
                format!("decltype({}::{f})", st.c_name)
            } else {
                format!("__typeof__((({} *)0)->{f})", st.c_name)
            };
            // C++ has no abstract declarator `double[6]` in is_same for
            // function pointers written the C way; both accept these forms.
            s += &same(&member, ty);
        }
    }
    for (name, ty) in functions() {
        let f = if cpp {
            format!("decltype(&{name})")
        } else {
            format!("__typeof__(&{name})")
        };
        s += &same(&f, &ty);
    }
    s += "int main(void) {\n";
    for st in structs() {
        let _ = writeln!(
            s,
            "    printf(\"struct {0} %zu %zu\\n\", sizeof({0}), (size_t)_Alignof({0}));",
            st.c_name
        );
        for (f, _, _, _) in &st.fields {
            let _ = writeln!(
                s,
                "    printf(\"field {0}.{1} %zu %zu\\n\", offsetof({0}, {1}), sizeof((({0} *)0)->{1}));",
                st.c_name, f
            );
        }
    }
    for (name, _) in constants() {
        let _ = writeln!(
            s,
            "    printf(\"const {name} %lld\\n\", (long long)({name}));"
        );
    }
    s += "    omm_bridge_config c;\n    if (omm_bridge_config_init(&c) != OMM_BRIDGE_OK) return 1;\n";
    s += "    printf(\"defaults %u %u %llu %llu %d %d %u %u\\n\", c.struct_size, c.mode, \
          (unsigned long long)c.period_ns, (unsigned long long)c.lockstep_timeout_ns, c.priority, \
          c.cpu, c.lock_memory, c.handle_signals);\n";
    s += "    printf(\"version %u\\n\", omm_bridge_api_version());\n    return 0;\n}\n";
    if cpp {
        s = s.replace("_Alignof", "alignof");
    }
    s
}

fn expected() -> String {
    let mut s = String::new();
    for st in structs() {
        let _ = writeln!(s, "struct {} {} {}", st.c_name, st.size, st.align);
        let mut end = 0;
        for (f, off, size, _) in &st.fields {
            let _ = writeln!(s, "field {}.{f} {off} {size}", st.c_name);
            assert_eq!(
                *off, end,
                "{}.{f}: implicit padding before it in Rust",
                st.c_name
            );
            end = off + size;
        }
        assert_eq!(end, st.size, "{}: implicit padding at the end", st.c_name);
    }
    for (name, v) in constants() {
        let _ = writeln!(s, "const {name} {v}");
    }
    let d = runtime::default_config();
    let _ = writeln!(
        s,
        "defaults {} {} {} {} {} {} {} {}",
        d.struct_size,
        d.mode,
        d.period_ns,
        d.lockstep_timeout_ns,
        d.priority,
        d.cpu,
        d.lock_memory,
        d.handle_signals
    );
    let _ = writeln!(s, "version {}", omm_bridge::OMM_BRIDGE_API_VERSION);
    s
}

fn compile_and_run(dir: &Path, cpp: bool, lib: &Path) -> String {
    let (src, exe, cc, std) = if cpp {
        (
            "check.cpp",
            "check_cpp",
            compiler("CXX", "c++"),
            "-std=c++17",
        )
    } else {
        ("check.c", "check_c", compiler("CC", "cc"), "-std=c11")
    };
    let src = dir.join(src);
    std::fs::write(&src, program(cpp)).unwrap();
    let exe = dir.join(exe);
    let mut cmd = Process::new(&cc);
    cmd.args([std, "-Wall", "-Wextra", "-Wpadded", "-Werror"]);
    for d in include_dirs() {
        cmd.arg("-I").arg(d);
    }
    cmd.arg(&src)
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lomm_bridge")
        .arg(format!("-Wl,-rpath,{}", lib.display()));
    run(&mut cmd, &format!("{cc} {}", src.display()));
    run(&mut Process::new(&exe), &exe.display().to_string())
}

#[test]
fn header_matches_the_library_in_c_and_cpp() {
    let lib = capi_lib_dir();
    let dir = temp_dir("c-api-header");
    let want = expected();
    for cpp in [false, true] {
        let got = compile_and_run(&dir, cpp, &lib);
        let lang = if cpp { "C++" } else { "C" };
        let (w, g): (BTreeSet<&str>, BTreeSet<&str>) =
            (want.lines().collect(), got.lines().collect());
        assert!(
            w == g,
            "{lang}: omm_bridge.h and the Rust library differ.\nonly in Rust: {:#?}\nonly in the header: {:#?}",
            w.difference(&g).collect::<Vec<_>>(),
            g.difference(&w).collect::<Vec<_>>()
        );
    }
}

#[test]
fn header_declares_exactly_the_exported_functions_and_constants() {
    let header = repo_root()
        .join("plant")
        .join("capi")
        .join("include")
        .join("omm_bridge.h");
    let text = std::fs::read_to_string(&header).unwrap();
    // Declarations: a line that is not a comment, with `omm_bridge_x(`.
    let declared: BTreeSet<String> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with(['*', '/']))
        .flat_map(|l| {
            l.match_indices("omm_bridge_")
                .filter_map(|(i, _)| {
                    let rest = &l[i..];
                    let name: String = rest
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    rest[name.len()..].starts_with('(').then_some(name)
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let mut exported = BTreeSet::new();
    let src = repo_root().join("plant").join("capi").join("src");
    for e in std::fs::read_dir(&src).unwrap() {
        let text = std::fs::read_to_string(e.unwrap().path()).unwrap();
        let mut next = false;
        for l in text.lines() {
            if l.trim() == "#[no_mangle]" {
                next = true;
            } else if next {
                let i = l.find("fn ").expect("#[no_mangle] on a fn") + 3;
                exported.insert(
                    l[i..]
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect::<String>(),
                );
                next = false;
            }
        }
    }
    let tabled: BTreeSet<String> = functions().iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        declared,
        exported,
        "functions declared in {} vs #[no_mangle] in {}",
        header.display(),
        src.display()
    );
    assert_eq!(
        tabled, exported,
        "this test's function table vs #[no_mangle]"
    );

    // Macros: every OMM_BRIDGE_* the header defines is in the table.
    let mut cmd = Process::new(compiler("CC", "cc"));
    cmd.args(["-dM", "-E", "-x", "c"]);
    for d in include_dirs() {
        cmd.arg("-I").arg(d);
    }
    cmd.arg(&header);
    let macros: BTreeSet<String> = run(&mut cmd, "cc -dM -E omm_bridge.h")
        .lines()
        .filter_map(|l| l.strip_prefix("#define "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with("OMM_BRIDGE_"))
        .map(str::to_string)
        .collect();
    let tabled: BTreeSet<String> = constants().iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        macros, tabled,
        "OMM_BRIDGE_* macros of the header vs the Rust constants"
    );
}

#[test]
fn cpp_wrapper_compiles_as_cpp17_without_warnings() {
    let dir = temp_dir("c-api-hpp");
    let src = dir.join("hpp.cpp");
    std::fs::write(
        &src,
        "#include \"omm_bridge.hpp\"\n\
         struct Dev { void read(omm_PlantState &) {} void write(const omm_bridge_actuation &) {} \
         uint32_t status_bits() const { return OMM_STATUS_SIMULATED; } };\n\
         struct Bare { void read(omm_PlantState &) {} void write(const omm_bridge_actuation &) {} };\n\
         int main() { Dev d; Bare b; auto v = omm::bridge::backend_of(d); auto w = omm::bridge::backend_of(b);\n\
         return (v.status_bits != nullptr && v.advance == nullptr && w.status_bits == nullptr) ? 0 : 1; }\n",
    )
    .unwrap();
    let lib = capi_lib_dir();
    let exe = dir.join("hpp");
    let mut cmd = Process::new(compiler("CXX", "c++"));
    cmd.args(["-std=c++17", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]);
    for d in include_dirs() {
        cmd.arg("-I").arg(d);
    }
    cmd.arg(&src)
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lomm_bridge")
        .arg(format!("-Wl,-rpath,{}", lib.display()));
    run(&mut cmd, "c++ omm_bridge.hpp");
    run(
        &mut Process::new(&exe),
        "the wrapper's detection of optional callbacks",
    );
}
