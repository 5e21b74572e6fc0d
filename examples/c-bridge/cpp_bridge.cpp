// cpp_bridge.cpp: an omm bridge in C++17 that owns its cycle, on the port
// API of libomm_bridge through the RAII wrapper omm_bridge.hpp. This is the
// shape of a bridge whose period comes from the bus (an EtherCAT master's
// distributed clock, a CAN SYNC): each cycle it reads the device, publishes
// state k, waits for the command answering k and applies what the port
// hands back (already judged: a missing, Hold, stale or non-finite command
// arrives as zeros). The device is the stand-in model of model.h.
//
//   omm-cpp-bridge --robot R --mode lockstep|paced|realtime [--duration S]
//                  [--out DIR] [--deadline-us U]
//
//  * lockstep: publish k, wait (up to 1 s) for its command, step; the
//    duration is device time;
//  * paced: every 1 ms publish k, wait for its command until the deadline
//    (default 500 us), apply it in the same period; late: the newest command
//    while valid, else zeros;
//  * realtime: every 1 ms publish and apply the newest valid command.
//
// Exit status: 0 done, 2 bad arguments, 3 another plant or bridge serves the
// robot, 1 any other failure.
#include "model.h"
#include "omm_bridge.hpp"

#include <time.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace {

std::atomic<int> g_stop{0};

extern "C" void on_signal(int) { g_stop.store(1); }

uint64_t now_ns() {
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return uint64_t(ts.tv_sec) * 1000000000u + uint64_t(ts.tv_nsec);
}

void sleep_until(uint64_t t) {
    timespec ts{};
    ts.tv_sec = time_t(t / 1000000000u);
    ts.tv_nsec = long(t % 1000000000u);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR && !g_stop) {
    }
}

int usage(const std::string &msg) {
    std::fprintf(stderr,
                 "omm-cpp-bridge: %s\nusage: omm-cpp-bridge [--robot R] [--mode lockstep|paced|realtime]"
                 " [--duration S] [--out DIR] [--deadline-us U]\n",
                 msg.c_str());
    return 2;
}

} // namespace

int main(int argc, char **argv) {
    using omm::bridge::Mode;
    std::string robot = OMM_DEFAULT_ROBOT, mode = "lockstep", out;
    double duration_s = 0, deadline_us = 500;
    for (int i = 1; i < argc; i += 2) {
        std::string a = argv[i];
        if (i + 1 >= argc) return usage("missing value after " + a);
        std::string v = argv[i + 1];
        char *end = nullptr;
        if (a == "--robot") {
            robot = v;
        } else if (a == "--mode") {
            mode = v;
        } else if (a == "--out") {
            out = v;
        } else if (a == "--duration") {
            duration_s = std::strtod(v.c_str(), &end);
            if (*end || !(duration_s > 0 && duration_s <= 1e7))
                return usage("--duration must be in (0, 1e7] s: " + v);
        } else if (a == "--deadline-us") {
            deadline_us = std::strtod(v.c_str(), &end);
            if (*end || !(deadline_us >= 1 && deadline_us < 1000))
                return usage("--deadline-us must be in [1, 1000): " + v);
        } else {
            return usage("unknown argument " + a);
        }
    }
    Mode m;
    if (mode == "lockstep")
        m = Mode::Lockstep;
    else if (mode == "paced")
        m = Mode::Paced;
    else if (mode == "realtime")
        m = Mode::Realtime;
    else
        return usage("--mode must be one of lockstep, paced, realtime: " + mode);
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);

    const uint64_t period = 1000000, duration = uint64_t(duration_s * 1e9);
    omm::bridge::Config cfg;
    cfg.robot(robot).mode(m).period_ns(period);
    if (!out.empty()) cfg.out_dir(out);
    try {
        omm::bridge::Port port(cfg);
        omm_model model;
        model_init(&model);
        omm_PlantState st{};
        st.status = OMM_STATUS_SIMULATED;
        omm_bridge_actuation act{};
        std::fprintf(stderr, "omm-cpp-bridge: robot '%s', %s mode (port API)\n", robot.c_str(),
                     mode.c_str());
        if (m == Mode::Lockstep) {
            // Wait for a controller, then one step per answered state.
            while (!g_stop && !port.controller_present()) sleep_until(now_ns() + 1000000);
            model_read(&model, &st);
            uint64_t k = port.publish(st);
            while (!g_stop) {
                port.wait_command(k, 1000000000, act);
                if (duration && st.sim_time_ns >= duration) break;
                model_write(&model, act.wheel_rate, act.arm_torque);
                model_advance(&model, period);
                model_read(&model, &st);
                k = port.publish(st);
            }
        } else {
            const uint64_t wait = m == Mode::Paced ? uint64_t(deadline_us * 1e3) : 0;
            const uint64_t t0 = now_ns();
            uint64_t next = t0;
            while (!g_stop && !(duration && now_ns() - t0 >= duration)) {
                model_read(&model, &st);
                uint64_t k = port.publish(st);
                port.wait_command(k, wait, act); // realtime: the newest valid command
                model_write(&model, act.wheel_rate, act.arm_torque);
                model_advance(&model, period);
                next += period;
                uint64_t now = now_ns();
                if (now > next + period) next += (now - next) / period * period; // skip, never burst
                sleep_until(next);
            }
        }
        omm_bridge_report r = port.close();
        const omm_bridge_stats &s = r.stats;
        std::fprintf(stderr,
                     "omm-cpp-bridge: %llu states published, %llu answered, %llu safe-state cycles, "
                     "%llu unmatched; round_trip [us] p50 %.1f p99 %.1f max %.1f (n = %llu)\n",
                     (unsigned long long)s.states_published, (unsigned long long)s.states_answered,
                     (unsigned long long)s.safe_state_cycles, (unsigned long long)s.unmatched_commands,
                     r.round_trip.p50 * 1e-3, r.round_trip.p99 * 1e-3, r.round_trip.max * 1e-3,
                     (unsigned long long)r.round_trip.count);
    } catch (const omm::bridge::Error &e) {
        std::fprintf(stderr, "omm-cpp-bridge: %s\n", e.what());
        return e.code() == OMM_BRIDGE_ERR_ROBOT_TAKEN ? 3 : e.code() == OMM_BRIDGE_ERR_CONFIG ? 2 : 1;
    }
    return 0;
}
