//! The per-cycle calls of the C API allocate nothing: `omm_bridge_run`'s
//! loop (through C-ABI callbacks) and `omm_bridge_port_publish` +
//! `omm_bridge_port_wait_command`, each over 5000 cycles of real iceoryx2
//! IPC with a peer thread that answers every state like a controller.
//! The counting allocator ([`CountingAlloc`]) counts only the armed thread:
//! the bridge's loop thread, armed after a warm-up (the first sends after a
//! peer connects allocate, connection set-up).

use omm_bridge::port::{
    omm_bridge_port_close, omm_bridge_port_controller_present, omm_bridge_port_open,
    omm_bridge_port_publish, omm_bridge_port_wait_command,
};
use omm_bridge::runtime::{
    default_config, omm_bridge_run, BackendVtable, CActuation, Report, OMM_BRIDGE_MODE_LOCKSTEP,
};
use omm_bridge::{OMM_BRIDGE_OK, OMM_BRIDGE_TIMEOUT};
use omm_shared::abi::{Command, PlantState, MODE_RUN};
use omm_shared::alloc_count::{self, CountingAlloc};
use omm_shared::ipc;
use omm_tests::{Isolation, StandIn};
use std::ffi::{c_void, CString};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

const WARM_UP: u64 = 500;
const ARMED: u64 = 5000;

/// A controller stand-in ([`StandIn`]) on its own thread: answers every
/// state with a Run command for it, until `stop`; returns the last seq sent.
fn peer(robot: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut s = StandIn::new(&robot, &ipc::config().unwrap());
        let mut seq = 0;
        while !stop.load(Ordering::Relaxed) {
            s.state.wait(Duration::from_millis(5));
            if let Some(st) = s.state.newest() {
                seq = s.answer(&st, MODE_RUN);
            }
        }
        seq
    })
}

/// The device of the runtime test: counts periods, arms the counter after
/// the warm-up and disarms it `ARMED` periods later (all on the loop thread).
#[derive(Default)]
struct Dev {
    writes: u64,
    reads: u64,
    nonzero_writes: u64,
    t_ns: u64,
}

unsafe extern "C" fn dev_read(user: *mut c_void, out: *mut PlantState) {
    // SAFETY: `user` is the test's Dev, `out` a valid state (the runtime's contract).
    let (d, out) = unsafe { (&mut *(user as *mut Dev), &mut *out) };
    d.reads += 1;
    out.sim_time_ns = d.t_ns;
    out.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
}

unsafe extern "C" fn dev_write(user: *mut c_void, act: *const CActuation) {
    // SAFETY: as above.
    let (d, act) = unsafe { (&mut *(user as *mut Dev), &*act) };
    d.writes += 1;
    if act.arm_torque[0] != 0.0 {
        d.nonzero_writes += 1;
    }
    if d.writes == WARM_UP {
        alloc_count::arm();
    }
    if d.writes == WARM_UP + ARMED {
        alloc_count::disarm();
    }
}

unsafe extern "C" fn dev_advance(user: *mut c_void, period_ns: u64) {
    // SAFETY: as above.
    unsafe { (*(user as *mut Dev)).t_ns += period_ns };
}

unsafe extern "C" fn dev_status(_user: *mut c_void) -> u32 {
    omm_shared::abi::STATUS_SIMULATED
}

