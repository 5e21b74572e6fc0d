/*
 * omm_bridge.h: the C API of omm's bridge runtime (libomm_bridge.so / .a).
 * C11 and C++11 or later. See docs/c-api.md for the guide, the install
 * layout, pkg-config and CMake.
 *
 * A hardware bridge beside the motor drivers replaces omm-plant: it
 * publishes omm_PlantState on omm/<robot>/state and obeys omm_Command from
 * omm/<robot>/command (ABI v1, omm_abi.h). This library is the Rust bridge
 * runtime behind a C ABI, so a C or C++ bridge gets the runtime's timing,
 * safety rules, counters and round-trip histogram and writes only its read
 * and write routines. Two ways to use it:
 *
 *  - the runtime: fill an omm_bridge_config and an omm_bridge_backend of
 *    callbacks and call omm_bridge_run, which owns the loop;
 *  - the port: for bridges that own their cycle (an EtherCAT master's
 *    distributed clock): omm_bridge_port_open, then each cycle
 *    omm_bridge_port_publish and omm_bridge_port_wait_command, then
 *    omm_bridge_port_close.
 *
 * Errors: every function returns an OMM_BRIDGE_* status (or NULL for
 * omm_bridge_port_open) and leaves a message for omm_bridge_last_error().
 * No panic crosses this boundary (it becomes OMM_BRIDGE_ERR_PANIC).
 *
 * Real-time safety: the loop of omm_bridge_run, omm_bridge_port_publish,
 * omm_bridge_port_wait_command and omm_bridge_port_controller_present
 * allocate nothing, take no lock and log nothing in steady state. Everything
 * else is set-up or tear-down (not real-time safe).
 *
 * This header is kept by hand; tests/tests/c_api_header.rs compiles it as C
 * and as C++ and compares every struct size, field offset, constant and
 * function signature with the Rust library, so the two cannot drift.
 */
#pragma once

#include <stdint.h>

#include "omm_abi.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The version of this API that the header describes. */
#define OMM_BRIDGE_API_VERSION 1u

/* ------------------------------------------------------------------------ */
/* Status codes                                                              */
/* ------------------------------------------------------------------------ */

/** Success. */
#define OMM_BRIDGE_OK 0
/** omm_bridge_port_wait_command: the command did not arrive in time (not an
 *  error: the actuation is filled). */
#define OMM_BRIDGE_TIMEOUT 1
/** A NULL pointer, or a struct_size that does not match the library. */
#define OMM_BRIDGE_ERR_INVALID_ARGUMENT (-1)
/** A configuration field out of range (the message names it and the range). */
#define OMM_BRIDGE_ERR_CONFIG (-2)
/** Another plant or bridge already serves this robot. */
#define OMM_BRIDGE_ERR_ROBOT_TAKEN (-4)
/** iceoryx2 set-up or a send failed. */
#define OMM_BRIDGE_ERR_IPC (-5)
/** Writing the outputs (summary, histogram) failed. */
#define OMM_BRIDGE_ERR_IO (-6)
/** A panic inside the library was caught at the boundary (a bug). */
#define OMM_BRIDGE_ERR_PANIC (-7)

/* ------------------------------------------------------------------------ */
/* Modes and verdicts                                                        */
/* ------------------------------------------------------------------------ */

/** Free-run at the period on absolute deadlines; the newest command stays
 *  in force until its valid_until_ns. */
#define OMM_BRIDGE_MODE_REALTIME 0u
/** Each period: publish state k, wait for its command until the deadline
 *  inside the period, apply it in that period. */
#define OMM_BRIDGE_MODE_PACED 1u
/** Publish state k, wait for the command for k, step (tests, batch runs;
 *  faster than real time). */
#define OMM_BRIDGE_MODE_LOCKSTEP 2u

