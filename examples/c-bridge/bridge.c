/*
 * bridge.c: skeleton of an omm hardware bridge in C (ABI v1 over the
 * iceoryx2 0.9.3 C binding). Read examples/c-bridge/README.md first: the C
 * binding is not on any package registry for 0.9.3 and has to be built from
 * the iceoryx2 v0.9.3 source; CI does NOT build or run this file against
 * iceoryx2 (it only compile-checks the omm parts with -DOMM_BRIDGE_NO_IOX2).
 *
 * What it does (the semantics of plant/src/bridge.rs and docs/abi.md, docs/timing.md, docs/safety.md):
 *   - publishes omm::PlantState.v1 on omm/<robot>/state and notifies the
 *     event service of the same name after every send;
 *   - takes the newest omm::Command.v1 from omm/<robot>/command (QoS as
 *     shared/src/ipc.rs: history 1, buffer 1, safe overflow, 8 subscribers,
 *     16 nodes, max_publishers = 1 on the command service);
 *   - no command, Hold (or unknown mode), now > valid_until_ns (realtime) or
 *     a non-finite value => safe state (wheel rates 0, torque 0), status
 *     bit 0; the device's e-stop / fault bits also force the safe state;
 *   - seq from 1, stamp_ns = CLOCK_MONOTONIC at publish, applied_command_seq;
 *   - realtime: clock_nanosleep(TIMER_ABSTIME) at 1 kHz, missed periods are
 *     skipped and counted; lockstep: publish k, ppoll() the command
 *     listener's file descriptor for the answer to k;
 *   - round trip (state publish -> first command for it), p50..max at exit;
 *   - SIGINT/SIGTERM: safe state to the device, ports dropped, exit 0.
 *
 * THE DEVICE SEAM is the block "DEVICE" below: device_open, read_sensors,
 * write_actuators, device_advance, device_status_bits, device_close. As
 * shipped it is a small loopback model (ideal wheel servos, wheel odometry
 * through J0+, arm joints as inertia + damping) so the bridge runs end to
 * end; replace the bodies with your driver calls.
 *
 * Build (after building libiceoryx2_ffi_c, see README.md):
 *   cc -std=c11 -O2 -Wall -Wextra -I shared/include -I $IOX2/include \
 *      examples/c-bridge/bridge.c $IOX2/lib/libiceoryx2_ffi_c.a \
 *      -lpthread -ldl -lm -o omm-c-bridge
 * Run:  ./omm-c-bridge [--robot NAME] [--mode realtime|lockstep] [--duration S]
 *       (OMM_IOX_PREFIX selects iceoryx2's file prefix, as for the Rust side)
 */
#define _GNU_SOURCE
#include "omm_abi.h"

#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* ======================================================================== */
/* Time and signals                                                          */
/* ======================================================================== */

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static void sleep_until(uint64_t abs_ns) {
    struct timespec ts = {.tv_sec = (time_t)(abs_ns / 1000000000u),
                          .tv_nsec = (long)(abs_ns % 1000000000u)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
        /* a signal: re-sleep to the same absolute deadline */
    }
}

static volatile sig_atomic_t g_stop = 0;
static void on_signal(int sig) {
    (void)sig;
    g_stop = 1;
}

/* ======================================================================== */
/* DEVICE: where the motor drivers go                                        */
/* ======================================================================== */
/*
 * The runtime calls, per period: write_actuators (already judged: a missing,
 * stale, Hold or non-finite command arrives as zeros), device_advance
 * (simulation only; hardware does nothing), read_sensors; then it publishes.
 * All of them run in the 1 kHz loop: no allocation, no blocking, no printf.
 */

/* Loopback stand-in state (delete with the stand-in). */
static struct {
    double q[6], qd[6], zeta[6], zeta_dot[6], u[6], tau[3];
    uint64_t time_ns;
} dev;

static const double WHEEL_R = 0.1, WHEEL_D = 0.05, WHEEL_BIG_D = 0.2; /* TABLE I */
static const double ARM_J[3] = {1.422, 0.5851, 0.0367};                /* kg m^2 */
static const double ARM_B[3] = {0.5, 0.3, 0.2};                        /* N m s/rad */