fn runtime_loop_allocates_nothing() {
    let iso = Isolation::new("naRun");
    let stop = Arc::new(AtomicBool::new(false));
    let p = peer(iso.robot.clone(), stop.clone());
    let robot = CString::new(iso.robot.clone()).unwrap();
    let mut cfg = default_config();
    cfg.robot = robot.as_ptr();
    cfg.mode = OMM_BRIDGE_MODE_LOCKSTEP;
    cfg.duration_ns = (WARM_UP + ARMED + 500) * 1_000_000;
    cfg.lock_memory = 0;
    cfg.handle_signals = 0;
    // With out_dir the loop also writes the flight record's ring.
    let out = omm_tests::temp_dir(&format!("na-run-{}", iso.robot));
    let out_c = CString::new(out.to_str().unwrap()).unwrap();
    cfg.out_dir = out_c.as_ptr();
    let mut dev = Dev::default();
    let vt = BackendVtable {
        user: &mut dev as *mut Dev as *mut c_void,
        read: Some(dev_read),
        write: Some(dev_write),
        advance: Some(dev_advance),
        status_bits: Some(dev_status),
    };
    let mut rep = Report {
        struct_size: size_of::<Report>() as u32,
        ..Report::default()
    };
    alloc_count::reset();
    // SAFETY: valid structs alive during the call.
    let rc = unsafe { omm_bridge_run(&cfg, &vt, std::ptr::null(), &mut rep) };
    alloc_count::disarm();
    let counted = alloc_count::stats();
    stop.store(true, Ordering::Relaxed);
    let answered = p.join().unwrap();
    assert_eq!(rc, OMM_BRIDGE_OK, "omm_bridge_run failed");
    assert!(
        dev.writes > WARM_UP + ARMED,
        "the run ended before the armed stretch: {} writes",
        dev.writes
    );
    assert!(
        answered > WARM_UP + ARMED,
        "the peer answered {answered} states"
    );
    assert_eq!(rep.stats.lockstep_timeouts, 0, "{rep:?}");
    assert_eq!(
        rep.stats.states_answered, rep.stats.states_published,
        "{rep:?}"
    );
    assert!(
        dev.nonzero_writes > ARMED,
        "the peer's commands were applied: {}",
        dev.nonzero_writes
    );
    assert_eq!(
        counted.count, 0,
        "omm_bridge_run's loop allocated {} times ({} bytes) in {ARMED} cycles",
        counted.count, counted.bytes
    );
    let rec = omm_plant::recorder::summarize(&out.join("plant").join("record.mcap")).unwrap();
    assert_eq!(rec.periods, rep.stats.states_published, "{rec:?} {rep:?}");
}

fn port_cycle_allocates_nothing() {
    let iso = Isolation::new("naPort");
    let stop = Arc::new(AtomicBool::new(false));
    let p = peer(iso.robot.clone(), stop.clone());
    let robot = CString::new(iso.robot.clone()).unwrap();
    let mut cfg = default_config();
    cfg.robot = robot.as_ptr();
    cfg.mode = OMM_BRIDGE_MODE_LOCKSTEP;
    let mut code = 0;
    // SAFETY: a valid config; `code` writable.
    let port = unsafe { omm_bridge_port_open(&cfg, &mut code) };
    assert!(!port.is_null(), "omm_bridge_port_open: {code}");
    // SAFETY: an open port.
    while unsafe { omm_bridge_port_controller_present(port) } == 0 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut st = PlantState::zeroed();
    let mut act = CActuation {
        wheel_rate: [0.0; 6],
        arm_torque: [0.0; 3],
    };
    let mut verdict = 0u32;
    let mut cmd = Command::zeroed();
    let mut answered = 0u64;
    alloc_count::reset();
    for i in 0..WARM_UP + ARMED {
        if i == WARM_UP {
            alloc_count::arm();
        }
        st.sim_time_ns = i * 1_000_000;
        // SAFETY: an open port and valid, writable structs.
        let rc = unsafe {
            omm_bridge_port_publish(port, &mut st);
            omm_bridge_port_wait_command(
                port,
                st.seq,
                1_000_000_000,
                &mut act,
                &mut verdict,
                &mut cmd,
            )
        };
        if rc == OMM_BRIDGE_OK
            && cmd.state_seq == st.seq
            && verdict == 0
            && act.arm_torque[0] == 0.5
        {
            answered += 1;
        } else {
            assert_eq!(rc, OMM_BRIDGE_TIMEOUT, "wait_command returned {rc}");
        }
    }
    alloc_count::disarm();
    let counted = alloc_count::stats();
    stop.store(true, Ordering::Relaxed);
    p.join().unwrap();
    // SAFETY: an open port, not used afterwards.
    unsafe { omm_bridge_port_close(port, std::ptr::null_mut()) };
    assert_eq!(
        answered,
        WARM_UP + ARMED,
        "every state answered by its command"
    );
    assert_eq!(
        counted.count, 0,
        "publish + wait_command allocated {} times ({} bytes) in {ARMED} cycles",
        counted.count, counted.bytes
    );
}

#[test]
fn per_cycle_calls_of_the_c_api_allocate_nothing() {
    assert!(
        alloc_count::counting_active(),
        "the counting allocator is not installed"
    );
    // One prefix for this process's nodes (the library reads OMM_IOX_PREFIX).
    let iso = Isolation::new("na");
    // Set before any other thread of this (single-test) binary starts.
    std::env::set_var(ipc::PREFIX_ENV, &iso.prefix);
    ipc::init_logging();
    runtime_loop_allocates_nothing();
    port_cycle_allocates_nothing();
}
