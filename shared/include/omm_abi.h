/*
 * omm_abi.h: ABI v1 of omm, the fixed-layout samples exchanged over iceoryx2
 * (docs/abi.md). C11 and C++11 or later.
 *
 * This header mirrors shared/src/abi.rs field for field: same order, same
 * types, same explicit padding. tests/tests/abi_bindings.rs compiles it as C
 * and as C++ and compares every size, alignment, field offset, field type,
 * constant and string with the Rust definitions, so the two cannot drift.
 * Edit both together; changing a layout means a new type name (".v2").
 *
 * Every field is little-endian (the native byte order of the supported
 * targets), SI units and angles in rad. Times are CLOCK_MONOTONIC
 * nanoseconds unless the name starts with `sim_`.
 *
 * With iceoryx2's C or C++ binding, use the OMM_*_TYPE_NAME strings as the
 * payload type name (C++: a `static constexpr const char* IOX2_TYPE_NAME`
 * member of a wrapper, C: iox2_service_builder_pub_sub_set_payload_type_details
 * with the name, sizeof and alignof below) so the services match the Rust
 * processes.
 */
#pragma once

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define OMM_STATIC_ASSERT(cond, msg) static_assert(cond, msg)
#define OMM_ALIGNOF(type) alignof(type)
#else
#define OMM_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)
#define OMM_ALIGNOF(type) _Alignof(type)
#endif

#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__) && \
    __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "omm ABI v1 is defined for little-endian targets only"
#endif

/* ------------------------------------------------------------------------ */
/* PlantState                                                                */
/* ------------------------------------------------------------------------ */

/** `PlantState.status` bit 0: safe state engaged (no command, or a stale / invalid one). */
#define OMM_STATUS_SAFE_STATE (UINT32_C(1) << 0)
/** `PlantState.status` bit 1: emergency stop engaged. */
#define OMM_STATUS_ESTOP (UINT32_C(1) << 1)
/** `PlantState.status` bit 2: actuator fault. */
#define OMM_STATUS_ACTUATOR_FAULT (UINT32_C(1) << 2)
/** `PlantState.status` bit 3: the state comes from a simulator, not hardware. */
#define OMM_STATUS_SIMULATED (UINT32_C(1) << 3)

/** The ABI type name of `omm_PlantState`, identical in every language binding. */
#define OMM_PLANT_STATE_TYPE_NAME "omm::PlantState.v1"

/**
 * State of the robot as published by the plant or a hardware bridge
 * (type name `omm::PlantState.v1`, 232 bytes).
 *
 * | offset | field | type |
 * |---|---|---|
 * | 0 | seq | u64 |
 * | 8 | sim_time_ns | u64 |
 * | 16 | stamp_ns | u64 |
 * | 24 | applied_command_seq | u64 |
 * | 32 | q | [f64; 6] |
 * | 80 | qd | [f64; 6] |
 * | 128 | wheel | [f64; 6] |
 * | 176 | wheel_rate | [f64; 6] |
 * | 224 | status | u32 |
 * | 228 | _pad | u32 |
 */
typedef struct omm_PlantState {
    /** +1 per published sample, starts at 1. */
    uint64_t seq;
    /** Plant time [ns] (simulated or hardware clock); the controller evaluates
     *  the desired trajectory at this time. */
    uint64_t sim_time_ns;
    /** `CLOCK_MONOTONIC` [ns] when published. */
    uint64_t stamp_ns;
    /** Seq of the command applied during the step that produced this state, 0 if none. */
    uint64_t applied_command_seq;
    /** `q = [x, y, θb, θ1, θ2, θ3]` [m, m, rad, rad, rad, rad]. */
    double q[6];
    /** `q̇` [m/s, rad/s]. */
    double qd[6];
    /** `ζ = [φ1, η1, φ2, η2, φ3, η3]` [rad] (rolling, steering of each castor). */
    double wheel[6];
    /** `ζ̇` [rad/s]. */
    double wheel_rate[6];
    /** Bit 0 safe state, bit 1 e-stop, bit 2 actuator fault, bit 3 simulated. */
    uint32_t status;
    /** Explicit padding, always 0. */
    uint32_t _pad;
} omm_PlantState;

