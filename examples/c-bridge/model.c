/* model.c: the stand-in driver of the example bridges (see model.h). */
#include "model.h"

#include <math.h>
#include <string.h>

/* TABLE I wheel geometry [m]. */
static const double WHEEL_R = 0.1, WHEEL_D = 0.05, WHEEL_BIG_D = 0.2;
/* Wheel servo time constant [s]. */
static const double WHEEL_TAU = 0.02;
/* Arm joint inertias [kg m^2] and viscous damping [N m s/rad]. */
static const double ARM_J[3] = {1.422, 0.5851, 0.0367};
static const double ARM_B[3] = {0.5, 0.3, 0.2};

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

/* Least-squares platform rates J0+ zeta_dot (normal equations, Cramer). */
static int platform_rates(double j[6][3], const double zd[6], double v[3]) {
    double a[3][3] = {{0}}, b[3] = {0};
    for (int k = 0; k < 6; k++)
        for (int r = 0; r < 3; r++) {
            b[r] += j[k][r] * zd[k];
            for (int c = 0; c < 3; c++) a[r][c] += j[k][r] * j[k][c];
        }
    double d = det3(a);
    if (!isfinite(d) || fabs(d) < 1e-12) return 0;
    for (int c = 0; c < 3; c++) {
        double m[3][3];
        memcpy(m, a, sizeof m);
        for (int r = 0; r < 3; r++) m[r][c] = b[r];
        v[c] = det3(m) / d;
    }
    return 1;
}

void model_init(omm_model *m) {
    static const double q0[6] = {2.0, 2.0, 0.5, 1.0, 1.0, 1.0};
    memset(m, 0, sizeof *m);
    memcpy(m->q, q0, sizeof q0);
}

void model_write(omm_model *m, const double wheel_rate[6], const double arm_torque[3]) {
    memcpy(m->u, wheel_rate, sizeof m->u);
    memcpy(m->tau, arm_torque, sizeof m->tau);
}

void model_advance(omm_model *m, uint64_t dt_ns) {
    const double dt = (double)dt_ns * 1e-9;
    const double a = dt / (WHEEL_TAU + dt); /* implicit Euler of the servo */
    for (int i = 0; i < 6; i++) {
        double before = m->zeta_dot[i];
        m->zeta_dot[i] += a * (m->u[i] - m->zeta_dot[i]);
        m->zeta[i] += 0.5 * (before + m->zeta_dot[i]) * dt;
    }
    double j[6][3], v[3];
    const double eta[3] = {m->zeta[1], m->zeta[3], m->zeta[5]};
    wheel_jacobian(m->q[2], eta, j);
    if (platform_rates(j, m->zeta_dot, v))
        for (int i = 0; i < 3; i++) {
            m->q[i] += 0.5 * (m->qd[i] + v[i]) * dt;
            m->qd[i] = v[i];
        }
    for (int i = 0; i < 3; i++) { /* J q'' = tau - b q', semi-implicit Euler */
        m->qd[3 + i] += dt * (m->tau[i] - ARM_B[i] * m->qd[3 + i]) / ARM_J[i];
        m->q[3 + i] += dt * m->qd[3 + i];
    }
    m->time_ns += dt_ns;
}

void model_read(const omm_model *m, omm_PlantState *out) {
    out->sim_time_ns = m->time_ns;
    memcpy(out->q, m->q, sizeof out->q);
    memcpy(out->qd, m->qd, sizeof out->qd);
    memcpy(out->wheel, m->zeta, sizeof out->wheel);
    memcpy(out->wheel_rate, m->zeta_dot, sizeof out->wheel_rate);
}
