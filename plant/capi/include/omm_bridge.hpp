// omm_bridge.hpp: a C++17 header-only RAII wrapper of omm_bridge.h.
//
//  * omm::bridge::Error: the exception every failing call throws (code and
//    the library's message);
//  * omm::bridge::Config: omm_bridge_config with its defaults, owning its
//    strings;
//  * omm::bridge::run(config, device, stop): the runtime over any object
//    with read(omm_PlantState&) and write(const omm_bridge_actuation&), and
//    optionally advance(uint64_t) and status_bits() (detected at compile
//    time);
//  * omm::bridge::Port: the port API, closed by the destructor (move-only).
//
// The device's methods run in the loop: no allocation, no blocking. They
// are called through noexcept trampolines: an exception escaping them ends
// the process (std::terminate) instead of unwinding through the library.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "omm_bridge.h"

namespace omm {
namespace bridge {

/// A failing call: the OMM_BRIDGE_ERR_* code and the library's message.
class Error : public std::runtime_error {
  public:
    Error(int code, const std::string &what) : std::runtime_error(what), code_(code) {}
    int code() const noexcept { return code_; }

  private:
    int code_;
};

/// Throws Error for a negative status; returns the status otherwise.
inline int check(int rc, const char *what) {
    if (rc < 0)
        throw Error(rc, std::string(what) + ": " + omm_bridge_status_name(rc) + ": " +
                            omm_bridge_last_error());
    return rc;
}

enum class Mode : uint32_t {
    Realtime = OMM_BRIDGE_MODE_REALTIME,
    Paced = OMM_BRIDGE_MODE_PACED,
    Lockstep = OMM_BRIDGE_MODE_LOCKSTEP,
};

/// omm_bridge_config with the library's defaults; owns the strings it points to.
class Config {
  public:
    Config() { check(omm_bridge_config_init(&c_), "omm_bridge_config_init"); }
    Config(const Config &o) : c_(o.c_), robot_(o.robot_), out_dir_(o.out_dir_) { relink(); }
    Config &operator=(const Config &o) {
        c_ = o.c_;
        robot_ = o.robot_;
        out_dir_ = o.out_dir_;
        relink();
        return *this;
    }

    Config &robot(std::string r) {
        robot_ = std::move(r);
        relink();
        return *this;
    }
    Config &out_dir(std::string d) {
        out_dir_ = std::move(d);
        relink();
        return *this;
    }
    Config &mode(Mode m) {
        c_.mode = static_cast<uint32_t>(m);
        return *this;
    }
    Config &period_ns(uint64_t v) {
        c_.period_ns = v;
        return *this;
    }
    Config &deadline_ns(uint64_t v) {
        c_.deadline_ns = v;
        return *this;
    }
    Config &duration_ns(uint64_t v) {
        c_.duration_ns = v;
        return *this;
    }
    Config &lockstep_timeout_ns(uint64_t v) {
        c_.lockstep_timeout_ns = v;
        return *this;
    }
    Config &priority(int32_t p) {
        c_.priority = p;
        return *this;
    }
    Config &cpu(int32_t cpu) {
        c_.cpu = cpu;
        return *this;
    }
    Config &lock_memory(bool on) {
        c_.lock_memory = on ? 1u : 0u;
        return *this;
    }
    Config &handle_signals(bool on) {
        c_.handle_signals = on ? 1u : 0u;
        return *this;
    }

    const omm_bridge_config &get() const noexcept { return c_; }