OMM_STATIC_ASSERT(sizeof(omm_PlantState) == 232, "omm_PlantState must be 232 bytes");
OMM_STATIC_ASSERT(OMM_ALIGNOF(omm_PlantState) == 8, "omm_PlantState must be 8-byte aligned");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, seq) == 0, "omm_PlantState.seq");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, sim_time_ns) == 8, "omm_PlantState.sim_time_ns");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, stamp_ns) == 16, "omm_PlantState.stamp_ns");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, applied_command_seq) == 24,
                  "omm_PlantState.applied_command_seq");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, q) == 32, "omm_PlantState.q");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, qd) == 80, "omm_PlantState.qd");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, wheel) == 128, "omm_PlantState.wheel");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, wheel_rate) == 176, "omm_PlantState.wheel_rate");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, status) == 224, "omm_PlantState.status");
OMM_STATIC_ASSERT(offsetof(omm_PlantState, _pad) == 228, "omm_PlantState._pad");

/* ------------------------------------------------------------------------ */
/* Command                                                                   */
/* ------------------------------------------------------------------------ */

/** `Command.mode`: track (apply `wheel_rate` and `arm_torque`). */
#define OMM_MODE_RUN UINT32_C(0)
/** `Command.mode`: hold (wheels to zero rate, arm torque zero). */
#define OMM_MODE_HOLD UINT32_C(1)

/** The ABI type name of `omm_Command`, identical in every language binding. */
#define OMM_COMMAND_TYPE_NAME "omm::Command.v1"

/**
 * Command from the controller (type name `omm::Command.v1`, 112 bytes).
 *
 * | offset | field | type |
 * |---|---|---|
 * | 0 | seq | u64 |
 * | 8 | state_seq | u64 |
 * | 16 | stamp_ns | u64 |
 * | 24 | valid_until_ns | u64 |
 * | 32 | wheel_rate | [f64; 6] |
 * | 80 | arm_torque | [f64; 3] |
 * | 104 | mode | u32 |
 * | 108 | _pad | u32 |
 */
typedef struct omm_Command {
    /** +1 per command, starts at 1. */
    uint64_t seq;
    /** `PlantState.seq` this command was computed from. */
    uint64_t state_seq;
    /** `CLOCK_MONOTONIC` [ns] when published. */
    uint64_t stamp_ns;
    /** After this `CLOCK_MONOTONIC` instant [ns] the receiver must treat the command as stale. */
    uint64_t valid_until_ns;
    /** `ζ̇` command, eq. (10) `u1` [rad/s], order `φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3`. */
    double wheel_rate[6];
    /** `τ2`, eq. (16) `u2` [N·m]. */
    double arm_torque[3];
    /** `OMM_MODE_RUN` or `OMM_MODE_HOLD`. */
    uint32_t mode;
    /** Explicit padding, always 0. */
    uint32_t _pad;
} omm_Command;

OMM_STATIC_ASSERT(sizeof(omm_Command) == 112, "omm_Command must be 112 bytes");
OMM_STATIC_ASSERT(OMM_ALIGNOF(omm_Command) == 8, "omm_Command must be 8-byte aligned");
OMM_STATIC_ASSERT(offsetof(omm_Command, seq) == 0, "omm_Command.seq");
OMM_STATIC_ASSERT(offsetof(omm_Command, state_seq) == 8, "omm_Command.state_seq");
OMM_STATIC_ASSERT(offsetof(omm_Command, stamp_ns) == 16, "omm_Command.stamp_ns");
OMM_STATIC_ASSERT(offsetof(omm_Command, valid_until_ns) == 24, "omm_Command.valid_until_ns");
OMM_STATIC_ASSERT(offsetof(omm_Command, wheel_rate) == 32, "omm_Command.wheel_rate");
OMM_STATIC_ASSERT(offsetof(omm_Command, arm_torque) == 80, "omm_Command.arm_torque");
OMM_STATIC_ASSERT(offsetof(omm_Command, mode) == 104, "omm_Command.mode");
OMM_STATIC_ASSERT(offsetof(omm_Command, _pad) == 108, "omm_Command._pad");

