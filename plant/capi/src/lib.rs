//! `libomm_bridge`: the bridge runtime of [`omm_plant::bridge`] as a C ABI
//! library, so that motor-driver bridges written in C or C++ (EtherCAT
//! masters, CANopen stacks, vendors' SDKs) get the runtime's timing, safety
//! rules, counters and histograms without a Rust toolchain of their own and
//! without iceoryx2's C bindings.
//!
//! The header is `plant/capi/include/omm_bridge.h` (it includes
//! `shared/include/omm_abi.h` for the samples); the C++17 RAII wrapper is
//! `plant/capi/include/omm_bridge.hpp`. `docs/c-api.md` is the user's guide
//! (install, pkg-config, CMake). The header is kept by hand; the drift test
//! `tests/tests/c_api_header.rs` compiles it and compares every size,
//! offset, constant and function signature with the Rust definitions here.
//!
//! Two APIs:
//!
//! * **The runtime** ([`runtime`]): a config struct, a vtable of C callbacks
//!   (`read`, `write`, `advance`, `status_bits` with a user pointer) and
//!   [`runtime::omm_bridge_run`], which is [`omm_plant::bridge::Bridge::run`]
//!   over those callbacks.
//! * **The port** ([`port`]): for bridges that own their cycle (an EtherCAT
//!   master's distributed clock): open, publish a state, wait for the
//!   command answering it with a timeout, close.
//!
//! Every exported function runs behind [`guard`] (no panic crosses the FFI
//! boundary: a panic becomes [`OMM_BRIDGE_ERR_PANIC`]), returns a status code
//! and leaves a message for [`omm_bridge_last_error`] when it fails. The
//! per-cycle calls (`omm_bridge_port_publish`, `omm_bridge_port_wait_command`,
//! and the loop inside `omm_bridge_run`) allocate nothing in steady state
//! (`tests/tests/c_api_no_alloc.rs`).

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub mod port;
pub mod runtime;

/// Version of this C API (`OMM_BRIDGE_API_VERSION`).
pub const OMM_BRIDGE_API_VERSION: u32 = 1;

/// Success.
pub const OMM_BRIDGE_OK: c_int = 0;
/// `omm_bridge_port_wait_command`: the command for the state did not arrive
/// within the timeout (not an error; the actuation is still filled).
pub const OMM_BRIDGE_TIMEOUT: c_int = 1;
/// A NULL pointer or a `struct_size` that does not match this library.
pub const OMM_BRIDGE_ERR_INVALID_ARGUMENT: c_int = -1;
/// A configuration field out of range (the message names it and the range).
pub const OMM_BRIDGE_ERR_CONFIG: c_int = -2;
/// Another plant or bridge already serves this robot.
pub const OMM_BRIDGE_ERR_ROBOT_TAKEN: c_int = -4;
/// iceoryx2 set-up or a send failed (the message names the service).
pub const OMM_BRIDGE_ERR_IPC: c_int = -5;
/// Writing the outputs (summary, histogram) failed.
pub const OMM_BRIDGE_ERR_IO: c_int = -6;
/// A panic inside the library was caught at the boundary (a bug: report it).
pub const OMM_BRIDGE_ERR_PANIC: c_int = -7;

/// An error of an exported call: the code and the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error {
    /// One of the `OMM_BRIDGE_ERR_*` codes.
    pub code: c_int,
    /// What is wrong, where, and the valid range.
    pub message: String,
}

impl Error {
    /// An error with `code` and `message`.
    pub fn new(code: c_int, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }

    /// [`OMM_BRIDGE_ERR_INVALID_ARGUMENT`].
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(OMM_BRIDGE_ERR_INVALID_ARGUMENT, message)
    }

    /// [`OMM_BRIDGE_ERR_CONFIG`].
    pub fn config(message: impl Into<String>) -> Self {
        Self::new(OMM_BRIDGE_ERR_CONFIG, message)
    }
}

impl From<omm_plant::bridge::BridgeError> for Error {
    fn from(e: omm_plant::bridge::BridgeError) -> Self {
        use omm_plant::bridge::BridgeError as B;
        let code = match &e {
            B::Config(_) => OMM_BRIDGE_ERR_CONFIG,
            B::Ipc(_) => OMM_BRIDGE_ERR_IPC,
            B::PlantRunning(_) => OMM_BRIDGE_ERR_ROBOT_TAKEN,
        };
        Self::new(code, e.to_string())
    }
}

impl From<omm_shared::ipc::IpcError> for Error {
    fn from(e: omm_shared::ipc::IpcError) -> Self {
        Self::new(OMM_BRIDGE_ERR_IPC, e.to_string())
    }
}

thread_local! {
    /// The last error, NUL-terminated; empty = none. A `Vec` so that a
    /// successful call clears it without allocating (`clear` keeps the
    /// capacity).
    static LAST_ERROR: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
}

/// Stores `message` as this thread's last error (not real-time safe: it
/// allocates; only failing calls set it).
pub fn set_last_error(message: &str) {
    let _ = LAST_ERROR.try_with(|e| {
        let mut v = e.borrow_mut();
        v.clear();
        v.extend(message.bytes().map(|b| if b == 0 { b' ' } else { b }));
        v.push(0);
    });
}