/** The command was applied. */
#define OMM_BRIDGE_VERDICT_APPLY 0u
/** No command yet: safe state. */
#define OMM_BRIDGE_VERDICT_NO_COMMAND 1u
/** Hold (or an unknown mode): safe state. */
#define OMM_BRIDGE_VERDICT_HOLD 2u
/** Past valid_until_ns: safe state. */
#define OMM_BRIDGE_VERDICT_STALE 3u
/** A non-finite value: safe state. */
#define OMM_BRIDGE_VERDICT_NON_FINITE 4u

/* ------------------------------------------------------------------------ */
/* Structs                                                                   */
/* ------------------------------------------------------------------------ */

/**
 * Run-time parameters. Fill with omm_bridge_config_init (the defaults and
 * struct_size), then change what differs.
 */
typedef struct omm_bridge_config {
    /** sizeof(omm_bridge_config), set by omm_bridge_config_init. */
    uint32_t struct_size;
    /** OMM_BRIDGE_MODE_* (default REALTIME). */
    uint32_t mode;
    /** Robot name in omm/<robot>/..., 1..=64 of [A-Za-z0-9_-]; NULL (default) = "robot0". */
    const char *robot;
    /** Period [ns] (default 1000000); 100000..=100000000. */
    uint64_t period_ns;
    /** Paced: the latest instant after the start of a period at which the
     *  command for that period's state is still applied [ns]; 0 (default) =
     *  the runtime's default (500000); 1000..period_ns. */
    uint64_t deadline_ns;
    /** Run length [ns]: wall time (realtime, paced), simulated time
     *  (lockstep); 0 (default) = until stopped. */
    uint64_t duration_ns;
    /** Lockstep: wall-clock wait for each state's command [ns] (default
     *  1000000000); >= 1000. Without an answer the step gets the safe state. */
    uint64_t lockstep_timeout_ns;
    /** SCHED_FIFO priority of the calling thread 1..=99, 0 (default) =
     *  SCHED_OTHER. Best effort: a refusal is a warning on stderr. */
    int32_t priority;
    /** CPU to pin the calling thread to; -1 (default) = no pinning. */
    int32_t cpu;
    /** 1 (default): mlockall the process before the loop; 0: no. */
    uint32_t lock_memory;
    /** 1 (default): SIGINT/SIGTERM stop the run; 0: leave the signals alone. */
    uint32_t handle_signals;
    /** NULL (default): no files. Else, under DIR/plant/: record.ring (the
     *  flight recorder's ring, written while running; the runtime API
     *  only), record.mcap (the flight record, appended while running; the
     *  runtime API only), and at the end summary.json, round_trip.hgrm and
     *  sense_to_actuate.hgrm. */
    const char *out_dir;
} omm_bridge_config;

/**
 * The actuation for the coming period, already judged by the runtime: no
 * command, a Hold, a stale (past valid_until_ns) or non-finite command
 * arrive as all zeros (the safe state: wheel rates 0, arm torque 0).
 */
typedef struct omm_bridge_actuation {
    /** Wheel-rate command [rad/s], order phi1, eta1, phi2, eta2, phi3, eta3. */
    double wheel_rate[6];
    /** Arm torque [N m], joints 1..3. */
    double arm_torque[3];
} omm_bridge_actuation;

/**
 * The device: callbacks the runtime calls from the thread that called
 * omm_bridge_run, every period in this order: write (the actuation),
 * advance (one period), read (the new state); then it publishes. Before the
 * first period it calls read once; at the end write with zeros. All of them
 * run inside the loop: no allocation, no lock, no blocking longer than a
 * fraction of the period.
 */
typedef struct omm_bridge_backend {
    /** Passed unchanged to every callback. */
    void *user;
    /** Required. Fill sim_time_ns (the device clock), q, qd, wheel,
     *  wheel_rate. seq, stamp_ns, applied_command_seq and status are the
     *  runtime's. */
    void (*read)(void *user, omm_PlantState *out);
    /** Required. Send the set-points to the drives. */
    void (*write)(void *user, const omm_bridge_actuation *act);
    /** Optional (NULL for hardware: time passes by itself). Simulators step. */
    void (*advance)(void *user, uint64_t period_ns);
    /** Optional (NULL = 0). OMM_STATUS_ESTOP | OMM_STATUS_ACTUATOR_FAULT |
     *  OMM_STATUS_SIMULATED from the drives. */
    uint32_t (*status_bits)(void *user);
} omm_bridge_backend;