/* ------------------------------------------------------------------------ */
/* ControllerStatus                                                          */
/* ------------------------------------------------------------------------ */

/** `ControllerStatus.hold_reason` bit: no state received yet. */
#define OMM_HOLD_NO_STATE (UINT32_C(1) << 0)
/** `ControllerStatus.hold_reason` bit: state older than `state_timeout`. */
#define OMM_HOLD_STALE (UINT32_C(1) << 1)
/** `ControllerStatus.hold_reason` bit: state seq did not advance within `state_timeout`. */
#define OMM_HOLD_SEQ_STUCK (UINT32_C(1) << 2)
/** `ControllerStatus.hold_reason` bit: non-finite value in the state. */
#define OMM_HOLD_NON_FINITE (UINT32_C(1) << 3)
/** `ControllerStatus.hold_reason` bit: a value outside its configured range. */
#define OMM_HOLD_OUT_OF_RANGE (UINT32_C(1) << 4)
/** `ControllerStatus.hold_reason` bit: re-arming, waiting for N consecutive good states. */
#define OMM_HOLD_REARMING (UINT32_C(1) << 5)
/** `ControllerStatus.hold_reason` bit: the plant reports e-stop or actuator fault. */
#define OMM_HOLD_PLANT_FAULT (UINT32_C(1) << 6)
/** `ControllerStatus.hold_reason` bit: shutting down (final Hold). */
#define OMM_HOLD_SHUTDOWN (UINT32_C(1) << 7)
/** `ControllerStatus.hold_reason` bit: samples from a publisher other than the armed one kept arriving on `omm/<robot>/state` for longer than `state_timeout`. */
#define OMM_HOLD_FOREIGN (UINT32_C(1) << 8)

/** `ControllerStatus.controller`: adaptive hybrid controller (CTC + RBFNN). */
#define OMM_CONTROLLER_AHC UINT32_C(0)
/** `ControllerStatus.controller`: computed-torque baseline. */
#define OMM_CONTROLLER_CTC UINT32_C(1)
/** `ControllerStatus.controller`: time-delay estimation baseline. */
#define OMM_CONTROLLER_TDE UINT32_C(2)
/** `ControllerStatus.controller`: TDE with an RBF network learning its error (AHC-TDE). */
#define OMM_CONTROLLER_AHC_TDE UINT32_C(3)

/** `ControllerStatus.reference`: the scenario's built-in trajectory. */
#define OMM_REFERENCE_SCENARIO UINT32_C(0)
/** `ControllerStatus.reference`: trajectories received on `omm/<robot>/trajectory`. */
#define OMM_REFERENCE_TRAJECTORY UINT32_C(1)
/** Number of refusal reasons (`ControllerStatus.traj_refused` length). */
#define OMM_TRAJ_REFUSAL_REASONS 9u

/** The ABI type name of `omm_ControllerStatus`, identical in every language binding. */
#define OMM_CONTROLLER_STATUS_TYPE_NAME "omm::ControllerStatus.v3"

