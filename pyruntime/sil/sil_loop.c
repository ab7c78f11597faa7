/* sil_loop.c: the SIL closed loop of pyruntime (--controller c), compiled by
 * pyruntime/sil/build.py with gcc into one shared library together with
 *   - generated/<robot>/c/wmr_control.c   the fixed-point laws (called unchanged),
 *   - firmware/src (host build)            the motion controller and the axis controller
 *                                          on hal_host.c, fw_host_api.c's instances,
 *   - sil_casadi.c                         CasADi's C of the float plant step and the ball
 *                                          step (CodeGenerator, written by build.py), and
 *   - sil_layout.h                         the set-point, log and view structs and
 *                                          sil_params_t, rendered from pyruntime/layout.py
 *                                          and manifest.json (sizes are its macros).
 *
 * Firmware in the loop (P.firmware: motor plant, encoder feedback), one motion period:
 *   1. PC: SET_MODE when the mode changes, the set-point (LYAP_SETPOINT, CT_SETPOINT or a
 *      HEARTBEAT when idle) as frames into the firmware's serial receive path;
 *   2. n_sub current ticks: encoder counters floor(theta * counts_per_rad) mod 2^16 and ADC
 *      counts of the plant -> one tick of the motion controller and both axis controllers
 *      (wmr_fwi_tick_io: the axes' current loops, every n_sub-th tick the motion step, the
 *      axis-link frames between them) -> the axes' duty x V_bus -> one plant step;
 *   3. the telemetry is drained; pose, speeds, torque, currents read back for the log.
 * Each sil_t has its own firmware instance (wmr_fw_create): runs are independent, in threads.
 *
 * Direct laws (ideal plant or true-state feedback), one motion period in the firmware's
 * order of operations (pyruntime/sim.py's):
 *   1. encoders: counts = floor(theta * counts_per_rad) of the plant's wheel angles;
 *      dtheta in the odometry's format (residual carried, so the increments sum to the
 *      counts exactly); wmr_odometry; eta from the count differences of this period.
 *      (feedback "state": the true state, rounded into the law's input formats.)
 *   2. law: wmr_lyapunov / wmr_computed_torque (caster point, or the front point by the
 *      mirror map of pyruntime/twins.py done on the integers) / idle.
 *   3. ideal plant: tau (the law's output format) / 2^frac held over the motion period.
 *      motor plant: wmr_torque_to_current once, then n_sub current periods of
 *      ADC sample -> wmr_current_loop -> duty x V_bus held over 1/current_hz.
 * Then, both: the ball step (CasADi), log.
 * Every conversion between formats is a rounding (half up) shift saturated to the
 * destination's manifest range; the formats and ranges come from manifest.json through
 * sil_params_t (filled by pyruntime/sil/runner.py), not from this file.  No heap use
 * inside the loop. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fw_host_api.h"
#include "sil_casadi.h"
#include "sil_layout.h"
#include "wmr_control.h"

#define NX SIL_LOG_X_N          /* rigid-body state */
#define NQ SIL_VIEW_QHAT_N      /* pose */
#define NW SIL_VIEW_CNT_N       /* wheels */
#define NI SIL_LOG_I_REF_N      /* motor currents */
#define NTAU SIL_LOG_TAU_N
#define NXP SIL_VIEW_XP_N       /* largest plant state (motor) */