/// Clears this thread's last error (a call succeeded). Real-time safe: no
/// allocation, no lock.
pub fn clear_last_error() {
    let _ = LAST_ERROR.try_with(|e| {
        if let Ok(mut v) = e.try_borrow_mut() {
            v.clear();
        }
    });
}

/// Runs `f` behind the FFI boundary: a returned [`Error`] becomes its code
/// (and the thread's last error), a panic becomes
/// [`OMM_BRIDGE_ERR_PANIC`]; success returns `f`'s code.
pub fn guard(f: impl FnOnce() -> Result<c_int, Error>) -> c_int {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(code)) => {
            clear_last_error();
            code
        }
        Ok(Err(e)) => {
            set_last_error(&e.message);
            e.code
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!(
                "internal error (panic caught at the C boundary): {what}"
            ));
            OMM_BRIDGE_ERR_PANIC
        }
    }
}

/// A C string argument as UTF-8; the error names `field`.
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string alive during the call.
pub unsafe fn c_str<'a>(p: *const c_char, field: &str) -> Result<Option<&'a str>, Error> {
    if p.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller's contract.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str()
        .map(Some)
        .map_err(|_| Error::config(format!("{field}: not valid UTF-8")))
}

/// The message of the last failing call on the calling thread; "" when
/// none or when a later call on this thread succeeded. The pointer stays
/// valid until the next call on this thread; copy it to keep it.
#[no_mangle]
pub extern "C" fn omm_bridge_last_error() -> *const c_char {
    LAST_ERROR
        .try_with(|e| {
            let v = e.borrow();
            if v.is_empty() {
                c"".as_ptr()
            } else {
                v.as_ptr().cast::<c_char>()
            }
        })
        .unwrap_or(c"".as_ptr())
}

/// The API version this library implements (`OMM_BRIDGE_API_VERSION`).
#[no_mangle]
pub extern "C" fn omm_bridge_api_version() -> u32 {
    OMM_BRIDGE_API_VERSION
}

/// A static, NUL-terminated name of a status code (`"OMM_BRIDGE_OK"`, …;
/// `"unknown"` for others).
#[no_mangle]
pub extern "C" fn omm_bridge_status_name(code: c_int) -> *const c_char {
    let s: &'static CStr = match code {
        OMM_BRIDGE_OK => c"OMM_BRIDGE_OK",
        OMM_BRIDGE_TIMEOUT => c"OMM_BRIDGE_TIMEOUT",
        OMM_BRIDGE_ERR_INVALID_ARGUMENT => c"OMM_BRIDGE_ERR_INVALID_ARGUMENT",
        OMM_BRIDGE_ERR_CONFIG => c"OMM_BRIDGE_ERR_CONFIG",
        OMM_BRIDGE_ERR_ROBOT_TAKEN => c"OMM_BRIDGE_ERR_ROBOT_TAKEN",
        OMM_BRIDGE_ERR_IPC => c"OMM_BRIDGE_ERR_IPC",
        OMM_BRIDGE_ERR_IO => c"OMM_BRIDGE_ERR_IO",
        OMM_BRIDGE_ERR_PANIC => c"OMM_BRIDGE_ERR_PANIC",
        _ => c"unknown",
    };
    s.as_ptr()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guard_turns_errors_and_panics_into_codes_and_messages() {
        assert_eq!(guard(|| Ok(OMM_BRIDGE_TIMEOUT)), OMM_BRIDGE_TIMEOUT);
        let code = guard(|| Err(Error::config("period_ns = 5 must be in 10000..=100000000")));
        assert_eq!(code, OMM_BRIDGE_ERR_CONFIG);
        // SAFETY: the pointer is valid until the next failing call.
        let msg = unsafe { CStr::from_ptr(omm_bridge_last_error()) };
        assert_eq!(
            msg.to_str().unwrap(),
            "period_ns = 5 must be in 10000..=100000000"
        );
        let code = guard(|| panic!("boom"));
        assert_eq!(code, OMM_BRIDGE_ERR_PANIC);
        // SAFETY: as above.
        let msg = unsafe { CStr::from_ptr(omm_bridge_last_error()) };
        assert!(msg.to_str().unwrap().contains("boom"), "{msg:?}");
    }

    #[test]
    fn every_code_has_a_name() {
        for code in [
            OMM_BRIDGE_OK,
            OMM_BRIDGE_TIMEOUT,
            OMM_BRIDGE_ERR_INVALID_ARGUMENT,
            OMM_BRIDGE_ERR_CONFIG,
            OMM_BRIDGE_ERR_ROBOT_TAKEN,
            OMM_BRIDGE_ERR_IPC,
            OMM_BRIDGE_ERR_IO,
            OMM_BRIDGE_ERR_PANIC,
        ] {
            // SAFETY: static strings.
            let n = unsafe { CStr::from_ptr(omm_bridge_status_name(code)) };
            assert!(n.to_str().unwrap().starts_with("OMM_BRIDGE_"), "{code}");
        }
    }
}