/**
 * Low-rate status of the controller for monitors
 * (type name `omm::ControllerStatus.v3`, 336 bytes). Offsets 0..192 are those of
 * `ControllerStatus.v1`; v2 added the trajectory fields (192..320); v3 adds
 * `foreign_samples` and `seq_resets` (320..336).
 *
 * | offset | field | type | meaning |
 * |---|---|---|---|
 * | 0 | seq | u64 | +1 per status sample, starts at 1 |
 * | 8 | stamp_ns | u64 | `CLOCK_MONOTONIC` of the loop cycle that left the snapshot |
 * | 16 | state_seq | u64 | seq of the last state used |
 * | 24 | sim_time_ns | u64 | `sim_time_ns` of that state |
 * | 32 | cycles | u64 | loop cycles since start |
 * | 40 | overruns | u64 | missed periods (skipped, never caught up) |
 * | 48 | hold_cycles | u64 | cycles that published `Hold` |
 * | 56 | seq_gaps | u64 | states skipped because newest wins |
 * | 64 | faults | u64 | transitions from Run to Hold |
 * | 72 | error | [f64; 6] | `q_d − q` at the last Run cycle |
 * | 120 | rho_hat | [f64; 3] | RBFNN output `ρ̂ = Ŵφ` [rad/s²] (0 for CTC) |
 * | 144 | w_norm | f64 | Frobenius norm of `Ŵ` |
 * | 152 | compute_ns_last | u64 | compute time of the last cycle |
 * | 160 | compute_ns_max | u64 | largest compute time so far |
 * | 168 | wake_latency_ns_max | u64 | largest wake-up latency so far |
 * | 176 | mode | u32 | mode of the last command (0 Run, 1 Hold) |
 * | 180 | controller | u32 | 0 AHC, 1 CTC, 2 TDE |
 * | 184 | hold_reason | u32 | `HOLD_*` bits of the last cycle, 0 in Run |
 * | 188 | _pad | u32 | 0 |
 * | 192 | traj_active_seq | u64 | seq of the trajectory message in force, 0 = none |
 * | 200 | traj_time_left_ns | u64 | trajectory time until its last point |
 * | 208 | traj_accepted | u64 | trajectory messages accepted |
 * | 216 | traj_last_accepted_seq | u64 | seq of the last accepted message, 0 = none |
 * | 224 | traj_last_refused_seq | u64 | seq of the last refused message, 0 = none |
 * | 232 | traj_refused | [u64; 9] | refused messages by reason (index `OMM_TRAJ_REFUSED_*` − 1) |
 * | 304 | traj_last_refusal | u32 | `OMM_TRAJ_REFUSED_*` of the last refusal, 0 = none |
 * | 308 | reference | u32 | `OMM_REFERENCE_SCENARIO` or `OMM_REFERENCE_TRAJECTORY` |
 * | 312 | traj_pending | u32 | accepted messages waiting for their start |
 * | 316 | _pad2 | u32 | 0 |
 * | 320 | foreign_samples | u64 | `state` samples from a publisher other than the armed one, dropped unused |
 * | 328 | seq_resets | u64 | times the state's seq went down or a new plant publisher was armed |
 */
typedef struct omm_ControllerStatus {
    /** +1 per status sample, starts at 1. */
    uint64_t seq;
    /** `CLOCK_MONOTONIC` [ns] of the loop cycle that left the snapshot. */
    uint64_t stamp_ns;
    /** Seq of the last state used. */
    uint64_t state_seq;
    /** `sim_time_ns` of that state. */
    uint64_t sim_time_ns;
    /** Loop cycles since start. */
    uint64_t cycles;
    /** Missed periods. */
    uint64_t overruns;
    /** Cycles that published `Hold`. */
    uint64_t hold_cycles;
    /** States skipped because newest wins. */
    uint64_t seq_gaps;
    /** Transitions from Run to Hold. */
    uint64_t faults;
    /** `q_d − q` at the last Run cycle. */
    double error[6];
    /** RBFNN output `ρ̂` (0 for CTC). */
    double rho_hat[3];
    /** Frobenius norm of `Ŵ`. */
    double w_norm;
    /** Compute time of the last cycle [ns]. */
    uint64_t compute_ns_last;
    /** Largest compute time so far [ns]. */
    uint64_t compute_ns_max;
    /** Largest wake-up latency so far [ns]. */
    uint64_t wake_latency_ns_max;
    /** Mode of the last command. */
    uint32_t mode;
    /** `OMM_CONTROLLER_AHC`, `OMM_CONTROLLER_CTC`, `OMM_CONTROLLER_TDE` or `OMM_CONTROLLER_AHC_TDE`. */
    uint32_t controller;
    /** `OMM_HOLD_*` bits of the last cycle, 0 in Run. */
    uint32_t hold_reason;
    /** Explicit padding, always 0. */
    uint32_t _pad;
    /** Seq of the trajectory message in force, 0 = none. */
    uint64_t traj_active_seq;
    /** Trajectory time left until the last point of the message in force [ns]. */
    uint64_t traj_time_left_ns;
    /** Trajectory messages accepted. */
    uint64_t traj_accepted;
    /** Seq of the last accepted trajectory message, 0 = none. */
    uint64_t traj_last_accepted_seq;
    /** Seq of the last refused trajectory message, 0 = none. */
    uint64_t traj_last_refused_seq;
    /** Refused trajectory messages by reason (index `OMM_TRAJ_REFUSED_*` − 1). */
    uint64_t traj_refused[OMM_TRAJ_REFUSAL_REASONS];
    /** `OMM_TRAJ_REFUSED_*` code of the last refusal, 0 = none. */
    uint32_t traj_last_refusal;
    /** `OMM_REFERENCE_SCENARIO` or `OMM_REFERENCE_TRAJECTORY`. */
    uint32_t reference;
    /** Accepted messages waiting for their start time. */
    uint32_t traj_pending;
    /** Explicit padding, always 0. */
    uint32_t _pad2;
    /** `state` samples from a publisher other than the armed one (dropped, never used). */
    uint64_t foreign_samples;
    /** Times the state's seq went down, or a new plant publisher was armed (restarts). */
    uint64_t seq_resets;
} omm_ControllerStatus;

