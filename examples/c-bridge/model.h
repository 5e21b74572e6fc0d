/*
 * model.h: the stand-in "driver" of the example bridges, a small model of
 * the robot so that the loop with omm-controller closes without hardware:
 *
 *  - wheel servos: first order, zeta_dot' = (u - zeta_dot) / WHEEL_TAU;
 *  - platform: its rates from the wheel rates by least squares through the
 *    wheel Jacobian J0 (the paper's eq. 2; odometry, eqs. 3-4);
 *  - arm: each joint a torque-driven double integrator with viscous
 *    damping, J q'' = tau - b q'.
 *
 * A real bridge replaces model_write with the drives' set-points, model_read
 * with the encoders and drops model_advance (time passes by itself).
 * Real-time safe: no allocation, no blocking, no printf.
 */
#pragma once

#include <stdint.h>

#include "omm_abi.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct omm_model {
    double q[6], qd[6], zeta[6], zeta_dot[6];
    double u[6], tau[3];
    uint64_t time_ns;
} omm_model;

/** The paper's initial pose q(0) = [2, 2, 0.5, 1, 1, 1], at rest. */
void model_init(omm_model *m);
/** Set-points: wheel rates [rad/s], arm torques [N m]. */
void model_write(omm_model *m, const double wheel_rate[6], const double arm_torque[3]);
/** One step of dt_ns. */
void model_advance(omm_model *m, uint64_t dt_ns);
/** The measured fields of a state: sim_time_ns, q, qd, wheel, wheel_rate. */
void model_read(const omm_model *m, omm_PlantState *out);

#ifdef __cplusplus
}
#endif