/* J0(beta, eta), eq. (2), as omm_shared::kinematics::wheel_jacobian. */
static void wheel_jacobian(double theta_b, const double eta[3], double j[6][3]) {
    static const double alpha[3] = {0.0, -2.0943951023931953, 2.0943951023931953};
    for (int i = 0; i < 3; i++) {
        double beta = eta[i] + alpha[i] + theta_b;
        double sb = sin(beta), cb = cos(beta), se = sin(eta[i]), ce = cos(eta[i]);
        j[2 * i][0] = -cb / WHEEL_R;
        j[2 * i][1] = -sb / WHEEL_R;
        j[2 * i][2] = -WHEEL_BIG_D / WHEEL_R * se;
        j[2 * i + 1][0] = sb / WHEEL_D;
        j[2 * i + 1][1] = -cb / WHEEL_D;
        j[2 * i + 1][2] = -WHEEL_BIG_D / WHEEL_D * ce - 1.0;
    }
}

static double det3(double m[3][3]) {
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
           m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

/* Odometry: least-squares platform rates J0+ zeta_dot (eqs. 3-4). */
static bool platform_rates(double j[6][3], const double zd[6], double v[3]) {
    double a[3][3] = {{0}}, b[3] = {0};
    for (int k = 0; k < 6; k++)
        for (int r = 0; r < 3; r++) {
            b[r] += j[k][r] * zd[k];
            for (int c = 0; c < 3; c++) a[r][c] += j[k][r] * j[k][c];
        }
    double d = det3(a);
    if (!isfinite(d) || fabs(d) < 1e-12) return false;
    for (int c = 0; c < 3; c++) { /* Cramer's rule */
        double m[3][3];
        memcpy(m, a, sizeof m);
        for (int r = 0; r < 3; r++) m[r][c] = b[r];
        v[c] = det3(m) / d;
    }
    return true;
}

/* REAL DRIVER: open the bus (EtherCAT master, SocketCAN, vendor SDK), home or
 * read absolute encoders, enable wheel drives in velocity mode and arm
 * drives in torque mode with zero set-points. Slow work belongs here. */
static int device_open(void) {
    static const double q0[6] = {2.0, 2.0, 0.5, 1.0, 1.0, 1.0}; /* paper q(0) */
    memset(&dev, 0, sizeof dev);
    memcpy(dev.q, q0, sizeof q0);
    return 0;
}

/* REAL DRIVER: copy set-points into the output PDOs / CAN frames. */
static void write_actuators(const double wheel_rate[6], const double arm_torque[3]) {
    memcpy(dev.u, wheel_rate, sizeof dev.u);
    memcpy(dev.tau, arm_torque, sizeof dev.tau);
}

/* Simulation only (the loopback stand-in); hardware: leave empty. */
static void device_advance(double dt) {
    for (int i = 0; i < 6; i++) { /* ideal wheel servos */
        dev.zeta[i] += 0.5 * (dev.zeta_dot[i] + dev.u[i]) * dt;
        dev.zeta_dot[i] = dev.u[i];
    }
    double j[6][3], v[3];
    const double eta[3] = {dev.zeta[1], dev.zeta[3], dev.zeta[5]};
    wheel_jacobian(dev.q[2], eta, j);
    if (platform_rates(j, dev.zeta_dot, v))
        for (int i = 0; i < 3; i++) {
            dev.q[i] += 0.5 * (dev.qd[i] + v[i]) * dt;
            dev.qd[i] = v[i];
        }
    for (int i = 0; i < 3; i++) { /* J w' + b w = tau, semi-implicit Euler */
        dev.qd[3 + i] += dt * (dev.tau[i] - ARM_B[i] * dev.qd[3 + i]) / ARM_J[i];
        dev.q[3 + i] += dt * dev.qd[3 + i];
    }
    dev.time_ns += (uint64_t)llround(dt * 1e9);
}

/* REAL DRIVER: encoders -> wheel, wheel_rate (rad, rad/s), arm joints -> q[3..5],
 * qd[3..5]; platform pose q[0..2] from odometry (platform_rates) or a
 * localisation system; sim_time_ns = drive clock. Leave seq, stamp_ns,
 * applied_command_seq and status to the runtime. */
static void read_sensors(omm_PlantState *out) {
    out->sim_time_ns = dev.time_ns;
    memcpy(out->q, dev.q, sizeof out->q);
    memcpy(out->qd, dev.qd, sizeof out->qd);
    memcpy(out->wheel, dev.zeta, sizeof out->wheel);
    memcpy(out->wheel_rate, dev.zeta_dot, sizeof out->wheel_rate);
}

/* REAL DRIVER: OMM_STATUS_ESTOP / OMM_STATUS_ACTUATOR_FAULT from the drives'
 * status words. The loopback stand-in is a simulation: OMM_STATUS_SIMULATED. */
static uint32_t device_status_bits(void) { return OMM_STATUS_SIMULATED; }

/* REAL DRIVER: quick-stop / disable the drives, close the bus. */
static void device_close(void) {}

/* ======================================================================== */
/* IPC: iceoryx2 0.9.3 C binding (names verified against its iceoryx2.h)     */
/* ======================================================================== */

static int ipc_open(const char *robot);
static int ipc_send_state(const omm_PlantState *s);
static bool ipc_newest_command(omm_Command *out);
static void ipc_wait_command(uint64_t timeout_ns);
static void ipc_close(void);

#ifndef OMM_BRIDGE_NO_IOX2
#include "iox2/iceoryx2.h"

static struct {
    iox2_config_h cfg;
    iox2_node_h node;
    iox2_service_name_h state_name, cmd_name;
    iox2_port_factory_pub_sub_h state_ps, cmd_ps;
    iox2_port_factory_event_h state_ev, cmd_ev;
    iox2_publisher_h pub;
    iox2_notifier_h notifier;
    iox2_subscriber_h sub;
    iox2_listener_h listener;
    int listener_fd;
} ipc;

/* The publish-subscribe service `name` and its event service of the same
 * name, with the omm QoS. 0 on success. */
static int open_channel(const char *name, const char *type_name, size_t size, size_t align,
                        size_t max_publishers, iox2_service_name_h *sn,
                        iox2_port_factory_pub_sub_h *ps, iox2_port_factory_event_h *ev) {
    if (iox2_service_name_new(NULL, name, strlen(name), sn) != IOX2_OK) {
        fprintf(stderr, "omm-c-bridge: invalid service name %s\n", name);
        return -1;
    }
    iox2_service_builder_pub_sub_h b = iox2_service_builder_pub_sub(
        iox2_node_service_builder(&ipc.node, NULL, iox2_cast_service_name_ptr(*sn)));
    iox2_service_builder_pub_sub_set_payload_type_details(&b, iox2_type_variant_e_FIXED_SIZE,
                                                          type_name, strlen(type_name), size,
                                                          align);
    iox2_service_builder_pub_sub_set_history_size(&b, OMM_QOS_HISTORY_SIZE);
    iox2_service_builder_pub_sub_set_subscriber_max_buffer_size(&b, OMM_QOS_SUBSCRIBER_BUFFER);
    iox2_service_builder_pub_sub_set_enable_safe_overflow(&b, true);
    iox2_service_builder_pub_sub_set_max_subscribers(&b, OMM_QOS_MAX_SUBSCRIBERS);
    iox2_service_builder_pub_sub_set_max_publishers(&b, max_publishers);
    iox2_service_builder_pub_sub_set_max_nodes(&b, OMM_QOS_MAX_NODES);
    int rc = iox2_service_builder_pub_sub_open_or_create(b, NULL, ps);
    if (rc != IOX2_OK) {
        fprintf(stderr,
                "omm-c-bridge: %s: cannot open or create the publish-subscribe service "
                "(error %d); a peer with a different ABI, QoS or iceoryx2 version?\n",
                name, rc);
        return -1;
    }
    /* open_or_create accepts a service created with MORE publishers: check. */
    iox2_static_config_publish_subscribe_t sc;
    iox2_port_factory_pub_sub_static_config(ps, &sc);
    if (sc.max_publishers != max_publishers) {
        fprintf(stderr, "omm-c-bridge: %s was created with max_publishers = %zu, expected %zu\n",
                name, sc.max_publishers, max_publishers);
        return -1;
    }
    iox2_service_builder_event_h eb = iox2_service_builder_event(
        iox2_node_service_builder(&ipc.node, NULL, iox2_cast_service_name_ptr(*sn)));
    iox2_service_builder_event_set_max_nodes(&eb, OMM_QOS_MAX_NODES);
    iox2_service_builder_event_set_max_notifiers(&eb, max_publishers);
    iox2_service_builder_event_set_max_listeners(&eb, OMM_QOS_MAX_SUBSCRIBERS);
    if ((rc = iox2_service_builder_event_open_or_create(eb, NULL, ev)) != IOX2_OK) {
        fprintf(stderr, "omm-c-bridge: %s: cannot open or create the event service (%d)\n",
                name, rc);
        return -1;
    }
    return 0;
}

static int ipc_open(const char *robot) {
    char state_name[128], cmd_name[128], node_name[128];
    snprintf(state_name, sizeof state_name, OMM_STATE_SERVICE_FMT, robot);
    snprintf(cmd_name, sizeof cmd_name, OMM_COMMAND_SERVICE_FMT, robot);
    snprintf(node_name, sizeof node_name, "omm-c-bridge-%s", robot);

    iox2_set_log_level_from_env_or(iox2_log_level_e_ERROR);
    if (iox2_config_default(NULL, &ipc.cfg) != IOX2_OK) return -1; /* reads no file */
    const char *prefix = getenv("OMM_IOX_PREFIX");
    if (prefix && *prefix && iox2_config_global_set_prefix(&ipc.cfg, prefix) != IOX2_OK) {
        fprintf(stderr, "omm-c-bridge: OMM_IOX_PREFIX='%s' is not a valid prefix\n", prefix);
        return -1;
    }
    /* Clean the stale resources of a peer killed with kill -9. */
    iox2_cleanup_state_t cleanup;
    iox2_node_try_cleanup_dead_nodes(iox2_service_type_e_IPC, iox2_cast_config_ptr(ipc.cfg),
                                     &cleanup);

    iox2_node_name_h nn = NULL;
    if (iox2_node_name_new(NULL, node_name, strlen(node_name), &nn) != IOX2_OK) return -1;
    iox2_node_builder_h nb = iox2_node_builder_new(NULL);
    iox2_node_builder_set_name(&nb, iox2_cast_node_name_ptr(nn));
    iox2_node_builder_set_config(&nb, &ipc.cfg);
    /* Signals stay ours (SIGINT/SIGTERM set g_stop). */
    iox2_node_builder_set_signal_handling_mode(&nb, iox2_signal_handling_mode_e_DISABLED);
    int rc = iox2_node_builder_create(nb, NULL, iox2_service_type_e_IPC, &ipc.node);
    iox2_node_name_drop(nn);
    if (rc != IOX2_OK) {
        fprintf(stderr, "omm-c-bridge: cannot create the node (%d)\n", rc);
        return -1;
    }
    if (open_channel(state_name, OMM_PLANT_STATE_TYPE_NAME, sizeof(omm_PlantState),
                     OMM_ALIGNOF(omm_PlantState), OMM_QOS_MAX_PUBLISHERS, &ipc.state_name,
                     &ipc.state_ps, &ipc.state_ev) != 0 ||
        open_channel(cmd_name, OMM_COMMAND_TYPE_NAME, sizeof(omm_Command),
                     OMM_ALIGNOF(omm_Command), OMM_QOS_COMMAND_MAX_PUBLISHERS, &ipc.cmd_name,
                     &ipc.cmd_ps, &ipc.cmd_ev) != 0)
        return -1;
    /* One plant per robot, as omm-plant: another publisher on the state
     * service would interleave two robots' states (dead nodes were cleaned). */
    if (iox2_port_factory_pub_sub_dynamic_config_number_of_publishers(&ipc.state_ps) > 0) {
        fprintf(stderr, "omm-c-bridge: another plant or bridge owns robot %s (%s has a publisher)\n",
                robot, state_name);
        return -1;
    }
    if (iox2_port_factory_publisher_builder_create(
            iox2_port_factory_pub_sub_publisher_builder(&ipc.state_ps, NULL), NULL, &ipc.pub) !=
            IOX2_OK ||
        iox2_port_factory_notifier_builder_create(
            iox2_port_factory_event_notifier_builder(&ipc.state_ev, NULL), NULL,
            &ipc.notifier) != IOX2_OK ||
        iox2_port_factory_subscriber_builder_create(
            iox2_port_factory_pub_sub_subscriber_builder(&ipc.cmd_ps, NULL), NULL, &ipc.sub) !=
            IOX2_OK ||
        iox2_port_factory_listener_builder_create(
            iox2_port_factory_event_listener_builder(&ipc.cmd_ev, NULL), NULL,
            &ipc.listener) != IOX2_OK) {
        fprintf(stderr, "omm-c-bridge: cannot create the ports\n");
        return -1;
    }
    ipc.listener_fd =
        iox2_file_descriptor_native_handle(iox2_listener_get_file_descriptor(&ipc.listener));
    return 0;
}

static int ipc_send_state(const omm_PlantState *s) {
    if (iox2_publisher_send_copy(&ipc.pub, s, sizeof *s, NULL) != IOX2_OK) return -1;
    return iox2_notifier_notify(&ipc.notifier, NULL) == IOX2_OK ? 0 : -1;
}

/* Newest command since the last call (newest wins). */
static bool ipc_newest_command(omm_Command *out) {
    bool got = false;
    iox2_sample_h s = NULL;
    while (iox2_subscriber_receive(&ipc.sub, NULL, &s) == IOX2_OK && s != NULL) {
        const void *p = NULL;
        iox2_sample_payload(&s, &p, NULL);
        memcpy(out, p, sizeof *out);
        got = true;
        iox2_sample_drop(s);
        s = NULL;
    }
    return got;
}

/* Lockstep: ppoll the listener's descriptor (precise timeout; the listener's
 * own timed_wait is quantised to ~8 ms), then drain the events. */
static void ipc_wait_command(uint64_t timeout_ns) {
    struct pollfd pfd = {.fd = ipc.listener_fd, .events = POLLIN};
    struct timespec ts = {.tv_sec = (time_t)(timeout_ns / 1000000000u),
                          .tv_nsec = (long)(timeout_ns % 1000000000u)};
    if (ppoll(&pfd, 1, &ts, NULL) > 0) {
        struct iox2_event_id_t id;
        bool has = false;
        do {
            iox2_listener_try_wait_one(&ipc.listener, &id, &has);
        } while (has);
    }
}

static void ipc_close(void) {
    if (ipc.listener) iox2_listener_drop(ipc.listener);
    if (ipc.sub) iox2_subscriber_drop(ipc.sub);
    if (ipc.notifier) iox2_notifier_drop(ipc.notifier);
    if (ipc.pub) iox2_publisher_drop(ipc.pub);
    if (ipc.cmd_ev) iox2_port_factory_event_drop(ipc.cmd_ev);
    if (ipc.state_ev) iox2_port_factory_event_drop(ipc.state_ev);
    if (ipc.cmd_ps) iox2_port_factory_pub_sub_drop(ipc.cmd_ps);
    if (ipc.state_ps) iox2_port_factory_pub_sub_drop(ipc.state_ps);
    if (ipc.cmd_name) iox2_service_name_drop(ipc.cmd_name);
    if (ipc.state_name) iox2_service_name_drop(ipc.state_name);
    if (ipc.node) iox2_node_drop(ipc.node);
    if (ipc.cfg) iox2_config_drop(ipc.cfg);
}

#else /* OMM_BRIDGE_NO_IOX2: stubs, to compile-check the omm parts alone */
static int ipc_open(const char *robot) {
    (void)robot;
    fprintf(stderr, "omm-c-bridge: built with OMM_BRIDGE_NO_IOX2 (no IPC)\n");
    return -1;
}
static int ipc_send_state(const omm_PlantState *s) { return s ? 0 : -1; }
static bool ipc_newest_command(omm_Command *out) { return out == NULL; }
static void ipc_wait_command(uint64_t timeout_ns) { (void)timeout_ns; }
static void ipc_close(void) {}
#endif

/* ======================================================================== */
/* The runtime                                                               */
/* ======================================================================== */

enum verdict { V_APPLY, V_NONE, V_HOLD, V_STALE, V_NONFINITE };

/* docs/safety.md, as plant/src/bridge.rs::judge. */
static enum verdict judge(const omm_Command *c, uint64_t now, bool check_expiry) {
    if (!c) return V_NONE;
    if (c->mode != OMM_MODE_RUN) return V_HOLD;
    if (check_expiry && now > c->valid_until_ns) return V_STALE;
    for (int i = 0; i < 6; i++)
        if (!isfinite(c->wheel_rate[i])) return V_NONFINITE;
    for (int i = 0; i < 3; i++)
        if (!isfinite(c->arm_torque[i])) return V_NONFINITE;
    return V_APPLY;
}

#define RING 4096u
#define HIST_BUCKETS 100000u /* 1 us buckets up to 100 ms */

static struct {
    omm_PlantState state;
    omm_Command last_cmd;
    bool have_cmd;
    uint64_t first_stamp;
    uint64_t ring_seq[RING], ring_stamp[RING];
    bool ring_answered[RING];
    uint32_t hist[HIST_BUCKETS + 1];
    uint64_t hist_n, hist_max;
    uint64_t cycles, overruns, safe_cycles, stale, holds, commands, unmatched_run, send_errors;
} rt;

static void publish(uint64_t applied, bool safe) {
    read_sensors(&rt.state); /* ---- SENSORS ---- */
    rt.state.seq += 1;
    rt.state.applied_command_seq = applied;
    rt.state.status = device_status_bits() | (safe ? OMM_STATUS_SAFE_STATE : 0u);
    rt.state._pad = 0;
    rt.state.stamp_ns = now_ns();
    uint32_t i = (uint32_t)(rt.state.seq % RING);
    rt.ring_seq[i] = rt.state.seq;
    rt.ring_stamp[i] = rt.state.stamp_ns;
    rt.ring_answered[i] = false;
    if (!rt.first_stamp) rt.first_stamp = rt.state.stamp_ns;
    if (ipc_send_state(&rt.state) != 0) rt.send_errors++;
}

/* Books a command against the published states; false if it predates us. */
static bool link_command(const omm_Command *c, uint64_t now) {
    if (c->stamp_ns < rt.first_stamp) return false; /* a previous session's, via history */
    rt.commands++;
    uint64_t k = c->state_seq;
    if (k == 0 || k > rt.state.seq) {
        if (c->mode == OMM_MODE_RUN) rt.unmatched_run++;
        return true;
    }
    uint32_t i = (uint32_t)(k % RING);
    if (rt.ring_seq[i] == k && !rt.ring_answered[i]) {
        rt.ring_answered[i] = true;
        uint64_t d = now - rt.ring_stamp[i], b = d / 1000u;
        rt.hist[b < HIST_BUCKETS ? b : HIST_BUCKETS]++;
        rt.hist_n++;
        if (d > rt.hist_max) rt.hist_max = d;
    }
    return true;
}

static const double ZERO6[6] = {0}, ZERO3[3] = {0};

static void step(const omm_Command *c, enum verdict v, uint64_t period_ns) {
    bool fault = device_status_bits() & (OMM_STATUS_ESTOP | OMM_STATUS_ACTUATOR_FAULT);
    bool apply = v == V_APPLY && !fault;
    /* ---- ACTUATORS ---- */
    write_actuators(apply ? c->wheel_rate : ZERO6, apply ? c->arm_torque : ZERO3);
    device_advance((double)period_ns * 1e-9);
    if (!apply) rt.safe_cycles++;
    if (v == V_STALE) rt.stale++;
    if (v == V_HOLD) rt.holds++;
    publish(apply || (v == V_HOLD && !fault) ? c->seq : 0, !apply);
    rt.cycles++;
}

static uint64_t percentile(double p) {
    if (!rt.hist_n) return 0;
    uint64_t rank = (uint64_t)ceil(p / 100.0 * (double)rt.hist_n), seen = 0;
    if (rank < 1) rank = 1;
    for (uint32_t i = 0; i <= HIST_BUCKETS; i++) {
        seen += rt.hist[i];
        if (seen >= rank) {
            uint64_t edge = (uint64_t)(i + 1) * 1000u;
            return edge < rt.hist_max ? edge : rt.hist_max;
        }
    }
    return rt.hist_max;
}

int main(int argc, char **argv) {
    const char *robot = OMM_DEFAULT_ROBOT;
    bool lockstep = false;
    double duration_s = 0.0;
    const uint64_t period = 1000000u; /* 1 kHz */
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--robot")) robot = argv[i + 1];
        else if (!strcmp(argv[i], "--mode")) lockstep = !strcmp(argv[i + 1], "lockstep");
        else if (!strcmp(argv[i], "--duration")) duration_s = atof(argv[i + 1]);
        else {
            fprintf(stderr, "usage: %s [--robot NAME] [--mode realtime|lockstep] [--duration S]\n",
                    argv[0]);
            return 2;
        }
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    if (device_open() != 0) return 1;
    if (ipc_open(robot) != 0) {
        ipc_close();
        device_close();
        return 1;
    }
    /* Real-time set-up (mlockall, SCHED_FIFO, pinning) goes here: docs/deploy.md. */
    fprintf(stderr, "omm-c-bridge: robot '%s', %s mode\n", robot,
            lockstep ? "lockstep" : "realtime");

    publish(0, true); /* the initial state, seq 1 */
    uint64_t start = now_ns(), next = start + period;
    uint64_t end_ns = duration_s > 0 ? start + (uint64_t)(duration_s * 1e9) : UINT64_MAX;
    uint64_t end_sim = duration_s > 0 ? (uint64_t)(duration_s * 1e9) : UINT64_MAX;
    omm_Command c;
    while (!g_stop) {
        if (!lockstep) {
            sleep_until(next);
            uint64_t now = now_ns();
            if (now >= end_ns) break;
            if (now >= next + period) { /* skip missed periods, never burst */
                uint64_t missed = (now - next) / period;
                rt.overruns += missed;
                next += missed * period;
            }
            next += period;
            if (ipc_newest_command(&c) && link_command(&c, now)) {
                rt.last_cmd = c;
                rt.have_cmd = true;
            }
            const omm_Command *cur = rt.have_cmd ? &rt.last_cmd : NULL;
            step(cur, judge(cur, now, true), period);
        } else {
            if (rt.state.sim_time_ns >= end_sim) break;
            uint64_t k = rt.state.seq, asked = now_ns();
            bool answered = false;
            while (!g_stop && !answered) {
                if (ipc_newest_command(&c) && link_command(&c, now_ns()) && c.state_seq == k)
                    answered = true;
                else if (now_ns() - asked > 100000000u) { /* re-offer state k every 100 ms */
                    rt.state.stamp_ns = now_ns();
                    rt.ring_stamp[k % RING] = rt.state.stamp_ns;
                    if (ipc_send_state(&rt.state) != 0) rt.send_errors++;
                    asked = now_ns();
                } else
                    ipc_wait_command(20000000u);
            }
            if (answered) step(&c, judge(&c, 0, false), period);
        }
    }
    write_actuators(ZERO6, ZERO3); /* safe state on the way out */
    device_close();
    ipc_close();
    printf("omm-c-bridge: %llu cycles, %llu overruns, states 1..%llu, %llu commands "
           "(%llu unmatched Run), %llu safe-state cycles (hold %llu, stale %llu), "
           "%llu send errors\n",
           (unsigned long long)rt.cycles, (unsigned long long)rt.overruns,
           (unsigned long long)rt.state.seq, (unsigned long long)rt.commands,
           (unsigned long long)rt.unmatched_run, (unsigned long long)rt.safe_cycles,
           (unsigned long long)rt.holds, (unsigned long long)rt.stale,
           (unsigned long long)rt.send_errors);
    printf("round_trip [us] count %llu p50 %.1f p90 %.1f p99 %.1f p99.9 %.1f max %.1f\n",
           (unsigned long long)rt.hist_n, percentile(50) / 1e3, percentile(90) / 1e3,
           percentile(99) / 1e3, percentile(99.9) / 1e3, rt.hist_max / 1e3);
    return 0;
}