OMM_STATIC_ASSERT(sizeof(omm_ControllerStatus) == 336, "omm_ControllerStatus must be 336 bytes");
OMM_STATIC_ASSERT(OMM_ALIGNOF(omm_ControllerStatus) == 8,
                  "omm_ControllerStatus must be 8-byte aligned");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, seq) == 0, "omm_ControllerStatus.seq");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, stamp_ns) == 8, "omm_ControllerStatus.stamp_ns");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, state_seq) == 16,
                  "omm_ControllerStatus.state_seq");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, sim_time_ns) == 24,
                  "omm_ControllerStatus.sim_time_ns");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, cycles) == 32, "omm_ControllerStatus.cycles");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, overruns) == 40, "omm_ControllerStatus.overruns");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, hold_cycles) == 48,
                  "omm_ControllerStatus.hold_cycles");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, seq_gaps) == 56, "omm_ControllerStatus.seq_gaps");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, faults) == 64, "omm_ControllerStatus.faults");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, error) == 72, "omm_ControllerStatus.error");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, rho_hat) == 120, "omm_ControllerStatus.rho_hat");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, w_norm) == 144, "omm_ControllerStatus.w_norm");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, compute_ns_last) == 152,
                  "omm_ControllerStatus.compute_ns_last");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, compute_ns_max) == 160,
                  "omm_ControllerStatus.compute_ns_max");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, wake_latency_ns_max) == 168,
                  "omm_ControllerStatus.wake_latency_ns_max");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, mode) == 176, "omm_ControllerStatus.mode");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, controller) == 180,
                  "omm_ControllerStatus.controller");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, hold_reason) == 184,
                  "omm_ControllerStatus.hold_reason");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, _pad) == 188, "omm_ControllerStatus._pad");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_active_seq) == 192,
                  "omm_ControllerStatus.traj_active_seq");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_time_left_ns) == 200,
                  "omm_ControllerStatus.traj_time_left_ns");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_accepted) == 208,
                  "omm_ControllerStatus.traj_accepted");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_last_accepted_seq) == 216,
                  "omm_ControllerStatus.traj_last_accepted_seq");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_last_refused_seq) == 224,
                  "omm_ControllerStatus.traj_last_refused_seq");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_refused) == 232,
                  "omm_ControllerStatus.traj_refused");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_last_refusal) == 304,
                  "omm_ControllerStatus.traj_last_refusal");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, reference) == 308,
                  "omm_ControllerStatus.reference");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, traj_pending) == 312,
                  "omm_ControllerStatus.traj_pending");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, _pad2) == 316,
                  "omm_ControllerStatus._pad2");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, foreign_samples) == 320,
                  "omm_ControllerStatus.foreign_samples");
OMM_STATIC_ASSERT(offsetof(omm_ControllerStatus, seq_resets) == 328,
                  "omm_ControllerStatus.seq_resets");

/* ------------------------------------------------------------------------ */
/* Trajectory                                                                */
/* ------------------------------------------------------------------------ */

