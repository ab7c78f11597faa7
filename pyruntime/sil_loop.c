/* sil_loop.c: the SIL closed loop of pyruntime (--controller c), compiled by pyruntime/sil.py
 * with gcc into one shared library together with
 *   - generated/<robot>/c/wmr_control.c   the fixed-point laws (called unchanged), and
 *   - sil_casadi.c                         CasADi's C of the float plant step and the ball
 *                                          step (CodeGenerator, written by sil.py).
 *
 * One motion period (1/motion_hz), as on the robot and in the order of pyruntime/sim.py:
 *   1. encoders: counts = floor(theta * counts_per_rad) of the plant's wheel angles;
 *      dtheta in the odometry's format (residual carried, so the increments sum to the
 *      counts exactly); wmr_odometry; eta from the count differences of this period.
 *      (feedback "state": the true state, rounded into the law's input formats.)
 *   2. law: wmr_lyapunov / wmr_computed_torque (caster point, or the front point by the
 *      mirror map of pyruntime/twins.py done on the integers) / idle.
 *   3. ideal plant: tau (the law's output format) / 2^frac held over the motion period.
 *      motor plant: wmr_torque_to_current once, then n_sub current periods of
 *      ADC sample -> wmr_current_loop -> duty x V_bus held over 1/current_hz.
 *   4. ball step (CasADi), log.
 * Every conversion between formats is a rounding (half up) shift saturated to the
 * destination's manifest range; the formats and ranges come from manifest.json through
 * sil_params_t (filled by sil.py), not from this file.  No heap use inside the loop. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "sil_casadi.h"
#include "wmr_control.h"

typedef struct {
    int32_t lo, hi;  /* integer range: manifest min/max x 2^frac, inside the C type */
    int32_t frac;    /* manifest frac_bits */
} sil_fmt_t;

/* the layout is mirrored by pyruntime/sil.py (ctypes); sil_params_size() checks it */
typedef struct {
    sil_fmt_t ly_x[5], ly_qd[3], ly_kp[3], ly_kd[3], ly_tau[2];
    sil_fmt_t ct_x[5], ct_pd[2], ct_pdd[2], ct_pddd[2], ct_kp[2], ct_kd[2], ct_tau[2];
    sil_fmt_t od_q[3], od_dth[2], od_qn[3];
    sil_fmt_t tc_tau[2], tc_iref[2];
    sil_fmt_t cl_iref[2], cl_imeas[2], cl_integ[2], cl_duty[2], cl_integn[2];
    double ly_Kp[3], ly_Kd[3], ct_Kp[2], ct_Kd[2]; /* gains (robot file) */
    double dt;                 /* motion period, s */
    double counts_per_rad;     /* encoder counts per wheel radian */
    double eta_per_count[2][2];/* eta_i per count of wheel j within one motion period */
    double adc_counts_per_amp; /* current sensor + ADC: counts = zero + i * counts_per_amp */
    double v_bus;
    int32_t adc_zero, adc_max; /* mid-scale count; 2^bits - 1 */
    int32_t n_sub;             /* current periods per motion period */
    int32_t plant_motor;       /* 0: sil_plant(xp[7], tau); 1: sil_plant(xp[9], V) per current period */
    int32_t n_xp;
    int32_t feedback_encoders;
} sil_params_t;

enum { SIL_LYAPUNOV = 0, SIL_CT_CASTER = 1, SIL_CT_FRONT = 2, SIL_IDLE = 3 };
#define SIL_N_LOG 17
#define SIL_N_VIEW 23

typedef struct {
    sil_params_t P;
    double xp[9], ball[4], in_goal;
    int32_t q[3];              /* odometry pose, od_q format */
    int64_t cnt_prev[2];       /* encoder counts at the last motion step */
    int64_t dth_prev[2];       /* round(counts x dtheta scale) at the last motion step */
    int64_t k_dth[2];          /* dtheta LSBs per count x 2^32 */
    int64_t k_eta[2][2];       /* eta_i LSBs (law x format) per count x 2^16 */
    int64_t k_adc[2];          /* i_meas LSBs per ADC count x 2^16 */
    int64_t pi_q, two_pi_q;    /* pi and 2 pi in the phi format (frac of x[2]) */
    int16_t integ[2];          /* current-loop integrators, cl_integ format */
    int16_t ly_kp[3], ly_kd[3], ct_kp[2], ct_kd[2];
    double xhat[5];            /* the state estimate the law saw last, real */
    const casadi_real *p_arg[sil_plant_SZ_ARG + 1];
    casadi_real *p_res[sil_plant_SZ_RES + 1];
    casadi_int p_iw[sil_plant_SZ_IW + 1];
    casadi_real p_w[sil_plant_SZ_W + 1];
    const casadi_real *b_arg[sil_ball_SZ_ARG + 1];
    casadi_real *b_res[sil_ball_SZ_RES + 1];
    casadi_int b_iw[sil_ball_SZ_IW + 1];
    casadi_real b_w[sil_ball_SZ_W + 1];
} sil_t;

