/*
 * bridge.c: an omm hardware bridge in C on libomm_bridge (omm_bridge.h).
 *
 * The runtime owns the loop, the timing mode, the safety rules (no command,
 * Hold, non-finite or past valid_until_ns => the safe state, status bit 0),
 * one plant per robot, dead-node cleanup, the counters and the round-trip
 * histogram. This file supplies only the device: four callbacks over the
 * stand-in model of model.h. Replace their bodies with your drivers.
 *
 *   make -C examples/c-bridge        (after cargo build --release)
 *   examples/c-bridge/omm-c-bridge --robot R --mode lockstep|paced|realtime
 *       [--duration S] [--out DIR] [--priority P] [--cpu N] [--deadline-us U]
 *       [--lockstep-timeout S]
 *
 * Exit status: 0 done (SIGINT/SIGTERM or the duration), 2 bad arguments,
 * 3 another plant or bridge serves the robot, 1 any other failure.
 */
#include "model.h"
#include "omm_bridge.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- the device: called by the runtime, every period, in the loop -------- */

/* REAL DRIVER: copy the set-points into the output PDOs / CAN frames. */
static void dev_write(void *user, const omm_bridge_actuation *act) {
    model_write((omm_model *)user, act->wheel_rate, act->arm_torque);
}

/* Simulation only: hardware leaves advance NULL (time passes by itself). */
static void dev_advance(void *user, uint64_t period_ns) {
    model_advance((omm_model *)user, period_ns);
}

/* REAL DRIVER: encoders -> wheel, wheel_rate, arm q/qd; odometry or
 * localisation -> platform pose; sim_time_ns = the drives' clock. */
static void dev_read(void *user, omm_PlantState *out) { model_read((const omm_model *)user, out); }

/* REAL DRIVER: OMM_STATUS_ESTOP / OMM_STATUS_ACTUATOR_FAULT from the status
 * words. The stand-in is a simulation. */
static uint32_t dev_status_bits(void *user) {
    (void)user;
    return OMM_STATUS_SIMULATED;
}

/* ---- the process ---------------------------------------------------------- */

static int usage(const char *msg, const char *arg) {
    fprintf(stderr, "omm-c-bridge: %s%s%s\n", msg, arg ? ": " : "", arg ? arg : "");
    fprintf(stderr,
            "usage: omm-c-bridge [--robot R] [--mode lockstep|paced|realtime] [--duration S]\n"
            "                    [--out DIR] [--priority 0..99] [--cpu N] [--deadline-us U]\n"
            "                    [--lockstep-timeout S]\n");
    return 2;
}