/** Round-trip percentiles [ns]: state published -> its first command received. */
typedef struct omm_bridge_latency {
    uint64_t p50;
    uint64_t p90;
    uint64_t p99;
    uint64_t p999;
    uint64_t p9999;
    uint64_t max;
    /** Number of values. */
    uint64_t count;
    uint64_t mean;
} omm_bridge_latency;

/** The counters of a run (the keys of plant/summary.json). */
typedef struct omm_bridge_stats {
    /** Periods executed. */
    uint64_t cycles;
    /** Missed periods, skipped (never caught up). */
    uint64_t overruns;
    /** Paced (runtime and port): periods whose answer missed the deadline
     *  while a controller was connected. */
    uint64_t late_answers;
    /** Paced: periods without an answer because no controller was connected. */
    uint64_t unanswered_periods;
    /** Periods in the safe state (any reason). */
    uint64_t safe_state_cycles;
    /** Periods in which the command in force was past valid_until_ns. */
    uint64_t stale_commands;
    /** Periods in the safe state because of a Hold (or unknown mode). */
    uint64_t hold_commands;
    /** Periods in the safe state because of a non-finite value. */
    uint64_t non_finite_commands;
    /** Commands taken from the command service. */
    uint64_t commands_received;
    /** Published states that got a command. */
    uint64_t states_answered;
    /** Commands for a state never published, ahead of the last one (must
     *  stay 0; a controller's start-up Holds, state_seq 0, are not counted). */
    uint64_t unmatched_commands;
    /** Commands for older states, discarded while waiting. */
    uint64_t discarded_commands;
    /** States whose command did not arrive within the wait (lockstep timeout,
     *  port wait timeout). */
    uint64_t lockstep_timeouts;
    /** Lockstep: pauses because no controller was connected. */
    uint64_t peer_waits;
    /** States published. */
    uint64_t states_published;
    /** Failed sends (counted, never fatal). */
    uint64_t send_errors;
} omm_bridge_stats;

/** What a run (or a port so far) reports. Set struct_size to
 *  sizeof(omm_bridge_report) before passing it. */
typedef struct omm_bridge_report {
    /** sizeof(omm_bridge_report), set by the caller. */
    uint32_t struct_size;
    /** OMM_BRIDGE_MODE_* of the run. */
    uint32_t mode;
    omm_bridge_stats stats;
    omm_bridge_latency round_trip;
    /** Sense to actuate [ns]: stamp_ns of the state a command answers -> that
     *  command first handed to the device (write, or the port's act). */
    omm_bridge_latency sense_to_actuate;
    /** Device time at the end [s] (sim_time_ns of the last state). */
    double sim_time_s;
    /** Wall time [s]. */
    double wall_s;
} omm_bridge_report;

/** An open port (opaque): omm_bridge_port_open / omm_bridge_port_close. */
typedef struct omm_bridge_port omm_bridge_port;

/* ------------------------------------------------------------------------ */
/* Common                                                                    */
/* ------------------------------------------------------------------------ */

/** The API version of the library (compare with OMM_BRIDGE_API_VERSION). */
uint32_t omm_bridge_api_version(void);

/** The message of the last failing call on the calling thread; "" when
 *  none, or when a later call on this thread succeeded (every call sets or
 *  clears it). Valid until the next call on this thread: copy it to keep it. */
const char *omm_bridge_last_error(void);

/** A static name of a status code ("OMM_BRIDGE_OK", ...; "unknown"). */
const char *omm_bridge_status_name(int code);

/** Fills *cfg with the defaults, including struct_size. */
int omm_bridge_config_init(omm_bridge_config *cfg);