/** Points in one `Trajectory` message. */
#define OMM_TRAJ_MAX_POINTS 64u
/** `Trajectory.flags` bit 0: `qd` given (else the controller derives the rates). */
#define OMM_TRAJ_FLAG_QD (UINT32_C(1) << 0)
/** `Trajectory.flags` bit 1: `qdd` given (else the controller derives the accelerations). */
#define OMM_TRAJ_FLAG_QDD (UINT32_C(1) << 1)
/** Refusal reason: `n_points` outside 1..=64, or unknown `flags` bits. */
#define OMM_TRAJ_REFUSED_N_POINTS UINT32_C(1)
/** Refusal reason: a non-finite value among the points in use. */
#define OMM_TRAJ_REFUSED_NON_FINITE UINT32_C(2)
/** Refusal reason: `time_from_start_ns` not strictly increasing. */
#define OMM_TRAJ_REFUSED_TIMES UINT32_C(3)
/** Refusal reason: a position outside the configured envelope. */
#define OMM_TRAJ_REFUSED_ENVELOPE UINT32_C(4)
/** Refusal reason: an implied or given rate above the configured limit. */
#define OMM_TRAJ_REFUSED_RATE UINT32_C(5)
/** Refusal reason: every point lies in the past. */
#define OMM_TRAJ_REFUSED_PAST UINT32_C(6)
/** Refusal reason: a first point at `time_from_start = 0` farther than `max_jump` from the desired state. */
#define OMM_TRAJ_REFUSED_JUMP UINT32_C(7)
/** Refusal reason: 16 accepted messages already wait for their start. */
#define OMM_TRAJ_REFUSED_QUEUE_FULL UINT32_C(8)
/** Refusal reason: the controller follows its scenario (`reference = "scenario"`). */
#define OMM_TRAJ_REFUSED_NOT_FOLLOWING UINT32_C(9)

/** The ABI type name of `omm_Trajectory`, identical in every language binding. */
#define OMM_TRAJECTORY_TYPE_NAME "omm::Trajectory.v1"

/**
 * The desired motion, joint-trajectory-controller style
 * (type name `omm::Trajectory.v1`, 9 760 bytes).
 *
 * | offset | field | type |
 * |---|---|---|
 * | 0 | seq | u64 |
 * | 8 | stamp_ns | u64 |
 * | 16 | start_time_ns | u64 |
 * | 24 | n_points | u32 |
 * | 28 | flags | u32 |
 * | 32 | time_from_start_ns | [u64; 64] |
 * | 544 | q | [[f64; 6]; 64] |
 * | 3616 | qd | [[f64; 6]; 64] |
 * | 6688 | qdd | [[f64; 6]; 64] |
 */
typedef struct omm_Trajectory {
    /** +1 per message, starts at 1. */
    uint64_t seq;
    /** `CLOCK_MONOTONIC` [ns] when published. */
    uint64_t stamp_ns;
    /** Trajectory time [ns] (the `PlantState.sim_time_ns` base) of `time_from_start = 0`;
     *  0 = the `sim_time_ns` of the first state the controller handles after receipt. */
    uint64_t start_time_ns;
    /** Points in use, 1..=64. */
    uint32_t n_points;
    /** `OMM_TRAJ_FLAG_QD`, `OMM_TRAJ_FLAG_QDD`. */
    uint32_t flags;
    /** Time of each point after `start_time_ns` [ns], strictly increasing. */
    uint64_t time_from_start_ns[OMM_TRAJ_MAX_POINTS];
    /** Waypoints x, y [m], θb, θ1, θ2, θ3 [rad]. */
    double q[OMM_TRAJ_MAX_POINTS][6];
    /** Their rates (if `OMM_TRAJ_FLAG_QD`). */
    double qd[OMM_TRAJ_MAX_POINTS][6];
    /** Their accelerations (if `OMM_TRAJ_FLAG_QDD`). */
    double qdd[OMM_TRAJ_MAX_POINTS][6];
} omm_Trajectory;

