/* STAND-IN for generated/<robot>/c/wmr_control.c, for firmware tests only, NOT product
 * code: rough laws in double precision with the contract's signatures and formats (see
 * gen_standin.py). The real generated code replaces it as soon as it lands. */
#include <math.h>
#include "wmr_control.h"

#define R_WHEEL 0.075
#define L_HALF 0.2

static double in(int32_t v, int frac) { return (double)v / (double)(1L << frac); }
static int32_t out32(double v, int frac) {
    double s = nearbyint(v * (double)(1L << frac));
    if (s > 2147483647.0) return INT32_MAX;
    if (s < -2147483648.0) return INT32_MIN;
    return (int32_t)s;
}
static int16_t out16(double v, int frac) {
    int32_t s = out32(v, frac);
    return (int16_t)(s > INT16_MAX ? INT16_MAX : s < INT16_MIN ? INT16_MIN : s);
}
static double clamp(double v, double m) { return v > m ? m : v < -m ? -m : v; }

void wmr_lyapunov(const int32_t x[5], const int32_t q_d[3], const int16_t Kp[3],
                  const int16_t Kd[3], int16_t tau[2]) {
    double phi = in(x[2], 16), e1 = in(x[3], 18), e2 = in(x[4], 16);
    double ex = in(q_d[0], 20) - in(x[0], 20), ey = in(q_d[1], 20) - in(x[1], 20);
    double ephi = in(q_d[2], 16) - phi;
    double f = in(Kp[0], 12) * (-sin(phi) * ex) + in(Kp[1], 12) * cos(phi) * ey - in(Kd[0], 12) * e1;
    double m = in(Kp[2], 12) * ephi - in(Kd[2], 12) * e2;
    tau[0] = out16(clamp(f + m, 4.0), 12);
    tau[1] = out16(clamp(f - m, 4.0), 12);
}

void wmr_computed_torque(const int32_t x[5], const int32_t p_d[2], const int16_t p_d_dot[2],
                         const int16_t p_d_ddot[2], const int16_t Kp[2], const int16_t Kd[2],
                         int16_t tau[2]) {
    double phi = in(x[2], 16), e1 = in(x[3], 18);
    double ex = in(p_d[0], 20) - in(x[0], 20), ey = in(p_d[1], 20) - in(x[1], 20);
    double vx = in(p_d_dot[0], 12) + e1 * sin(phi), vy = in(p_d_dot[1], 12) - e1 * cos(phi);
    double ax = in(p_d_ddot[0], 12) + in(Kp[0], 12) * ex + in(Kd[0], 12) * vx;
    double ay = in(p_d_ddot[1], 12) + in(Kp[1], 12) * ey + in(Kd[1], 12) * vy;
    double f = 0.75 * (-sin(phi) * ax + cos(phi) * ay);
    tau[0] = out16(clamp(f, 4.0), 12);
    tau[1] = out16(clamp(f, 4.0), 12);
}

void wmr_odometry(const int32_t q[3], const int16_t dtheta[2], int32_t q_next[3]) {
    double phi = in(q[2], 26), dr = in(dtheta[0], 14), dl = in(dtheta[1], 14);
    double ds = R_WHEEL / 2 * (dr + dl), dphi = R_WHEEL / (2 * L_HALF) * (dr - dl);
    double pm = phi + dphi / 2;
    q_next[0] = out32(in(q[0], 24) - ds * sin(pm), 24);
    q_next[1] = out32(in(q[1], 24) + ds * cos(pm), 24);
    q_next[2] = out32(phi + dphi, 26);
}

void wmr_torque_to_current(const int16_t tau[2], int16_t i_ref[2]) {
    for (int k = 0; k < 2; k++) i_ref[k] = out16(clamp(in(tau[k], 12) / (26.0 * 0.0302), 6.0), 11);
}

void wmr_current_loop(const int16_t i_ref[2], const int16_t i_meas[2], const int32_t integ[2],
                      int16_t duty[2], int32_t integ_next[2]) {
    for (int k = 0; k < 2; k++) {
        double e = in(i_ref[k], 11) - in(i_meas[k], 11);
        double ig = clamp(in(integ[k], 20) + 0.3 * e * 1e-4 * 1000.0, 1.0);
        duty[k] = out16(clamp(0.05 * e + ig, 1.0), 15);
        integ_next[k] = out32(ig, 20);
    }
}