/* A number in [lo, hi]; 0 on success. */
static int parse_num(const char *s, double lo, double hi, double *out) {
    char *end = NULL;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end != '\0' || !isfinite(v) || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

int main(int argc, char **argv) {
    omm_bridge_config cfg;
    omm_bridge_config_init(&cfg);
    const char *mode = "realtime";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        double x;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage("an omm bridge in C over libomm_bridge", NULL);
            return 0;
        }
        if (!v) return usage("missing value after", a);
        i++;
        if (strcmp(a, "--robot") == 0) {
            cfg.robot = v;
        } else if (strcmp(a, "--mode") == 0) {
            mode = v;
        } else if (strcmp(a, "--duration") == 0) {
            if (parse_num(v, 1e-3, 1e7, &x)) return usage("--duration must be in [0.001, 1e7] s", v);
            cfg.duration_ns = (uint64_t)llround(x * 1e9);
        } else if (strcmp(a, "--out") == 0) {
            cfg.out_dir = v;
        } else if (strcmp(a, "--priority") == 0) {
            if (parse_num(v, 0, 99, &x) || x != floor(x))
                return usage("--priority must be an integer in 0..=99 (0 = SCHED_OTHER)", v);
            cfg.priority = (int32_t)x;
        } else if (strcmp(a, "--cpu") == 0) {
            if (parse_num(v, 0, 4096, &x) || x != floor(x))
                return usage("--cpu must be a CPU number 0..=4096", v);
            cfg.cpu = (int32_t)x;
        } else if (strcmp(a, "--deadline-us") == 0) {
            if (parse_num(v, 1, 1e5, &x)) return usage("--deadline-us must be in [1, 100000) us, inside the period", v);
            cfg.deadline_ns = (uint64_t)llround(x * 1e3);
        } else if (strcmp(a, "--lockstep-timeout") == 0) {
            if (parse_num(v, 1e-6, 3600, &x)) return usage("--lockstep-timeout must be in [1e-6, 3600] s", v);
            cfg.lockstep_timeout_ns = (uint64_t)llround(x * 1e9);
        } else {
            return usage("unknown argument", a);
        }
    }
    if (strcmp(mode, "realtime") == 0)
        cfg.mode = OMM_BRIDGE_MODE_REALTIME;
    else if (strcmp(mode, "paced") == 0)
        cfg.mode = OMM_BRIDGE_MODE_PACED;
    else if (strcmp(mode, "lockstep") == 0)
        cfg.mode = OMM_BRIDGE_MODE_LOCKSTEP;
    else
        return usage("--mode must be one of lockstep, paced, realtime", mode);

    /* REAL DRIVER: open the bus, home or read absolute encoders, enable the
     * wheel drives in velocity mode and the arm drives in torque mode. */
    omm_model model;
    model_init(&model);
    omm_bridge_backend backend = {
        .user = &model,
        .read = dev_read,
        .write = dev_write,
        .advance = dev_advance,
        .status_bits = dev_status_bits,
    };
    omm_bridge_report rep;
    memset(&rep, 0, sizeof rep);
    rep.struct_size = sizeof rep;
    fprintf(stderr, "omm-c-bridge: robot '%s', %s mode\n", cfg.robot ? cfg.robot : OMM_DEFAULT_ROBOT,
            mode);
    int rc = omm_bridge_run(&cfg, &backend, NULL, &rep);
    /* REAL DRIVER: quick-stop / disable the drives, close the bus. */
    if (rc != OMM_BRIDGE_OK) {
        fprintf(stderr, "omm-c-bridge: %s: %s\n", omm_bridge_status_name(rc), omm_bridge_last_error());
        return rc == OMM_BRIDGE_ERR_ROBOT_TAKEN ? 3 : rc == OMM_BRIDGE_ERR_CONFIG ? 2 : 1;
    }
    const omm_bridge_stats *s = &rep.stats;
    fprintf(stderr,
            "omm-c-bridge: %llu cycles, %llu overruns, %llu late answers, %llu safe-state cycles (%llu stale, %llu hold), "
            "%llu commands (%llu unmatched), %llu of %llu states answered, %llu lockstep timeouts; "
            "%.3f s device time in %.3f s\n",
            (unsigned long long)s->cycles, (unsigned long long)s->overruns,
            (unsigned long long)s->late_answers,
            (unsigned long long)s->safe_state_cycles, (unsigned long long)s->stale_commands,
            (unsigned long long)s->hold_commands, (unsigned long long)s->commands_received,
            (unsigned long long)s->unmatched_commands, (unsigned long long)s->states_answered,
            (unsigned long long)s->states_published, (unsigned long long)s->lockstep_timeouts,
            rep.sim_time_s, rep.wall_s);
    const omm_bridge_latency *l = &rep.round_trip;
    fprintf(stderr,
            "omm-c-bridge: round_trip [us] p50 %.1f p90 %.1f p99 %.1f p99.9 %.1f max %.1f (n = %llu)\n",
            l->p50 * 1e-3, l->p90 * 1e-3, l->p99 * 1e-3, l->p999 * 1e-3, l->max * 1e-3,
            (unsigned long long)l->count);
    const omm_bridge_latency *a = &rep.sense_to_actuate;
    fprintf(stderr, "omm-c-bridge: sense_to_actuate [us] p50 %.1f p99 %.1f max %.1f (n = %llu)\n",
            a->p50 * 1e-3, a->p99 * 1e-3, a->max * 1e-3, (unsigned long long)a->count);
    return 0;
}