typedef struct {
    sil_params_t P;
    double xp[NXP], ball[SIL_VIEW_BALL_N], in_goal;
    int32_t q[NQ];             /* odometry pose, odometry_q format */
    int64_t cnt_prev[NW];      /* encoder counts at the last motion step */
    int64_t dth_prev[NW];      /* round(counts x dtheta scale) at the last motion step */
    int64_t k_dth[NW];         /* dtheta LSBs per count x 2^32 */
    int64_t k_eta[NX - NQ][NW]; /* eta_i LSBs (law x format) per count x 2^16 */
    int64_t k_adc[NI];         /* i_meas LSBs per ADC count x 2^16 */
    int64_t pi_q, two_pi_q;    /* pi and 2 pi in the phi format (frac of x[2]) */
    int16_t integ[SIL_VIEW_INTEG_N]; /* current-loop integrators, current_loop_integ format */
    int16_t ly_kp[SIL_P_LYAPUNOV_KP_N], ly_kd[SIL_P_LYAPUNOV_KD_N];
    int16_t ct_kp[SIL_P_COMPUTED_TORQUE_KP_N], ct_kd[SIL_P_COMPUTED_TORQUE_KD_N];
    double xhat[NX];           /* the state estimate the law saw last, real */
    double dtheta[NW];         /* the odometry's input this period, real (log) */
    double i_ref[NI], i_lo[NI], i_hi[NI]; /* current reference and measured range (log) */
    wmr_fw_t *fw;              /* firmware in the loop: the host build's robot */
    int fw_mode;               /* the mode last sent to it (-1: none yet) */
    uint8_t fw_seq;            /* SEQ of the PC's frames */
    double tau_fw[NTAU];       /* the firmware's torque of its last motion step (log) */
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

/* ------------------------------------------------------------------ firmware in the loop */

static void plant(sil_t *s, const double *u);

/* The PC's side of the serial link: frames through the firmware's receive path (the
 * host API's wmr_fwi_rx, as bytes from the UART), reals as Q16.16 saturated to int32. */
static int32_t q16(double v) {
    double r = floor(v * 65536.0 + 0.5);
    if (!(r > (double)INT32_MIN)) return INT32_MIN; /* also NaN */
    if (r >= (double)INT32_MAX) return INT32_MAX;
    return (int32_t)r;
}

static void fw_send(sil_t *s, fw_msg_t *m) {
    uint8_t buf[FW_FRAME_MAX];
    uint8_t n;
    m->seq = s->fw_seq++;
    n = fw_msg_encode(m, buf);
    wmr_fwi_rx(s->fw, buf, n);
}

/* the wheels' encoder counters (free-running 16 bits) and current-sensor ADC counts of
 * the plant's state: counts = floor(theta x counts/rad); adc as in actuate() */
static void fw_sensors(const sil_t *s, int64_t cnt[NW], uint16_t qei[NW], uint16_t adc[NI]) {
    const sil_params_t *P = &s->P;
    int i;
    for (i = 0; i < NW; i++) {
        cnt[i] = (int64_t)floor(s->xp[NX + i] * P->counts_per_rad);
        qei[i] = (uint16_t)((uint64_t)cnt[i] & 0xFFFFu);
    }
    for (i = 0; i < NI; i++) {
        int64_t a = P->plant_motor ? (int64_t)floor(s->xp[NX + NW + i] * P->adc_counts_per_amp + (double)P->adc_zero + 0.5)
                                   : P->adc_zero;
        adc[i] = (uint16_t)clamp64(a, 0, P->adc_max);
    }
}

/* power-on at the start state: two idle motion periods (the axes answer, the motion
 * controller latches their encoders), then SET_POSE with the start pose */
static int fw_boot(sil_t *s) {
    uint16_t qei[NW], adc[NI];
    int16_t duty[NI];
    int64_t cnt[NW];
    fw_msg_t m;
    int k, i;
    if (NW != 2 || NI != 2) return -1; /* the host firmware drives two wheels */
    s->fw = wmr_fw_create();
    if (!s->fw) return -1;
    fw_sensors(s, cnt, qei, adc);
    for (k = 0; k < 2 * s->P.n_sub; k++) (void)wmr_fwi_tick_io(s->fw, qei, adc, duty);
    memset(&m, 0, sizeof(m));
    m.id = FW_MSG_SET_POSE;
    for (i = 0; i < NQ; i++) m.u.pose[i] = q16(s->xp[i]);
    fw_send(s, &m);
    for (i = 0; i < NW; i++) s->cnt_prev[i] = cnt[i];
    return 0;
}

/* this period's commands: SET_MODE when the mode changes, then the set-point (each period:
 * it also feeds the firmware's link watchdog) */
static void fw_command(sil_t *s, const sil_setpoint_t *sp, double tl) {
    static const uint8_t fw_modes[] = {FW_MODE_LYAPUNOV, FW_MODE_COMPUTED_TORQUE, FW_MODE_FRONT, FW_MODE_IDLE};
    int mode = (int)sp->mode[0], i;
    fw_msg_t m;
    memset(&m, 0, sizeof(m));
    if (mode != s->fw_mode) {
        m.id = FW_MSG_SET_MODE;
        m.u.mode = fw_modes[mode == SIL_LYAPUNOV ? 0 : mode == SIL_CT_CASTER ? 1 : mode == SIL_CT_FRONT ? 2 : 3];
        fw_send(s, &m);
        s->fw_mode = mode;
    }
    memset(&m, 0, sizeof(m));
    if (mode == SIL_LYAPUNOV) {
        wmr_fw_peek_t pk;
        double phi, d;
        wmr_fwi_peek(s->fw, &pk);
        phi = ldexp((double)pk.q[2], -16);
        /* phi_d unwrapped to within pi of the telemetry's phi (as the direct loop does) */
        d = remainder(sp->q_d[2] - phi, 2.0 * M_PI);
        m.id = FW_MSG_LYAP_SETPOINT;
        m.u.q_d[0] = q16(sp->q_d[0]);
        m.u.q_d[1] = q16(sp->q_d[1]);
        m.u.q_d[2] = q16(phi + d);
    } else if (mode == SIL_CT_CASTER || mode == SIL_CT_FRONT) {
        m.id = FW_MSG_CT_SETPOINT;
        for (i = 0; i < 2; i++) { /* the set-point advances within the hold (sim.build_loop) */
            m.u.ct_sp.p_d[i] = q16(sp->p_d[i] + sp->p_d_dot[i] * tl + 0.5 * sp->p_d_ddot[i] * tl * tl);
            m.u.ct_sp.p_d_dot[i] = q16(sp->p_d_dot[i] + sp->p_d_ddot[i] * tl);
            m.u.ct_sp.p_d_ddot[i] = q16(sp->p_d_ddot[i]);
        }
    } else {
        m.id = FW_MSG_HEARTBEAT;
    }
    fw_send(s, &m);
}

/* one motion period through the firmware: n_sub current ticks of sensors -> motion
 * controller + both axis controllers (axis-link frames between them) -> duty x V_bus ->
 * plant; then the telemetry bytes are drained (the PC reads them) */
static void fw_period(sil_t *s) {
    const sil_params_t *P = &s->P;
    uint16_t qei[NW], adc[NI];
    int16_t duty[NI];
    int64_t cnt[NW];
    uint8_t junk[256];
    wmr_fw_peek_t pk;
    int k, i;
    for (i = 0; i < NI; i++) {
        s->i_lo[i] = INFINITY;
        s->i_hi[i] = -INFINITY;
    }
    fw_sensors(s, cnt, qei, adc);
    for (i = 0; i < NW; i++) { /* the counts this period started with (log: wheel increments) */
        int64_t a = mul_rshr(cnt[i], s->k_dth[i], 32);
        s->dtheta[i] = real(sil_requant(a - s->dth_prev[i], P->odometry_dtheta[i].frac, &P->odometry_dtheta[i]),
                            P->odometry_dtheta[i].frac);
        s->dth_prev[i] = a;
        s->cnt_prev[i] = cnt[i];
    }
    for (k = 0; k < P->n_sub; k++) {
        double V[NI];
        if (k) fw_sensors(s, cnt, qei, adc);
        for (i = 0; i < NI; i++) { /* the axis's i_meas of this ADC count, real (log) */
            double r = real(sil_requant(mul_rshr((int64_t)adc[i] - P->adc_zero, s->k_adc[i], 16),
                                        P->current_loop_i_meas[i].frac, &P->current_loop_i_meas[i]),
                            P->current_loop_i_meas[i].frac);
            if (r < s->i_lo[i]) s->i_lo[i] = r;
            if (r > s->i_hi[i]) s->i_hi[i] = r;
        }
        (void)wmr_fwi_tick_io(s->fw, qei, adc, duty);
        for (i = 0; i < NI; i++) V[i] = (double)duty[i] * (P->v_bus / 32768.0); /* Q15 of V_bus */
        plant(s, V);
    }
    while (wmr_fwi_tx(s->fw, junk, sizeof(junk)) == sizeof(junk)) {
    }
    wmr_fwi_peek(s->fw, &pk);
    for (i = 0; i < NQ; i++) s->xhat[i] = ldexp((double)pk.q[i], -16);
    for (i = 0; i < NX - NQ; i++) s->xhat[NQ + i] = ldexp((double)pk.eta[i], -16);
    for (i = 0; i < NQ; i++) s->q[i] = sil_to_fix(s->xhat[i], &P->odometry_q[i]);
    for (i = 0; i < NTAU; i++) s->tau_fw[i] = ldexp((double)pk.tau[i], -16);
    for (i = 0; i < NI; i++) {
        s->i_ref[i] = ldexp((double)pk.i_ref[i], -16);
        s->integ[i] = (int16_t)pk.axis_integ[i];
    }
}

/* the firmware's STATUS counters (fw_status_t: 19 x uint32, as the STATUS message); 0 if
 * the firmware is not in the loop */
int32_t sil_fw_status(const sil_t *s, uint32_t *out) {
    fw_status_t st;
    if (!s->fw) return 0;
    wmr_fwi_status(s->fw, &st);
    memcpy(out, &st, sizeof(st));
    return (int32_t)(sizeof(st) / sizeof(uint32_t));
}

void sil_free(sil_t *s) {
    if (s && s->fw) wmr_fw_destroy(s->fw);
    free(s);
}

size_t sil_params_size(void) { return sizeof(sil_params_t); }
size_t sil_log_size(void) { return sizeof(sil_log_t); }
size_t sil_setpoint_size(void) { return sizeof(sil_setpoint_t); }
size_t sil_view_size(void) { return sizeof(sil_view_t); }

sil_t *sil_new(const sil_params_t *P, const double *xp0, const double *ball0, double in_goal0) {
    sil_t *s;
    casadi_int na, nr, niw, nw;
    int i, j;
    sil_plant_work(&na, &nr, &niw, &nw);
    if (na > sil_plant_SZ_ARG || nr > sil_plant_SZ_RES || niw > sil_plant_SZ_IW || nw > sil_plant_SZ_W) return NULL;
    if (P->n_xp != (int32_t)sil_plant_sparsity_in(0)[0] || P->n_xp > NXP) return NULL;
    s = calloc(1, sizeof(*s));
    if (!s) return NULL;
    s->P = *P;
    memcpy(s->xp, xp0, (size_t)P->n_xp * sizeof(double));
    memcpy(s->ball, ball0, sizeof(s->ball));
    s->in_goal = in_goal0;
    for (i = 0; i < NQ; i++) s->q[i] = sil_to_fix(xp0[i], &P->odometry_q[i]);
    for (i = 0; i < NX; i++) s->xhat[i] = xp0[i];
    for (i = 0; i < NW; i++) {
        s->cnt_prev[i] = (int64_t)floor(xp0[NX + i] * P->counts_per_rad);
        s->k_dth[i] = llround(ldexp(1.0 / P->counts_per_rad, P->odometry_dtheta[i].frac + 32));
        s->dth_prev[i] = mul_rshr(s->cnt_prev[i], s->k_dth[i], 32);
    }
    for (i = 0; i < NI; i++)
        s->k_adc[i] = llround(ldexp(1.0 / P->adc_counts_per_amp, P->current_loop_i_meas[i].frac + 16));
    for (i = 0; i < NX - NQ; i++)
        for (j = 0; j < NW; j++)
            s->k_eta[i][j] = llround(ldexp(P->eta_per_count[i * NW + j], P->lyapunov_x[NQ + i].frac + 16));
    s->pi_q = llround(ldexp(M_PI, P->lyapunov_x[2].frac));
    s->two_pi_q = llround(ldexp(2.0 * M_PI, P->lyapunov_x[2].frac));
    for (i = 0; i < SIL_P_LYAPUNOV_KP_N; i++)
        s->ly_kp[i] = (int16_t)sil_to_fix(P->gain_lyapunov_Kp[i], &P->lyapunov_Kp[i]);
    for (i = 0; i < SIL_P_LYAPUNOV_KD_N; i++)
        s->ly_kd[i] = (int16_t)sil_to_fix(P->gain_lyapunov_Kd[i], &P->lyapunov_Kd[i]);
    for (i = 0; i < SIL_P_COMPUTED_TORQUE_KP_N; i++)
        s->ct_kp[i] = (int16_t)sil_to_fix(P->gain_computed_torque_Kp[i], &P->computed_torque_Kp[i]);
    for (i = 0; i < SIL_P_COMPUTED_TORQUE_KD_N; i++)
        s->ct_kd[i] = (int16_t)sil_to_fix(P->gain_computed_torque_Kd[i], &P->computed_torque_Kd[i]);
    s->fw_mode = -1;
    if (P->firmware && fw_boot(s) != 0) {
        sil_free(s);
        return NULL;
    }
    return s;
}

/* the C's state in the view layout (pyruntime/layout.py), real values */
void sil_view(const sil_t *s, sil_view_t *v) {
    int i;
    memset(v, 0, sizeof(*v));
    for (i = 0; i < s->P.n_xp; i++) v->xp[i] = s->xp[i];
    for (i = 0; i < SIL_VIEW_INTEG_N; i++) v->integ[i] = real(s->integ[i], s->P.current_loop_integ[i].frac);
    for (i = 0; i < NQ; i++) v->qhat[i] = s->P.feedback_encoders ? real(s->q[i], s->P.odometry_q[i].frac) : s->xhat[i];
    for (i = 0; i < NW; i++) v->cnt[i] = (double)s->cnt_prev[i];
    for (i = 0; i < NX - NQ; i++) v->etahat[i] = s->xhat[NQ + i];
    for (i = 0; i < SIL_VIEW_BALL_N; i++) v->ball[i] = s->ball[i];
    v->in_goal[0] = s->in_goal;
}

/* ------------------------------------------------------------------ one motion period */

static void plant(sil_t *s, const double *u) {
    double xn[NXP];
    s->p_arg[0] = s->xp;
    s->p_arg[1] = u;
    s->p_res[0] = xn;
    sil_plant(s->p_arg, s->p_res, s->p_iw, s->p_w, 0);
    memcpy(s->xp, xn, (size_t)s->P.n_xp * sizeof(double));
}

/* the state estimate in the law's x format (lyapunov and computed_torque share it) */
static void estimate(sil_t *s, int32_t x[NX]) {
    const sil_params_t *P = &s->P;
    int i;
    if (P->feedback_encoders) {
        int64_t cnt[NW], d[NW];
        int16_t dth[NW];
        int32_t qn[NQ];
        for (i = 0; i < NW; i++) {
            int64_t a;
            cnt[i] = (int64_t)floor(s->xp[NX + i] * P->counts_per_rad);
            d[i] = cnt[i] - s->cnt_prev[i];
            s->cnt_prev[i] = cnt[i];
            a = mul_rshr(cnt[i], s->k_dth[i], 32);
            dth[i] = (int16_t)sil_requant(a - s->dth_prev[i], P->odometry_dtheta[i].frac, &P->odometry_dtheta[i]);
            s->dth_prev[i] = a;
            s->dtheta[i] = real(dth[i], P->odometry_dtheta[i].frac);
        }
        wmr_odometry(s->q, dth, qn);
        for (i = 0; i < NQ; i++) s->q[i] = sil_requant(qn[i], P->odometry_q_next[i].frac, &P->odometry_q[i]);
        s->q[2] = (int32_t)sil_requant(wrap_phi(s, sil_requant(s->q[2], P->odometry_q[2].frac, &P->lyapunov_x[2])),
                                       P->lyapunov_x[2].frac, &P->odometry_q[2]);
        for (i = 0; i < NQ; i++) x[i] = sil_requant(s->q[i], P->odometry_q[i].frac, &P->lyapunov_x[i]);
        for (i = 0; i < NX - NQ; i++) {
            int64_t e = 0;
            int j;
            for (j = 0; j < NW; j++) e += mul_rshr(d[j], s->k_eta[i][j], 16);
            x[NQ + i] = sil_requant(e, P->lyapunov_x[NQ + i].frac, &P->lyapunov_x[NQ + i]);
        }
    } else {
        for (i = 0; i < NX; i++) x[i] = sil_to_fix(s->xp[i], &P->lyapunov_x[i]);
        x[2] = sil_requant(wrap_phi(s, x[2]), P->lyapunov_x[2].frac, &P->lyapunov_x[2]);
        for (i = 0; i < NW; i++) s->dtheta[i] = 0.0; /* odometry is not run */
    }
    for (i = 0; i < NX; i++) s->xhat[i] = real(x[i], P->lyapunov_x[i].frac);
}

/* the law; tau in the format of its output, frac returned in *frac */
static void law(sil_t *s, const int32_t x[NX], const sil_setpoint_t *sp, double tl, int16_t tau[NTAU],
                int32_t *frac) {
    const sil_params_t *P = &s->P;
    int mode = (int)sp->mode[0], i;
    if (mode == SIL_LYAPUNOV) {
        int32_t qd[SIL_SETPOINT_Q_D_N];
        qd[0] = sil_to_fix(sp->q_d[0], &P->lyapunov_q_d[0]);
        qd[1] = sil_to_fix(sp->q_d[1], &P->lyapunov_q_d[1]);
        /* phi_d unwrapped to within pi of phi (as controllers.FloatController.lyapunov) */
        qd[2] = sil_requant(x[2] + wrap_phi(s, (int64_t)sil_to_fix(sp->q_d[2], &P->lyapunov_q_d[2]) - x[2]),
                            P->lyapunov_x[2].frac, &P->lyapunov_q_d[2]);
        wmr_lyapunov(x, qd, s->ly_kp, s->ly_kd, tau);
        *frac = P->lyapunov_tau[0].frac;
    } else if (mode == SIL_CT_CASTER || mode == SIL_CT_FRONT) {
        int32_t pd[SIL_SETPOINT_P_D_N], xm[NX];
        int16_t pv[SIL_SETPOINT_P_D_DOT_N], pa[SIL_SETPOINT_P_D_DDOT_N], tm[NTAU];
        for (i = 0; i < SIL_SETPOINT_P_D_N; i++) { /* the set-point advances within the hold (sim.build_loop) */
            pd[i] = sil_to_fix(sp->p_d[i] + sp->p_d_dot[i] * tl + 0.5 * sp->p_d_ddot[i] * tl * tl,
                               &P->computed_torque_p_d[i]);
            pv[i] = (int16_t)sil_to_fix(sp->p_d_dot[i] + sp->p_d_ddot[i] * tl, &P->computed_torque_p_d_dot[i]);
            pa[i] = (int16_t)sil_to_fix(sp->p_d_ddot[i], &P->computed_torque_p_d_ddot[i]);
        }
        if (mode == SIL_CT_CASTER) {
            wmr_computed_torque(x, pd, pv, pa, s->ct_kp, s->ct_kd, tau);
        } else { /* front point: the law of the mirrored robot (x, y, phi + pi, -eta1, eta2) */
            memcpy(xm, x, sizeof(xm));
            xm[2] = sil_requant(wrap_phi(s, (int64_t)x[2] + s->pi_q), P->computed_torque_x[2].frac, &P->computed_torque_x[2]);
            xm[3] = sil_requant(-(int64_t)x[3], P->computed_torque_x[3].frac, &P->computed_torque_x[3]);
            wmr_computed_torque(xm, pd, pv, pa, s->ct_kp, s->ct_kd, tm);
            tau[0] = neg16(tm[1]);
            tau[1] = neg16(tm[0]);
        }
        *frac = P->computed_torque_tau[0].frac;
    } else {
        for (i = 0; i < NTAU; i++) tau[i] = 0;
        *frac = P->torque_to_current_tau[0].frac;
    }
}

static void actuate(sil_t *s, const int16_t tau[NTAU], int32_t frac) {
    const sil_params_t *P = &s->P;
    int i, k;
    int16_t tc[NTAU], ir[NI], ic[NI];
    if (!P->plant_motor) {
        double u[NTAU];
        for (i = 0; i < NTAU; i++) u[i] = real(tau[i], frac);
        plant(s, u);
        return;
    }
    for (i = 0; i < NTAU; i++) tc[i] = (int16_t)sil_requant(tau[i], frac, &P->torque_to_current_tau[i]);
    wmr_torque_to_current(tc, ir);
    for (i = 0; i < NI; i++) {
        ic[i] = (int16_t)sil_requant(ir[i], P->torque_to_current_i_ref[i].frac, &P->current_loop_i_ref[i]);
        s->i_ref[i] = real(ir[i], P->torque_to_current_i_ref[i].frac);
        s->i_lo[i] = INFINITY;
        s->i_hi[i] = -INFINITY;
    }
    for (k = 0; k < P->n_sub; k++) {
        int16_t im[NI], du[NI], in[NI];
        double V[NI];
        for (i = 0; i < NI; i++) {
            /* current sensor + ADC: ideal mid-tread quantiser, clipped to the converter */
            double r;
            int64_t adc = (int64_t)floor(s->xp[NX + NW + i] * P->adc_counts_per_amp + (double)P->adc_zero + 0.5);
            adc = clamp64(adc, 0, P->adc_max);
            im[i] = (int16_t)sil_requant(mul_rshr(adc - P->adc_zero, s->k_adc[i], 16),
                                         P->current_loop_i_meas[i].frac, &P->current_loop_i_meas[i]);
            r = real(im[i], P->current_loop_i_meas[i].frac);
            if (r < s->i_lo[i]) s->i_lo[i] = r;
            if (r > s->i_hi[i]) s->i_hi[i] = r;
        }
        wmr_current_loop(ic, im, s->integ, du, in);
        for (i = 0; i < NI; i++) {
            s->integ[i] = (int16_t)sil_requant(in[i], P->current_loop_integ_next[i].frac, &P->current_loop_integ[i]);
            V[i] = real(du[i], P->current_loop_duty[i].frac) * P->v_bus;
        }
        plant(s, V);
    }
}

static void ball(sil_t *s) {
    double bn[SIL_VIEW_BALL_N], gn;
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
 * period appends one sil_log_t to log; returns the number appended */
int32_t sil_run(sil_t *s, const sil_setpoint_t *sp, int32_t n, int32_t log_every, sil_log_t *log) {
    int32_t k, cols = 0, i;
    for (k = 0; k < n; k++) {
        int32_t x[NX], frac = 0;
        int16_t tau[NTAU];
        if (s->fw) {
            fw_command(s, sp, k * s->P.dt);
            fw_period(s);
        } else {
            estimate(s, x);
            law(s, x, sp, k * s->P.dt, tau, &frac);
            actuate(s, tau, frac);
        }
        ball(s);
        if (log && (k + 1) % log_every == 0) {
            sil_log_t *c = log + cols;
            for (i = 0; i < NX; i++) c->x[i] = s->xp[i];
            for (i = 0; i < NX; i++) c->xhat[i] = s->xhat[i];
            for (i = 0; i < NTAU; i++) c->tau[i] = s->fw ? s->tau_fw[i] : real(tau[i], frac);
            for (i = 0; i < SIL_LOG_BALL_N; i++) c->ball[i] = s->ball[i];
            c->in_goal[0] = s->in_goal;
            for (i = 0; i < NW; i++) c->dtheta[i] = s->dtheta[i];
            for (i = 0; i < NI; i++) {
                c->i_ref[i] = s->i_ref[i];
                c->i_meas_min[i] = s->i_lo[i];
                c->i_meas_max[i] = s->i_hi[i];
            }
            cols++;
        }
    }
    return cols;
}