OMM_STATIC_ASSERT(sizeof(omm_Trajectory) == 9760, "omm_Trajectory must be 9760 bytes");
OMM_STATIC_ASSERT(OMM_ALIGNOF(omm_Trajectory) == 8, "omm_Trajectory must be 8-byte aligned");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, seq) == 0, "omm_Trajectory.seq");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, stamp_ns) == 8, "omm_Trajectory.stamp_ns");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, start_time_ns) == 16, "omm_Trajectory.start_time_ns");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, n_points) == 24, "omm_Trajectory.n_points");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, flags) == 28, "omm_Trajectory.flags");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, time_from_start_ns) == 32,
                  "omm_Trajectory.time_from_start_ns");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, q) == 544, "omm_Trajectory.q");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, qd) == 3616, "omm_Trajectory.qd");
OMM_STATIC_ASSERT(offsetof(omm_Trajectory, qdd) == 6688, "omm_Trajectory.qdd");

/* ------------------------------------------------------------------------ */
/* Service names                                                             */
/* ------------------------------------------------------------------------ */

/** Default robot name in the service names. */
#define OMM_DEFAULT_ROBOT "robot0"

/** Longest accepted robot name (service names must stay short and portable):
 *  1..=64 characters of `[A-Za-z0-9_-]`. */
#define OMM_MAX_ROBOT_NAME_LEN 64u

/** `omm/<robot>/state`: `PlantState` publish-subscribe and its event service.
 *  printf format with the robot name as the only `%s`. */
#define OMM_STATE_SERVICE_FMT "omm/%s/state"
/** `omm/<robot>/command`: `Command` publish-subscribe (max_publishers = 1) and its event service.
 *  printf format with the robot name as the only `%s`. */
#define OMM_COMMAND_SERVICE_FMT "omm/%s/command"
/** `omm/<robot>/status`: `ControllerStatus` publish-subscribe and its event service.
 *  printf format with the robot name as the only `%s`. */
#define OMM_STATUS_SERVICE_FMT "omm/%s/status"

/** `omm/<robot>/trajectory`: `Trajectory` publish-subscribe (max_publishers = 1, history 0,
 *  subscriber buffer 16) and its event service.
 *  printf format with the robot name as the only `%s`. */
#define OMM_TRAJECTORY_SERVICE_FMT "omm/%s/trajectory"

/** `omm/<robot>/state` for a robot name given as a string literal,
 *  e.g. `OMM_STATE_SERVICE(OMM_DEFAULT_ROBOT)` is `"omm/robot0/state"`. */
#define OMM_STATE_SERVICE(robot_literal) "omm/" robot_literal "/state"
/** `omm/<robot>/command` for a robot name given as a string literal. */
#define OMM_COMMAND_SERVICE(robot_literal) "omm/" robot_literal "/command"
/** `omm/<robot>/status` for a robot name given as a string literal. */
#define OMM_STATUS_SERVICE(robot_literal) "omm/" robot_literal "/status"
/** `omm/<robot>/trajectory` for a robot name given as a string literal. */
#define OMM_TRAJECTORY_SERVICE(robot_literal) "omm/" robot_literal "/trajectory"

/* ------------------------------------------------------------------------ */
/* QoS shared by all omm services (docs/abi.md)                             */
/* ------------------------------------------------------------------------ */

/** History size of every publisher. */
#define OMM_QOS_HISTORY_SIZE 1u
/** Buffer size of every subscriber (newest wins through safe overflow). */
#define OMM_QOS_SUBSCRIBER_BUFFER 1u
/** Maximum subscribers per service (monitors and tools may attach). */
#define OMM_QOS_MAX_SUBSCRIBERS 8u
/** Maximum nodes per service. */
#define OMM_QOS_MAX_NODES 16u
/** Maximum publishers on the command service: one controller per robot. */
#define OMM_QOS_COMMAND_MAX_PUBLISHERS 1u
/** Maximum publishers on the state and status services. */
#define OMM_QOS_MAX_PUBLISHERS 2u
/** Maximum publishers on the trajectory service: one sender at a time. */
#define OMM_QOS_TRAJECTORY_MAX_PUBLISHERS 1u
/** History of the trajectory service: 0, so a restarted controller never replays an old
 *  trajectory. */
#define OMM_QOS_TRAJECTORY_HISTORY_SIZE 0u
/** Subscriber buffer of the trajectory service: a burst of 16 messages is seen whole. */
#define OMM_QOS_TRAJECTORY_SUBSCRIBER_BUFFER 16u