  private:
    void relink() {
        c_.robot = robot_ ? robot_->c_str() : nullptr;
        c_.out_dir = out_dir_ ? out_dir_->c_str() : nullptr;
    }
    omm_bridge_config c_{};
    std::optional<std::string> robot_;
    std::optional<std::string> out_dir_;
};

/// An empty report with struct_size set.
inline omm_bridge_report empty_report() {
    omm_bridge_report r{};
    r.struct_size = sizeof r;
    return r;
}

namespace detail {
template <class D, class = void> struct has_advance : std::false_type {};
template <class D>
struct has_advance<D, std::void_t<decltype(std::declval<D &>().advance(uint64_t{}))>>
    : std::true_type {};
template <class D, class = void> struct has_status_bits : std::false_type {};
template <class D>
struct has_status_bits<D, std::void_t<decltype(std::declval<const D &>().status_bits())>>
    : std::true_type {};

template <class D> void read(void *u, omm_PlantState *out) noexcept { static_cast<D *>(u)->read(*out); }
template <class D> void write(void *u, const omm_bridge_actuation *a) noexcept {
    static_cast<D *>(u)->write(*a);
}
template <class D> void advance(void *u, uint64_t period_ns) noexcept {
    static_cast<D *>(u)->advance(period_ns);
}
template <class D> uint32_t status_bits(void *u) noexcept {
    return static_cast<const D *>(u)->status_bits();
}
} // namespace detail

/// The backend vtable of `device` (which must outlive the run).
template <class Device> omm_bridge_backend backend_of(Device &device) {
    omm_bridge_backend b{};
    b.user = &device;
    b.read = &detail::read<Device>;
    b.write = &detail::write<Device>;
    if constexpr (detail::has_advance<Device>::value) b.advance = &detail::advance<Device>;
    if constexpr (detail::has_status_bits<Device>::value) b.status_bits = &detail::status_bits<Device>;
    return b;
}

/// omm_bridge_run over `device`; stops when `*stop` becomes non-zero (may be
/// null), a signal (Config::handle_signals) or the duration. Throws Error.
template <class Device>
omm_bridge_report run(const Config &cfg, Device &device, const std::atomic<int> *stop = nullptr) {
    static_assert(sizeof(std::atomic<int>) == sizeof(int) && std::atomic<int>::is_always_lock_free,
                  "the stop flag is read as an int");
    omm_bridge_backend b = backend_of(device);
    omm_bridge_report r = empty_report();
    check(omm_bridge_run(&cfg.get(), &b, reinterpret_cast<const int *>(stop), &r), "omm_bridge_run");
    return r;
}

/// The port API: open in the constructor, close in the destructor.
class Port {
  public:
    explicit Port(const Config &cfg) {
        int rc = OMM_BRIDGE_OK;
        p_ = omm_bridge_port_open(&cfg.get(), &rc);
        if (!p_) check(rc < 0 ? rc : OMM_BRIDGE_ERR_PANIC, "omm_bridge_port_open");
    }
    Port(const Port &) = delete;
    Port &operator=(const Port &) = delete;
    Port(Port &&o) noexcept : p_(std::exchange(o.p_, nullptr)) {}
    Port &operator=(Port &&o) noexcept {
        if (this != &o) {
            omm_bridge_port_close(p_, nullptr);
            p_ = std::exchange(o.p_, nullptr);
        }
        return *this;
    }
    ~Port() { omm_bridge_port_close(p_, nullptr); }

    /// Publishes `state` (seq, stamp_ns, applied_command_seq, safe bit filled
    /// in); returns its seq. Real-time safe; throws only on a failed send.
    uint64_t publish(omm_PlantState &state) {
        check(omm_bridge_port_publish(p_, &state), "omm_bridge_port_publish");
        return state.seq;
    }

    /// Waits up to timeout_ns for the command of state `seq`; true when it
    /// arrived. `act` is the actuation to apply either way. Real-time safe.
    bool wait_command(uint64_t seq, uint64_t timeout_ns, omm_bridge_actuation &act,
                      uint32_t *verdict = nullptr, omm_Command *cmd = nullptr) {
        int rc = check(omm_bridge_port_wait_command(p_, seq, timeout_ns, &act, verdict, cmd),
                       "omm_bridge_port_wait_command");
        return rc == OMM_BRIDGE_OK;
    }

    bool controller_present() const noexcept { return omm_bridge_port_controller_present(p_) == 1; }

    omm_bridge_report report() const {
        omm_bridge_report r = empty_report();
        check(omm_bridge_port_report(p_, &r), "omm_bridge_port_report");
        return r;
    }

    /// Closes now (writes the outputs); throws on an output error. The port
    /// is closed afterwards either way.
    omm_bridge_report close() {
        omm_bridge_report r = empty_report();
        int rc = omm_bridge_port_close(std::exchange(p_, nullptr), &r);
        check(rc, "omm_bridge_port_close");
        return r;
    }

  private:
    omm_bridge_port *p_ = nullptr;
};

} // namespace bridge
} // namespace omm