/* ------------------------------------------------------------------------ */
/* The runtime                                                               */
/* ------------------------------------------------------------------------ */

/**
 * Runs the bridge on the calling thread: cleans dead nodes, opens the
 * robot's services (OMM_BRIDGE_ERR_ROBOT_TAKEN when another plant or bridge
 * serves it), applies priority / cpu / lock_memory, and drives the backend
 * until *stop_flag != 0 (stop_flag may be NULL; read atomically each
 * period, set it from any thread or a signal handler), SIGINT/SIGTERM (with
 * handle_signals), omm_bridge_request_stop() or the duration. At the end:
 * write(zeros), the outputs (with out_dir), *report (may be NULL).
 *
 * Safety semantics, as omm-plant: no command, Hold, a non-finite value or
 * (realtime, paced) now > valid_until_ns => the safe state and status bit 0.
 *
 * Paced: each period publish state k at the period's start, wait for its
 * command until deadline_ns into the period, apply it in that period (late:
 * the last command while valid, else the safe state; counted in
 * late_answers, or unanswered_periods while no controller is connected).
 *
 * Returns OMM_BRIDGE_OK or an OMM_BRIDGE_ERR_* code.
 */
int omm_bridge_run(const omm_bridge_config *cfg, const omm_bridge_backend *backend,
                   const int *stop_flag, omm_bridge_report *report);

/** Sets the process-wide stop flag (as SIGINT/SIGTERM do); async-signal-safe.
 *  It stays set: later runs in this process return at once. */
void omm_bridge_request_stop(void);

/* ------------------------------------------------------------------------ */
/* The port                                                                  */
/* ------------------------------------------------------------------------ */

/**
 * Opens the robot's services as its plant (cleans dead nodes first; refused
 * when another plant or bridge serves the robot). Uses cfg->robot, mode
 * (LOCKSTEP does not check valid_until_ns), period_ns (for the summary) and
 * out_dir (written at close); validates and ignores the rest. Returns NULL
 * on failure; *code (may be NULL) receives the status.
 */
omm_bridge_port *omm_bridge_port_open(const omm_bridge_config *cfg, int *code);

/**
 * Publishes *state: the caller fills sim_time_ns, q, qd, wheel, wheel_rate
 * and its device bits in status; the port writes seq (+1, from 1),
 * stamp_ns, applied_command_seq and the safe bit (of the last actuation it
 * handed out) back into *state. OMM_BRIDGE_OK or OMM_BRIDGE_ERR_IPC (a
 * failed send, counted). Real-time safe.
 */
int omm_bridge_port_publish(omm_bridge_port *port, omm_PlantState *state);

/**
 * Waits up to timeout_ns (0 = just look) for the command answering state
 * state_seq; writes the actuation to apply into *act. OMM_BRIDGE_OK: it
 * arrived (judged: Hold, non-finite or - except lockstep - stale => zeros).
 * OMM_BRIDGE_TIMEOUT: it did not; the newest command stays in force while
 * valid, else zeros (lockstep: zeros). *verdict (may be NULL): an
 * OMM_BRIDGE_VERDICT_*. *cmd (may be NULL): the answering command when it
 * arrived. Real-time safe.
 */
int omm_bridge_port_wait_command(omm_bridge_port *port, uint64_t state_seq, uint64_t timeout_ns,
                                 omm_bridge_actuation *act, uint32_t *verdict, omm_Command *cmd);

/** 1 when a controller is connected (publishes commands, listens to the
 *  state), else 0. Real-time safe. */
int omm_bridge_port_controller_present(const omm_bridge_port *port);

/** Fills *report (struct_size set) with the counters so far. */
int omm_bridge_port_report(const omm_bridge_port *port, omm_bridge_report *report);

/** Fills *report (may be NULL), writes the outputs (with out_dir) and frees
 *  the port, also when it returns an error. NULL port: no-op. */
int omm_bridge_port_close(omm_bridge_port *port, omm_bridge_report *report);

#ifdef __cplusplus
} /* extern "C" */
#endif