/* ------------------------------------------------------------------ conversions */

static int64_t clamp64(int64_t v, int64_t lo, int64_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* a real value into a format: round half up, saturate to the manifest range */
int32_t sil_to_fix(double v, const sil_fmt_t *f) {
    double s = ldexp(v, f->frac) + 0.5;
    if (!(s > (double)f->lo)) return f->lo; /* also NaN */
    if (s >= (double)f->hi + 1.0) return f->hi;
    return (int32_t)clamp64((int64_t)floor(s), f->lo, f->hi);
}

/* a value with `from` frac bits into a format: rounding (half up) shift, saturate */
int32_t sil_requant(int64_t v, int32_t from, const sil_fmt_t *f) {
    int32_t s = from - f->frac;
    if (s > 0) v = (v + ((int64_t)1 << (s - 1))) >> s;
    else if (s < 0) v = clamp64(v, INT64_MIN >> -s, INT64_MAX >> -s) * ((int64_t)1 << -s);
    return (int32_t)clamp64(v, f->lo, f->hi);
}

static double real(int64_t v, int32_t frac) { return ldexp((double)v, -frac); }

/* (v * k) / 2^s rounded half up, k and v small enough for int64 */
static int64_t mul_rshr(int64_t v, int64_t k, int s) {
    return (v * k + ((int64_t)1 << (s - 1))) >> s;
}

/* phi into [-pi, pi) in its format (2 pi is rounded to the format: <= 0.5 LSB per wrap) */
static int64_t wrap_phi(const sil_t *s, int64_t a) {
    while (a >= s->pi_q) a -= s->two_pi_q;
    while (a < -s->pi_q) a += s->two_pi_q;
    return a;
}

static int16_t neg16(int16_t v) { return v == INT16_MIN ? INT16_MAX : (int16_t)-v; }

/* ------------------------------------------------------------------ set-up */

size_t sil_params_size(void) { return sizeof(sil_params_t); }
int32_t sil_n_log(void) { return SIL_N_LOG; }
int32_t sil_n_view(void) { return SIL_N_VIEW; }

sil_t *sil_new(const sil_params_t *P, const double *xp0, const double *ball0, double in_goal0) {
    sil_t *s;
    casadi_int na, nr, niw, nw;
    int i, j;
    sil_plant_work(&na, &nr, &niw, &nw);
    if (na > sil_plant_SZ_ARG || nr > sil_plant_SZ_RES || niw > sil_plant_SZ_IW || nw > sil_plant_SZ_W) return NULL;
    if (P->n_xp != (int32_t)sil_plant_sparsity_in(0)[0]) return NULL;
    s = calloc(1, sizeof(*s));
    if (!s) return NULL;
    s->P = *P;
    memcpy(s->xp, xp0, (size_t)P->n_xp * sizeof(double));
    memcpy(s->ball, ball0, 4 * sizeof(double));
    s->in_goal = in_goal0;
    for (i = 0; i < 3; i++) s->q[i] = sil_to_fix(xp0[i], &P->od_q[i]);
    for (i = 0; i < 5; i++) s->xhat[i] = xp0[i];
    for (i = 0; i < 2; i++) {
        s->cnt_prev[i] = (int64_t)floor(xp0[5 + i] * P->counts_per_rad);
        s->k_dth[i] = llround(ldexp(1.0 / P->counts_per_rad, P->od_dth[i].frac + 32));
        s->dth_prev[i] = mul_rshr(s->cnt_prev[i], s->k_dth[i], 32);
        s->k_adc[i] = llround(ldexp(1.0 / P->adc_counts_per_amp, P->cl_imeas[i].frac + 16));
        for (j = 0; j < 2; j++) s->k_eta[i][j] = llround(ldexp(P->eta_per_count[i][j], P->ly_x[3 + i].frac + 16));
    }
    s->pi_q = llround(ldexp(M_PI, P->ly_x[2].frac));
    s->two_pi_q = llround(ldexp(2.0 * M_PI, P->ly_x[2].frac));
    for (i = 0; i < 3; i++) {
        s->ly_kp[i] = (int16_t)sil_to_fix(P->ly_Kp[i], &P->ly_kp[i]);
        s->ly_kd[i] = (int16_t)sil_to_fix(P->ly_Kd[i], &P->ly_kd[i]);
    }
    for (i = 0; i < 2; i++) {
        s->ct_kp[i] = (int16_t)sil_to_fix(P->ct_Kp[i], &P->ct_kp[i]);
        s->ct_kd[i] = (int16_t)sil_to_fix(P->ct_Kd[i], &P->ct_kd[i]);
    }
    return s;
}

void sil_free(sil_t *s) { free(s); }

/* xp[9], integ[2] (real), qhat[3], cnt[2], etahat[2], ball[4], in_goal: sim.Layout's slots */
void sil_view(const sil_t *s, double out[SIL_N_VIEW]) {
    int i;
    memset(out, 0, SIL_N_VIEW * sizeof(double));
    for (i = 0; i < s->P.n_xp; i++) out[i] = s->xp[i];
    for (i = 0; i < 2; i++) out[9 + i] = real(s->integ[i], s->P.cl_integ[i].frac);
    for (i = 0; i < 3; i++) out[11 + i] = s->P.feedback_encoders ? real(s->q[i], s->P.od_q[i].frac) : s->xhat[i];
    for (i = 0; i < 2; i++) out[14 + i] = (double)s->cnt_prev[i];
    for (i = 0; i < 2; i++) out[16 + i] = s->xhat[3 + i];
    for (i = 0; i < 4; i++) out[18 + i] = s->ball[i];
    out[22] = s->in_goal;
}

/* ------------------------------------------------------------------ one motion period */

static void plant(sil_t *s, const double *u) {
    double xn[9];
    s->p_arg[0] = s->xp;
    s->p_arg[1] = u;
    s->p_res[0] = xn;
    sil_plant(s->p_arg, s->p_res, s->p_iw, s->p_w, 0);
    memcpy(s->xp, xn, (size_t)s->P.n_xp * sizeof(double));
}

/* the state estimate in the law's x format (lyapunov and computed_torque share it) */
static void estimate(sil_t *s, int32_t x[5]) {
    const sil_params_t *P = &s->P;
    int i;
    if (P->feedback_encoders) {
        int64_t cnt[2], d[2];
        int16_t dth[2];
        int32_t qn[3];
        for (i = 0; i < 2; i++) {
            int64_t a;
            cnt[i] = (int64_t)floor(s->xp[5 + i] * P->counts_per_rad);
            d[i] = cnt[i] - s->cnt_prev[i];
            s->cnt_prev[i] = cnt[i];
            a = mul_rshr(cnt[i], s->k_dth[i], 32);
            dth[i] = (int16_t)sil_requant(a - s->dth_prev[i], P->od_dth[i].frac, &P->od_dth[i]);
            s->dth_prev[i] = a;
        }
        wmr_odometry(s->q, dth, qn);
        for (i = 0; i < 3; i++) s->q[i] = sil_requant(qn[i], P->od_qn[i].frac, &P->od_q[i]);
        s->q[2] = (int32_t)sil_requant(wrap_phi(s, sil_requant(s->q[2], P->od_q[2].frac, &P->ly_x[2])),
                                       P->ly_x[2].frac, &P->od_q[2]);
        for (i = 0; i < 3; i++) x[i] = sil_requant(s->q[i], P->od_q[i].frac, &P->ly_x[i]);
        for (i = 0; i < 2; i++)
            x[3 + i] = sil_requant(mul_rshr(d[0], s->k_eta[i][0], 16) + mul_rshr(d[1], s->k_eta[i][1], 16),
                                   P->ly_x[3 + i].frac, &P->ly_x[3 + i]);
    } else {
        for (i = 0; i < 5; i++) x[i] = sil_to_fix(s->xp[i], &P->ly_x[i]);
        x[2] = sil_requant(wrap_phi(s, x[2]), P->ly_x[2].frac, &P->ly_x[2]);
    }
    for (i = 0; i < 5; i++) s->xhat[i] = real(x[i], P->ly_x[i].frac);
}

/* the law; tau in the format of its output, frac returned in *frac */
static void law(sil_t *s, const int32_t x[5], const double sp[7], double tl, int16_t tau[2], int32_t *frac) {
    const sil_params_t *P = &s->P;
    int mode = (int)sp[0], i;
    if (mode == SIL_LYAPUNOV) {
        int32_t qd[3];
        qd[0] = sil_to_fix(sp[1], &P->ly_qd[0]);
        qd[1] = sil_to_fix(sp[2], &P->ly_qd[1]);
        /* phi_d unwrapped to within pi of phi (as controllers.FloatController.lyapunov) */
        qd[2] = sil_requant(x[2] + wrap_phi(s, (int64_t)sil_to_fix(sp[3], &P->ly_qd[2]) - x[2]),
                            P->ly_x[2].frac, &P->ly_qd[2]);
        wmr_lyapunov(x, qd, s->ly_kp, s->ly_kd, tau);
        *frac = P->ly_tau[0].frac;
    } else if (mode == SIL_CT_CASTER || mode == SIL_CT_FRONT) {
        int32_t pd[2], xm[5];
        int16_t pv[2], pa[2], tm[2];
        for (i = 0; i < 2; i++) { /* the set-point advances within the hold (sim.build_loop) */
            pd[i] = sil_to_fix(sp[1 + i] + sp[3 + i] * tl + 0.5 * sp[5 + i] * tl * tl, &P->ct_pd[i]);
            pv[i] = (int16_t)sil_to_fix(sp[3 + i] + sp[5 + i] * tl, &P->ct_pdd[i]);
            pa[i] = (int16_t)sil_to_fix(sp[5 + i], &P->ct_pddd[i]);
        }
        if (mode == SIL_CT_CASTER) {
            wmr_computed_torque(x, pd, pv, pa, s->ct_kp, s->ct_kd, tau);
        } else { /* front point: the law of the mirrored robot (x, y, phi + pi, -eta1, eta2) */
            memcpy(xm, x, sizeof(xm));
            xm[2] = sil_requant(wrap_phi(s, (int64_t)x[2] + s->pi_q), P->ct_x[2].frac, &P->ct_x[2]);
            xm[3] = sil_requant(-(int64_t)x[3], P->ct_x[3].frac, &P->ct_x[3]);
            wmr_computed_torque(xm, pd, pv, pa, s->ct_kp, s->ct_kd, tm);
            tau[0] = neg16(tm[1]);
            tau[1] = neg16(tm[0]);
        }
        *frac = P->ct_tau[0].frac;
    } else {
        tau[0] = tau[1] = 0;
        *frac = P->tc_tau[0].frac;
    }
}

static void actuate(sil_t *s, const int16_t tau[2], int32_t frac) {
    const sil_params_t *P = &s->P;
    int i, k;
    if (!P->plant_motor) {
        double u[2] = {real(tau[0], frac), real(tau[1], frac)};
        plant(s, u);
        return;
    }
    int16_t tc[2], ir[2], ic[2];
    for (i = 0; i < 2; i++) tc[i] = (int16_t)sil_requant(tau[i], frac, &P->tc_tau[i]);
    wmr_torque_to_current(tc, ir);
    for (i = 0; i < 2; i++) ic[i] = (int16_t)sil_requant(ir[i], P->tc_iref[i].frac, &P->cl_iref[i]);
    for (k = 0; k < P->n_sub; k++) {
        int16_t im[2], du[2], in[2];
        double V[2];
        for (i = 0; i < 2; i++) {
            /* current sensor + ADC: ideal mid-tread quantiser, clipped to the converter */
            int64_t adc = (int64_t)floor(s->xp[7 + i] * P->adc_counts_per_amp + (double)P->adc_zero + 0.5);
            adc = clamp64(adc, 0, P->adc_max);
            im[i] = (int16_t)sil_requant(mul_rshr(adc - P->adc_zero, s->k_adc[i], 16),
                                         P->cl_imeas[i].frac, &P->cl_imeas[i]);
        }
        wmr_current_loop(ic, im, s->integ, du, in);
        for (i = 0; i < 2; i++) {
            s->integ[i] = (int16_t)sil_requant(in[i], P->cl_integn[i].frac, &P->cl_integ[i]);
            V[i] = real(du[i], P->cl_duty[i].frac) * P->v_bus;
        }
        plant(s, V);
    }
}

static void ball(sil_t *s) {
    double bn[4], gn;
    s->b_arg[0] = s->ball;
    s->b_arg[1] = s->xp;
    s->b_arg[2] = &s->in_goal;
    s->b_res[0] = bn;
    s->b_res[1] = &gn;
    sil_ball(s->b_arg, s->b_res, s->b_iw, s->b_w, 0);
    memcpy(s->ball, bn, sizeof(bn));
    s->in_goal = gn;
}

/* n motion periods with the set-point sp held (chunk-local time from 0); every log_every-th
 * period appends one column of SIL_N_LOG values to log (column-major); returns columns */
int32_t sil_run(sil_t *s, const double sp[7], int32_t n, int32_t log_every, double *log) {
    int32_t k, cols = 0, i;
    for (k = 0; k < n; k++) {
        int32_t x[5], frac;
        int16_t tau[2];
        estimate(s, x);
        law(s, x, sp, k * s->P.dt, tau, &frac);
        actuate(s, tau, frac);
        ball(s);
        if (log && (k + 1) % log_every == 0) {
            double *c = log + (size_t)cols * SIL_N_LOG;
            for (i = 0; i < 5; i++) c[i] = s->xp[i];
            for (i = 0; i < 5; i++) c[5 + i] = s->xhat[i];
            c[10] = real(tau[0], frac);
            c[11] = real(tau[1], frac);
            for (i = 0; i < 4; i++) c[12 + i] = s->ball[i];
            c[16] = s->in_goal;
            cols++;
        }
    }
    return cols;
}
