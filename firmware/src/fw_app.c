/* fw_app.c: scheduler, motion loop, PC link and axis-link master of the motion controller
 * (PIC18F26K22). Pure C99 on top of hal.h and the generated laws; builds for the PIC
 * (sdcc) and the host (gcc). See fw_app.h for the timing and README.md for the protocol.
 *
 * Written first for the 16 KB of an 18F4431: values cross between the generated functions,
 * the link (Q16) and the telemetry through one table-driven converter (fw_cvs: a table
 * of jobs, each a run of elements with a shift per element, from the manifest's formats)
 * instead of a 32-bit conversion per element at every call site; setpoints and gains are
 * kept in the laws' own formats, converted once when their command arrives. */
#include <stddef.h>
#include "fw_app.h"
#include "hal.h"

#include "fw_fixed.h"
#if defined(__SDCC)
#include "hal_pic18f26k22.h" /* hal_al_read, the receive ring (fw_axis_link_poll) */
#endif

#ifdef FW_HOST /* the simulator's hooks, declared in fw_app.h */
#define FW_TRACE(ev) fw_host_trace(ev)
#define FW_BUSY() fw_host_busy()
#define FW_ON_MSG()                    \
    do {                               \
        (void)fw_msg_decode(&fw_link.msg); \
        fw_host_on_msg(&fw_link.msg);  \
    } while (0)
#else
#define FW_TRACE(ev) ((void)0)
#define FW_BUSY() ((void)0)
#define FW_ON_MSG() \
    do {            \
    } while (0)
#endif

#ifndef FW_HOST /* host: in the instance (fw_app.h) */
fw_state_t fw;
fw_law_t fw_law;
#endif

/* ------------------------------------------------------------------ conversions */

/* A job converts n elements (int16 or int32 each side) from one of three objects to
 * another, element i by sh[i] fractional bits: sh > 0 shifts left and saturates, sh < 0
 * shifts right and rounds half up, then the value saturates to the destination's type.
 * This is FW_REQ + FW_ARG of fw_fixed.h with the shift as data. */
#define SZ(T) ((sizeof(T) == 4u) ? 1u : 0u)
typedef struct {
    uint8_t fl;     /* n | 0x80 source int32 | 0x40 destination int32 */
    const uint8_t FW_DATA *src;
    uint8_t FW_DATA *dst;
    int8_t sh[5];
} cv_job_t;
/* (sdcc 4.2 takes &object + offsetof in a static initialiser, not &object.member) */
#define JOB(SP, ST, DP, DT, N) (uint8_t)((uint8_t)(N) | (uint8_t)(SZ(ST) << 7u) | (uint8_t)(SZ(DT) << 6u)), SP, DP
#ifdef FW_HOST /* host: offsets in the instance, based at fw_app_cur when run (CV_AT) */
#define OF_INST(m) ((uint8_t *)offsetof(fw_app_inst_t, m))
#define OF_FW(m) OF_INST(st.m)
#define OF_LAW(m) OF_INST(law.m)
#define OF_MSG(m) OF_INST(proto.rx.u.f.cmd.m)
#define CV_AT(p) ((uint8_t *)fw_app_cur + (size_t)(p))
#else
#define OF_FW(m) ((uint8_t FW_DATA *)&fw + offsetof(fw_state_t, m))
#define OF_LAW(m) ((uint8_t FW_DATA *)&fw_law + offsetof(fw_law_t, m))
#define OF_MSG(m) ((uint8_t FW_DATA *)&fw_rx + offsetof(fw_parser_t, u.f.cmd.m))
#define CV_AT(p) (p)
#endif
#define Q16 FW_WIRE_FRAC
/* shifts: element i of argument A of function F from source frac S_i */
#define SH2(F, A, S0, S1) {WMR_##F##_##A##_FRAC_0 - (S0), WMR_##F##_##A##_FRAC_1 - (S1)}
#define SH3(F, A, S0, S1, S2) {WMR_##F##_##A##_FRAC_0 - (S0), WMR_##F##_##A##_FRAC_1 - (S1), WMR_##F##_##A##_FRAC_2 - (S2)}

enum {
#if FW_LAW_LYAPUNOV
    J_LY_QD, J_LY_KP, J_LY_KD,
#endif
#if FW_LAW_COMPUTED_TORQUE
    J_CT_PD, J_CT_PV, J_CT_PA, J_CT_KP, J_CT_KD,
#endif
    J_POSE, J_N
};

static const cv_job_t FW_CODE cv_job[J_N] = {
#if FW_LAW_LYAPUNOV
    /* LYAP_SETPOINT, LYAP_GAINS: Q16 -> the law's formats */
    {JOB(OF_MSG(q_d), int32_t, OF_LAW(ly_qd), fw_lyapunov_q_d_t, 3), SH3(LYAPUNOV, Q_D, Q16, Q16, Q16)},
    {JOB(OF_MSG(lyap_gains.kp), int32_t, OF_LAW(ly_kp), fw_lyapunov_Kp_t, 3), SH3(LYAPUNOV, KP, Q16, Q16, Q16)},
    {JOB(OF_MSG(lyap_gains.kd), int32_t, OF_LAW(ly_kd), fw_lyapunov_Kd_t, 3), SH3(LYAPUNOV, KD, Q16, Q16, Q16)},
#endif
#if FW_LAW_COMPUTED_TORQUE
    {JOB(OF_MSG(ct_sp.p_d), int32_t, OF_LAW(ct_pd), fw_computed_torque_p_d_t, 2), SH2(COMPUTED_TORQUE, P_D, Q16, Q16)},
    {JOB(OF_MSG(ct_sp.p_d_dot), int32_t, OF_LAW(ct_pv), fw_computed_torque_p_d_dot_t, 2), SH2(COMPUTED_TORQUE, P_D_DOT, Q16, Q16)},
    {JOB(OF_MSG(ct_sp.p_d_ddot), int32_t, OF_LAW(ct_pa), fw_computed_torque_p_d_ddot_t, 2), SH2(COMPUTED_TORQUE, P_D_DDOT, Q16, Q16)},
    {JOB(OF_MSG(ct_gains.kp), int32_t, OF_LAW(ct_kp), fw_computed_torque_Kp_t, 2), SH2(COMPUTED_TORQUE, KP, Q16, Q16)},
    {JOB(OF_MSG(ct_gains.kd), int32_t, OF_LAW(ct_kd), fw_computed_torque_Kd_t, 2), SH2(COMPUTED_TORQUE, KD, Q16, Q16)},
#endif
    /* SET_POSE */
    {JOB(OF_MSG(pose), int32_t, OF_FW(q), fw_odometry_q_t, 3), SH3(ODOMETRY, Q, Q16, Q16, Q16)},
};

/* the same in line on a variable v (int32), in place: no call, no copy of the argument */
#define SAT16_IN(v)                                   \
    do {                                              \
        if ((v) > INT16_MAX) {                        \
            (v) = INT16_MAX;                          \
        } else if ((v) < INT16_MIN) {                 \
            (v) = INT16_MIN;                          \
        } else {                                      \
            /* in range */                            \
        }                                             \
    } while (0)
/* saturate to int16 (background) */
static int16_t sat16(int32_t v) {
    int32_t r = v;
    SAT16_IN(r);
    return (int16_t)r;
}


/* The conversions of every motion step and telemetry frame are the same per element as a
 * job's, with the shift a literal: straight-line code (a whole-byte shift and < 8 bits),
 * folded to a copy where the formats agree, instead of fw_cvs's loops over bits and
 * elements (~300 cycles per element on the PIC18). CV(d, DT, s, SH): d (of type DT,
 * int16 or int32) = s (int16 or int32) * 2^SH, SH > 0 saturating, SH < 0 rounded half up,
 * then saturated to DT: FW_REQ + FW_ARG of fw_fixed.h. */
#define CV_L(SH) ((SH) > 0 ? (uint8_t)(SH) : 0u)        /* left count (0 when unused) */
#define CV_R(SH) ((SH) < 0 ? (uint8_t)(-(SH) - 1) : 0u) /* right count - 1 */
#define CV(d, DT, s, SH)                                                                       \
    do {                                                                                       \
        int32_t v_ = (int32_t)(s);                                                             \
        if ((SH) > 0) {                                                                        \
            if (v_ > (INT32_MAX >> CV_L(SH))) {                                                \
                v_ = INT32_MAX;                                                                \
            } else if (v_ < (-(INT32_MAX >> CV_L(SH)) - 1)) {                                  \
                v_ = INT32_MIN;                                                                \
            } else {                                                                           \
                v_ = (int32_t)(((uint32_t)v_ << (CV_L(SH) % 8u)) << ((CV_L(SH) / 8u) * 8u));   \
            }                                                                                  \
        } else if ((SH) < 0) {                                                                 \
            v_ = FW_ASR32(v_, CV_R(SH));                                                       \
            v_ = (v_ >> 1) + (v_ & 1);                                                         \
        } else {                                                                               \
            /* the formats agree: a copy */                                                    \
        }                                                                                      \
        if (sizeof(DT) == 2u) {                                                                \
            SAT16_IN(v_);                                                                      \
        }                                                                                      \
        (d) = (DT)v_;                                                                          \
    } while (0)
/* the elements of a same-type copy where every shift is 0: a plain copy (F, A: the
 * destination's function and argument, S_i the source's fracs) */
#define CV2(d, DT, s, F, A, S0, S1) \
    do { CV((d)[0], DT, (s)[0], WMR_##F##_##A##_FRAC_0 - (S0)); CV((d)[1], DT, (s)[1], WMR_##F##_##A##_FRAC_1 - (S1)); } while (0)
#define CV3(d, DT, s, F, A, S0, S1, S2) \
    do { CV2(d, DT, s, F, A, S0, S1); CV((d)[2], DT, (s)[2], WMR_##F##_##A##_FRAC_2 - (S2)); } while (0)

/* a background counter: fw_cnt_inc in line (a constant index: one 32-bit increment) */
#define CNT_INC(i) (fw_cnt[i]++)

/* r = round(sat16(v) * MUL / 2^S), half up, 1 <= S <= 30 (|product| < 2^30: the rounding term
 * fits): the speeds (background only; v a variable) */
#define SCALE(r, v, MUL, S)                                   \
    do {                                                      \
        SAT16_IN(v);                                          \
        FW_MUL16_BG(v, (int16_t)(v), MUL);                    \
        (r) = FW_ASR32((v) + ((int32_t)1 << ((S) - 1)), S);   \
    } while (0)

/* the value being converted, also as bytes (little-endian on both targets): whole-byte
 * shifts are byte moves, and the overflow checks look at the top byte only (8-bit work on
 * the PIC18, where a 32-bit shift by one costs ~10 cycles and a variable count is a loop) */
static FW_HOST_TLS union {
    int32_t v;
    uint8_t b[4];
} cv;
#define cv_v cv.v

/* run jobs j .. j + n - 1, given as one byte CVS(j, n) = j << 3 | n (n <= 7: one argument
 * byte to push at each call site instead of two) */
#define CVS(j, n) (uint8_t)((uint8_t)((uint8_t)(j) << 3u) | (uint8_t)(n))
typedef char cv_jobs_fit_5_bits[J_N <= 32 ? 1 : -1];
static void fw_cvs(uint8_t jn) {
    const cv_job_t FW_CODE *p = &cv_job[jn >> 3];
    uint8_t nj;
    const int8_t FW_CODE *shp;
    const uint8_t FW_DATA *s;
    uint8_t FW_DATA *d;
    uint8_t fl;
    uint8_t n;
    uint8_t sign;
    int8_t sh;
    int16_t w;
    for (nj = (uint8_t)(jn & 7u); nj != 0u; nj--) {
        fl = p->fl;
        s = CV_AT(p->src);
        d = CV_AT(p->dst);
        shp = p->sh;
        for (n = (uint8_t)(fl & 7u); n != 0u; n--) {
            /* the element as bytes (both targets little-endian), an int16 sign-extended */
            cv.b[0] = s[0];
            cv.b[1] = s[1];
            if ((fl & 0x80u) != 0u) {
                cv.b[2] = s[2];
                cv.b[3] = s[3];
                s = &s[4];
            } else {
                sign = ((s[1] & 0x80u) != 0u) ? 0xFFu : 0u;
                cv.b[2] = sign;
                cv.b[3] = sign;
                s = &s[2];
            }
            sh = *shp;
            shp++;
            if (sh < 0) { /* v / 2^-sh, rounded half up: w = v >> (-sh - 1); (w >> 1) + (w & 1) */
                sh = (int8_t)(-1 - sh);
                sign = ((cv.b[3] & 0x80u) != 0u) ? 0xFFu : 0u;
                for (; sh >= 8; sh -= 8) { /* arithmetic >> 8 as byte moves */
                    cv.b[0] = cv.b[1];
                    cv.b[1] = cv.b[2];
                    cv.b[2] = cv.b[3];
                    cv.b[3] = sign;
                }
                for (; sh > 0; sh--) {
                    cv_v >>= 1;
                }
                if ((cv.b[0] & 1u) != 0u) {
                    cv_v >>= 1;
                    cv_v++;
                } else {
                    cv_v >>= 1;
                }
            } else {
                for (; sh >= 8; sh -= 8) { /* << 8 fits iff bits 31..23 are all equal */
                    if (cv.b[3] != (((cv.b[2] & 0x80u) != 0u) ? 0xFFu : 0u)) {
                        break;
                    }
                    cv.b[3] = cv.b[2];
                    cv.b[2] = cv.b[1];
                    cv.b[1] = cv.b[0];
                    cv.b[0] = 0;
                }
                for (; sh > 0; sh--) {
                    if (((uint8_t)(cv.b[3] ^ (uint8_t)(cv.b[3] << 1)) & 0x80u) != 0u) {
                        break; /* bit 31 != bit 30 */
                    }
                    cv_v = (int32_t)((uint32_t)cv_v << 1);
                }
                if (sh != 0) { /* overflow: saturate */
                    if ((cv.b[3] & 0x80u) != 0u) {
                        cv_v = INT32_MIN;
                    } else {
                        cv_v = INT32_MAX;
                    }
                }
            }
            if ((fl & 0x40u) != 0u) {
                d[0] = cv.b[0];
                d[1] = cv.b[1];
                d[2] = cv.b[2];
                d[3] = cv.b[3];
                d = &d[4];
            } else {
                w = sat16(cv_v);
                d[0] = (uint8_t)(uint16_t)w;
                d[1] = (uint8_t)((uint16_t)w >> 8);
                d = &d[2];
            }
        }
        p++;
    }
}

/* ------------------------------------------------------------------ init */

/* the gains the link accepts: [min, min + span] (manifest ranges, Q16, fw_config.h) */
static const uint32_t FW_CODE gain_span[10] = FW_GAIN_SPANS;
#if FW_GAIN_MIN_ZERO
#define GAIN_MIN(k) 0u
#else
static const int32_t FW_CODE gain_min[10] = FW_GAIN_MINS;
#define GAIN_MIN(k) (uint32_t)gain_min[k]
#endif

static void zero(uint8_t FW_DATA *b, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++) {
        b[i] = 0;
    }
}

void fw_init(void) {
    zero((uint8_t FW_DATA *)&fw, (uint8_t)sizeof(fw));
    zero((uint8_t FW_DATA *)&fw_law, (uint8_t)sizeof(fw_law));
#ifdef FW_HOST
    zero((uint8_t FW_DATA *)&fw_link, (uint8_t)sizeof(fw_link));
#endif
    zero((uint8_t FW_DATA *)fw_cnt, (uint8_t)sizeof(fw_cnt));
    fw_parser_init(FW_DIR_CMD);
    /* default gains ([gains] of the robot file), already in the laws' formats */
#if FW_LAW_LYAPUNOV
    FW_LYAP_KP_INIT_STORE(fw_law.ly_kp);
    FW_LYAP_KD_INIT_STORE(fw_law.ly_kd);
#endif
#if FW_LAW_COMPUTED_TORQUE
    FW_CT_KP_INIT_STORE(fw_law.ct_kp);
    FW_CT_KD_INIT_STORE(fw_law.ct_kd);
#endif
    fw.link_age = FW_LINK_TIMEOUT_TICKS; /* no command yet: motors stay off */
    fw_al_rx_init(&fw.al_rx, FW_AL_REP, FW_AL_REP | 1u);
}

/* ------------------------------------------------------------------ timer interrupt */

/* the tick at motion_hz: PC-link watchdog, then the release of the motion loop */
void fw_tick_isr(void) {
    /* FW_LINK_TIMEOUT_TICKS motion periods without a valid command -> motors off (the next
     * requests to the axes say so; the axes' own watchdogs act if the requests stop) */
    if (fw.link_kick != 0u) {
        fw.link_kick = 0;
        fw.link_age = 0;
    } else if (fw.link_age < FW_LINK_TIMEOUT_TICKS) {
        fw.link_age++;
    } else {
        /* the age saturates at the timeout */
    }
    if ((fw.link_age >= FW_LINK_TIMEOUT_TICKS) && (fw.motors_on != 0u)) {
        fw.motors_on = 0;
        fw.timed_out = 1;
        fw_cnt[FW_CNT_LINK_TIMEOUTS]++; /* not fw_cnt_inc: that one is the background's */
    }
    fw.release++;
    FW_TRACE(FW_EV_RELEASE);
}

/* ------------------------------------------------------------------ motion loop */

/* wheel k (a constant): counts -> speed window and dtheta = (d * MUL) >> SHR in the
 * odometry's format, with the rounding residual carried over so that the sum of the
 * increments tracks the counts exactly. K: the wheel whose scale is used. Fixed addresses
 * throughout (sdcc: no pointer arithmetic), h the window's row of this step. */
#define WHEEL(k, K)                                                                         \
    do {                                                                                    \
        d = (int16_t)(uint16_t)(fw.enc_snap[k] - fw.whl[k].enc_prev); /* mod 2^16: wrap is harmless */ \
        fw.whl[k].enc_prev = fw.enc_snap[k];                                                \
        fw.whl[k].vel_sum += (int32_t)d - h[k];                                             \
        h[k] = d;                                                                           \
        FW_MUL16_BG(acc, d, FW_K_DTHETA_MUL_##K);                                           \
        acc += fw.whl[k].dth_res;                                                           \
        fw.whl[k].dth_res = acc & (((int32_t)1 << FW_K_DTHETA_SHR_##K) - 1); /* acc - (acc >> s) 2^s */ \
        acc = FW_ASR32(acc, FW_K_DTHETA_SHR_##K);                                           \
        if (FW_ODOMETRY_DTHETA_BITS == 16) {                                                \
            SAT16_IN(acc);                                                                  \
        }                                                                                   \
        fw_law.step.odo.dth[k] = (fw_odometry_dtheta_t)acc;                                 \
    } while (0)

/* The motion step in three functions, so that the one calling the law has next to no
 * registers of its own to save: sdcc's pic16 prologue pushes every pseudo-register a
 * function uses, and the law's call chain is the deepest use of the software stack. */
static FW_HOST_TLS uint8_t ms_rel; /* the release being served */

/* the request to both axes (one frame on the bus): the bridge mode (in TA) and each wheel's
 * i_ref, built in place at fixed offsets as fw_al_req_encode builds it (fw_alink.h; the fuzz test
 * checks that encoder against an independent one, the host tests this one through the
 * axes' decoding): no call, no copy of the request */
typedef char ms_req_layout[FW_AL_REQ_FRAME == 11u && FW_AL_HDR == 3u && FW_AL_REQ_PAYLOAD == 4u ? 1 : -1];
static void ms_request(void) {
    uint32_t c;
    fw.al_seq++;
    fw.al_tx[0] = FW_AL_SYNC;
    fw.al_tx[1] = fw.motors_on ? (uint8_t)(FW_AL_REQ | FW_AL_MODE_ON) : (uint8_t)(FW_AL_REQ | FW_AL_MODE_OFF);
    fw.al_tx[2] = fw.al_seq;
    fw.al_tx[3] = (uint8_t)(uint16_t)fw.io.i_ref[0];
    fw.al_tx[4] = (uint8_t)((uint16_t)fw.io.i_ref[0] >> 8);
    fw.al_tx[5] = (uint8_t)(uint16_t)fw.io.i_ref[1];
    fw.al_tx[6] = (uint8_t)((uint16_t)fw.io.i_ref[1] >> 8);
    c = fw_crc32(&fw.al_tx[1], (uint8_t)(FW_AL_HDR - 1u + FW_AL_REQ_PAYLOAD));
    fw.al_tx[7] = (uint8_t)c; /* shifts by whole bytes: byte moves on the PIC18 */
    fw.al_tx[8] = (uint8_t)(c >> 8);
    fw.al_tx[9] = (uint8_t)(c >> 16);
    fw.al_tx[10] = (uint8_t)(c >> 24);
    if (hal_al_write(fw.al_tx, (uint8_t)sizeof(fw.al_tx)) == 0u) {
        CNT_INC(FW_CNT_AXIS_TX_DROPPED);
    }
    fw.al_sent = 1;
}

/* encoders -> speed window, dtheta, odometry, speeds */
static void ms_sense(void) {
    int16_t d;
    int16_t FW_DATA *h;
    int32_t acc;

    /* the replies to the last requests: an axis that did not answer is counted; its
     * encoder holds its last value (the counts are absolute: none are lost) */
    if (fw.al_sent != 0u) {
        /* no reply: nothing of that axis is known now, so TELEMETRY reports its bridge
         * off (its watchdog switches it off after two periods without a request) */
        if (fw.al_fresh[0] == 0u) {
            CNT_INC(FW_CNT_AXIS_TIMEOUTS_R);
            fw.al_flags[0] = 0u;
        }
        if (fw.al_fresh[1] == 0u) {
            CNT_INC(FW_CNT_AXIS_TIMEOUTS_L);
            fw.al_flags[1] = 0u;
        }
    }
    fw.al_fresh[0] = 0;
    fw.al_fresh[1] = 0;
    /* this period's requests first (the current reference of the last step), so that the
     * replies come back while this step computes: the bus is busy 0.6 ms of the period */
    ms_request();
    /* the encoders latched at this release: fw.enc_snap (the replies change it only in
     * fw_axis_link_poll, not during the step) */
    if (fw.have_enc == 0u) {
        fw.have_enc = 1;
        fw.whl[0].enc_prev = fw.enc_snap[0];
        fw.whl[1].enc_prev = fw.enc_snap[1];
    }
    h = fw.vel_hist[fw.vel_pos];
    WHEEL(0u, 0);
    WHEEL(1u, 1);
    fw.vel_pos = (uint8_t)((fw.vel_pos + 1u) & ((uint8_t)FW_VEL_WINDOW - 1u));

    /* pose: odometry over this period (eq. 10 integrated by the generated code) */
    wmr_odometry(fw.q, fw_law.step.odo.dth, fw_law.step.odo.qn);
    CV3(fw.q, fw_odometry_q_t, fw_law.step.odo.qn, ODOMETRY, Q, WMR_ODOMETRY_Q_NEXT_FRAC_0,
        WMR_ODOMETRY_Q_NEXT_FRAC_1, WMR_ODOMETRY_Q_NEXT_FRAC_2);

    /* speeds: eta = [[a, a], [b, -b]] (wR, wL) (eq. 12 inverted, contract.json's
     * eta_from_wheels; a, b in the scales), over the window */
    acc = fw.whl[0].vel_sum + fw.whl[1].vel_sum;
    SCALE(fw.eta_q16[0], acc, FW_K_ETA1_MUL, FW_K_ETA1_SHR);
    acc = fw.whl[0].vel_sum - fw.whl[1].vel_sum;
    SCALE(fw.eta_q16[1], acc, FW_K_ETA2_MUL, FW_K_ETA2_SHR);
}

#if FW_LAW_FRONT
/* SET_MODE 3, computed torque on the front point: the robot seen driving backwards,
 * x' = (x, y, phi + pi, -eta1, eta2) (pyruntime/twins.py mirror_state), is again a solution
 * of the dynamics when d = 0, and its caster pivot is the point l3 ahead of the real axle;
 * the generated law on x' gives the mirrored robot's torques, the real ones swapped and
 * negated (unmirror_tau). phi + pi is wrapped by -2 pi into the law's range (the law uses
 * phi through sin and cos only). */
#if WMR_TORQUE_TO_CURRENT_TAU_FRAC_0 != WMR_TORQUE_TO_CURRENT_TAU_FRAC_1
#error "the front point swaps the wheels' torques: both need one format"
#endif
#if FW_COMPUTED_TORQUE_X_BITS != 32
#error "the front point adds pi to computed_torque's x[2] in int32"
#endif
#define NEG_SAT(T, v) ((T)(((v) == FW_TORQUE_TO_CURRENT_TAU_LO) ? FW_TORQUE_TO_CURRENT_TAU_HI : -(v)))
static void ms_mirror(void) {
    int32_t FW_DATA *x = (int32_t FW_DATA *)fw_law.step.ct.x;
    x[2] += FW_CT_X_PI;
    if (x[2] > FW_CT_X_PI) {
        x[2] -= 2 * FW_CT_X_PI;
    }
    x[3] = (x[3] == INT32_MIN) ? INT32_MAX : -x[3];
}
static void ms_unmirror(void) {
    fw_torque_to_current_tau_t t = fw_law.tau_c[0];
    fw_law.tau_c[0] = NEG_SAT(fw_torque_to_current_tau_t, fw_law.tau_c[1]);
    fw_law.tau_c[1] = NEG_SAT(fw_torque_to_current_tau_t, t);
}
#endif

/* the selected law -> tau_c (0 when idle) */
static void ms_law(void) {
#if FW_LAW_LYAPUNOV
    if (fw.mode == FW_MODE_LYAPUNOV) {
        CV3(fw_law.step.ly.x, fw_lyapunov_x_t, fw.q, LYAPUNOV, X, WMR_ODOMETRY_Q_FRAC_0,
            WMR_ODOMETRY_Q_FRAC_1, WMR_ODOMETRY_Q_FRAC_2);
        CV(fw_law.step.ly.x[3], fw_lyapunov_x_t, fw.eta_q16[0], WMR_LYAPUNOV_X_FRAC_3 - Q16);
        CV(fw_law.step.ly.x[4], fw_lyapunov_x_t, fw.eta_q16[1], WMR_LYAPUNOV_X_FRAC_4 - Q16);
        wmr_lyapunov(fw_law.step.ly.x, fw_law.ly_qd, fw_law.ly_kp, fw_law.ly_kd, fw_law.step.ly.tau);
        CV2(fw_law.tau_c, fw_torque_to_current_tau_t, fw_law.step.ly.tau, TORQUE_TO_CURRENT, TAU,
            WMR_LYAPUNOV_TAU_FRAC_0, WMR_LYAPUNOV_TAU_FRAC_1);
    } else
#endif
#if FW_LAW_COMPUTED_TORQUE
    if ((fw.mode == FW_MODE_COMPUTED_TORQUE) || (fw.mode == FW_MODE_FRONT)) {
        CV3(fw_law.step.ct.x, fw_computed_torque_x_t, fw.q, COMPUTED_TORQUE, X, WMR_ODOMETRY_Q_FRAC_0,
            WMR_ODOMETRY_Q_FRAC_1, WMR_ODOMETRY_Q_FRAC_2);
        CV(fw_law.step.ct.x[3], fw_computed_torque_x_t, fw.eta_q16[0], WMR_COMPUTED_TORQUE_X_FRAC_3 - Q16);
        CV(fw_law.step.ct.x[4], fw_computed_torque_x_t, fw.eta_q16[1], WMR_COMPUTED_TORQUE_X_FRAC_4 - Q16);
#if FW_LAW_FRONT
        if (fw.mode == FW_MODE_FRONT) {
            ms_mirror();
        }
#endif
        wmr_computed_torque(fw_law.step.ct.x, fw_law.ct_pd, fw_law.ct_pv, fw_law.ct_pa, fw_law.ct_kp,
                            fw_law.ct_kd, fw_law.step.ct.tau);
        CV2(fw_law.tau_c, fw_torque_to_current_tau_t, fw_law.step.ct.tau, TORQUE_TO_CURRENT, TAU,
            WMR_COMPUTED_TORQUE_TAU_FRAC_0, WMR_COMPUTED_TORQUE_TAU_FRAC_1);
#if FW_LAW_FRONT
        if (fw.mode == FW_MODE_FRONT) {
            ms_unmirror();
        }
#endif
    } else
#endif
    {
        fw_law.tau_c[0] = 0;
        fw_law.tau_c[1] = 0;
    }
}

/* torque -> current reference (sent to the axes with the next step's requests); step accounting */
static void ms_publish(void) {
    wmr_torque_to_current(fw_law.tau_c, fw_law.ir);
    CV2(fw_law.ic, fw_current_loop_i_ref_t, fw_law.ir, CURRENT_LOOP, I_REF,
        WMR_TORQUE_TO_CURRENT_I_REF_FRAC_0, WMR_TORQUE_TO_CURRENT_I_REF_FRAC_1);

    FW_BUSY(); /* host: the simulated timer may preempt here to model the step's run time */
    fw.io.i_ref[0] = fw_law.ic[0]; /* sent at the start of the next step */
    fw.io.i_ref[1] = fw_law.ic[1];
    fw.tick++;
    fw.done = ms_rel;
    FW_TRACE(FW_EV_MOTION_END);
    if (fw.release != ms_rel) { /* the next release came before we finished */
        CNT_INC(FW_CNT_MOTION_LATE);
        fw.late_flag = 1;
    }
}

void fw_motion_step(void) {
    uint8_t gap;
    ms_rel = fw.release;
    gap = (uint8_t)(ms_rel - fw.done);
    if (gap != 0u) {
        gap--;
        while (gap != 0u) { /* releases never served */
            CNT_INC(FW_CNT_MOTION_SKIPPED);
            gap--;
        }
        FW_TRACE(FW_EV_MOTION_START);
        ms_sense();
        ms_law();
        ms_publish();
    }
}

/* ------------------------------------------------------------------ link */

/* fw_tx holds a frame while it goes out (PIC: sent in place): 1 if it cannot be reused */
static uint8_t tx_busy(void) {
    uint8_t busy = hal_uart_tx_busy();
    if (busy != 0u) {
        fw_cnt_inc(FW_CNT_TX_DROPPED);
    }
    return busy;
}

/* the payload is in fw_tx */
static void send_frame(uint8_t id, uint8_t seq) {
    if (hal_uart_write(fw_tx.b, fw_tx_finish(id, seq)) == 0u) {
        fw_cnt_inc(FW_CNT_TX_DROPPED);
    }
}

void fw_status(void) {
    fw_copy((uint8_t FW_DATA *)&fw_tx.s.status, (const uint8_t FW_DATA *)fw_cnt, 4u * FW_CNT_CURRENT_OVERRUN);
    hal_irq_disable(); /* the ISR's counters */
    fw_copy((uint8_t FW_DATA *)&fw_tx.s.status.current_overrun,
            (const uint8_t FW_DATA *)&fw_cnt[FW_CNT_CURRENT_OVERRUN], 8u);
    hal_irq_enable();
    fw_copy((uint8_t FW_DATA *)&fw_tx.s.status.axis_timeouts_r,
            (const uint8_t FW_DATA *)&fw_cnt[FW_CNT_AXIS_TIMEOUTS_R], (uint8_t)(4u * ((uint8_t)FW_N_COUNTERS - FW_CNT_AXIS_TIMEOUTS_R)));
    fw_tx.s.status.rx_overflow += hal_uart_rx_overflows();
    /* from the axes' replies: their current-loop overruns and link errors (mod 2^16 each) */
    fw_tx.s.status.current_overrun += (fw_counter_t)fw.al_overruns[0] + fw.al_overruns[1];
    fw_tx.s.status.axis_rx_bad += fw.al_rx.bad;
    fw_tx.s.status.axis_link_bad_r = fw.al_link_bad[0];
    fw_tx.s.status.axis_link_bad_l = fw.al_link_bad[1];
}

#if defined(__SDCC)
#define AL_READ(d, n) hal_al_read(d, n)
#else
/* host: its HAL reads one byte at a time */
static uint8_t al_read(uint8_t FW_DATA *d, uint8_t n) {
    uint8_t k = 0;
    uint16_t c = (n != 0u) ? hal_al_getc() : 0u;
    while (c != 0u) {
        d[k] = (uint8_t)c;
        k++;
        c = (k < n) ? hal_al_getc() : 0u;
    }
    return k;
}
#define AL_READ(d, n) al_read(d, n)
#endif

/* the reply in B (a valid frame: TA at B[1], SEQ at B[2]) -> the axis's state, if it
 * answers the latest request (axis_stale otherwise) */
#define AL_GET16(B, i) ((uint16_t)((uint16_t)(B)[i] | (uint16_t)((uint16_t)(B)[(i) + 1u] << 8)))
#define AL_TAKE(k, B)                                      \
    do {                                                   \
        fw.al_flags[k] = (B)[3];                           \
        fw.enc_snap[k] = AL_GET16(B, 4u);                  \
        fw.io.i_meas[k] = (int16_t)AL_GET16(B, 6u);        \
        fw.io.duty[k] = (int16_t)AL_GET16(B, 8u);          \
        fw.al_overruns[k] = AL_GET16(B, 10u);              \
        fw.al_link_bad[k] = AL_GET16(B, 12u);              \
        fw.al_fresh[k] = 1;                                \
    } while (0)
typedef char al_rep_layout[FW_AL_REP_FRAME == 18u && FW_AL_HDR == 3u ? 1 : -1];
static void al_reply_rx(void) {
    if (fw.al_rx.buf[2] != fw.al_seq) { /* a late reply to an older request */
        CNT_INC(FW_CNT_AXIS_STALE);
    } else if ((fw.al_rx.buf[1] & 1u) != 0u) {
        AL_TAKE(1u, fw.al_rx.buf);
    } else {
        AL_TAKE(0u, fw.al_rx.buf);
    }
}

#if defined(__SDCC_pic16)
/* a reply checked in place in the ring: its bytes 1 .. 13 (TA, SEQ, payload) copied over
 * al_rep (the frame's layout: sdcc packs structs, both little-endian) by al_rep_copy
 * (assembly: 13 MOVFF POSTINC0, 26 cycles), then taken field by field at fixed addresses
 * (sdcc's code for the same reads through a pointer cost ~300 cycles a reply) */
static struct {
    uint8_t ta;
    uint8_t seq;
    uint8_t flags;
    uint16_t enc;
    int16_t i_meas;
    int16_t duty;
    uint16_t overruns;
    uint16_t link_bad;
} al_rep;
typedef char al_rep_packed[sizeof(al_rep) == 13u ? 1 : -1];
static const uint8_t FW_DATA *al_rep_src;
#pragma save
#pragma disable_warning 85
#define AL__CP(i) "\tMOVFF\t0xFEE, _al_rep+" #i "\n"
static void al_rep_copy(void) __naked {
    __asm__("\tMOVFF\t_al_rep_src, 0xFE9\n\tMOVFF\t_al_rep_src+1, 0xFEA\n"
            AL__CP(0) AL__CP(1) AL__CP(2) AL__CP(3) AL__CP(4) AL__CP(5) AL__CP(6)
            AL__CP(7) AL__CP(8) AL__CP(9) AL__CP(10) AL__CP(11) AL__CP(12) "\tRETURN\n");
}
#pragma restore
#define AL_TAKE_REP(k)                       \
    do {                                     \
        fw.al_flags[k] = al_rep.flags;       \
        fw.enc_snap[k] = al_rep.enc;         \
        fw.io.i_meas[k] = al_rep.i_meas;     \
        fw.io.duty[k] = al_rep.duty;         \
        fw.al_overruns[k] = al_rep.overruns; \
        fw.al_link_bad[k] = al_rep.link_bad; \
        fw.al_fresh[k] = 1;                  \
    } while (0)
static void al_reply_ring(const uint8_t FW_DATA *b) {
    al_rep_src = &b[1];
    al_rep_copy();
    if (al_rep.seq != fw.al_seq) {
        CNT_INC(FW_CNT_AXIS_STALE);
    } else if ((al_rep.ta & 1u) != 0u) {
        AL_TAKE_REP(1u);
    } else {
        AL_TAKE_REP(0u);
    }
}
#endif

/* the axes' replies to the latest request: encoder, current, duty, bridge, counters. The
 * receiver takes the ring's bytes in runs up to its next decision (a sync byte, a TA, a
 * complete candidate: FW_AL_ROOM), and fw_al_poll looks only then: the same result as
 * pushing and polling byte by byte, at a fraction of the cycles (36 bytes per period).
 * PIC: while the receiver holds nothing, a reply whole and in one piece at the ring's tail
 * is checked and decoded in place, without a copy (the frame the receiver would accept
 * first: a candidate at its first byte, complete), and fewer bytes than a reply wait in
 * the ring (the receiver has no timeout: the bytes are decided in the same order). */
void fw_axis_link_poll(void) {
    uint8_t room;
    uint8_t got;
#if defined(__SDCC_pic16)
    uint8_t t;
    uint8_t u;
    const uint8_t FW_DATA *b;
#endif
    for (;;) {
#if defined(__SDCC_pic16)
        if (fw.al_rx.n == fw.al_rx.cons) { /* empty once the last frame is dropped */
            fw.al_rx.n = 0;
            fw.al_rx.cons = 0;
            t = al_tail;
            u = (uint8_t)((uint8_t)(al_head - t) & AL_MASK);
            if (u < FW_AL_REP_FRAME) {
                return;
            }
            if (t <= (uint8_t)((AL_MASK + 1u) - FW_AL_REP_FRAME)) {
                b = &al_buf[t];
                if ((b[0] == FW_AL_SYNC) && ((uint8_t)(b[1] & 0xFEu) == FW_AL_REP) &&
                    (fw_crc32(&b[1], (uint8_t)(FW_AL_REP_FRAME - 1u)) == FW_AL_CRC_RESIDUE)) {
                    al_reply_ring(b);
                    al_tail = (uint8_t)((uint8_t)(t + FW_AL_REP_FRAME) & AL_MASK);
                    continue;
                }
            }
        }
#endif
        room = FW_AL_ROOM(fw.al_rx);
        got = AL_READ(FW_AL_END(fw.al_rx), room);
        fw.al_rx.n = (uint8_t)(fw.al_rx.n + got);
        if (got != room) {
            return; /* the ring ran empty before the next decision */
        }
        while (fw_al_poll(&fw.al_rx) != 0u) {
            al_reply_rx();
        }
    }
}

static void send_telemetry(void) {
    uint8_t f;
    fw_copy((uint8_t FW_DATA *)&fw_law.step.snap, (const uint8_t FW_DATA *)&fw.io, (uint8_t)sizeof(fw_io_t));
    hal_irq_disable();
    f = (fw.motors_on != 0u) ? FW_FLAG_MOTORS_ON : 0u;
    if (fw.timed_out != 0u) {
        f |= FW_FLAG_LINK_TIMEOUT;
    }
    hal_irq_enable();
    if (fw.late_flag != 0u) {
        f |= FW_FLAG_MOTION_LATE;
    }
    if ((fw.al_flags[0] & FW_AL_BRIDGE_ON) != 0u) {
        f |= FW_FLAG_BRIDGE_R;
    }
    if ((fw.al_flags[1] & FW_AL_BRIDGE_ON) != 0u) {
        f |= FW_FLAG_BRIDGE_L;
    }
    fw.late_flag = 0;
    if (tx_busy() != 0u) {
        return;
    }
    fw_tx.t.tlm.tick = fw.tick;
    fw_tx.t.tlm.mode = fw.mode;
    fw_tx.t.tlm.flags = f;
    fw_tx.t.tlm.last_seq = fw.last_seq;
    fw_tx.t.tlm.reserved = 0;
    /* -> Q16 (duty stays Q15) */
    CV(fw_tx.t.tlm.q[0], int32_t, fw.q[0], Q16 - WMR_ODOMETRY_Q_FRAC_0);
    CV(fw_tx.t.tlm.q[1], int32_t, fw.q[1], Q16 - WMR_ODOMETRY_Q_FRAC_1);
    CV(fw_tx.t.tlm.q[2], int32_t, fw.q[2], Q16 - WMR_ODOMETRY_Q_FRAC_2);
    fw_tx.t.tlm.eta[0] = fw.eta_q16[0];
    fw_tx.t.tlm.eta[1] = fw.eta_q16[1];
    CV(fw_tx.t.tlm.i_meas[0], int32_t, fw_law.step.snap.i_meas[0], Q16 - WMR_CURRENT_LOOP_I_MEAS_FRAC_0);
    CV(fw_tx.t.tlm.i_meas[1], int32_t, fw_law.step.snap.i_meas[1], Q16 - WMR_CURRENT_LOOP_I_MEAS_FRAC_1);
    CV(fw_tx.t.tlm.i_ref[0], int32_t, fw_law.step.snap.i_ref[0], Q16 - WMR_CURRENT_LOOP_I_REF_FRAC_0);
    CV(fw_tx.t.tlm.i_ref[1], int32_t, fw_law.step.snap.i_ref[1], Q16 - WMR_CURRENT_LOOP_I_REF_FRAC_1);
    fw_tx.t.tlm.duty[0] = fw_law.step.snap.duty[0];
    fw_tx.t.tlm.duty[1] = fw_law.step.snap.duty[1];
    send_frame(FW_MSG_TELEMETRY, (uint8_t)fw.tick);
}

/* jobs of the commands 0x02..0x06: CVS(first, count) */
#define CMD(j, n) CVS(j, n)
#if FW_LAW_LYAPUNOV
#define CMD_LY(j, n) CMD(j, n)
#else
#define CMD_LY(j, n) 0u
#endif
#if FW_LAW_COMPUTED_TORQUE
#define CMD_CT(j, n) CMD(j, n)
#else
#define CMD_CT(j, n) 0u
#endif
static const uint8_t FW_CODE cmd_jobs[5] = {
    CMD_LY(J_LY_QD, 1), CMD_CT(J_CT_PD, 3), CMD_LY(J_LY_KP, 2), CMD_CT(J_CT_KP, 2), CMD(J_POSE, 1)};

static void handle(void) {
    uint8_t id = fw_rx.u.buf[2];
    FW_ON_MSG();
    fw.link_kick = 1; /* any valid command feeds the watchdog */
    fw.last_seq = fw_rx.u.buf[3];
    if (id == FW_MSG_SET_MODE) {
        hal_irq_disable();
        fw.mode = fw_rx.u.f.cmd.mode;
        fw.link_age = 0;
        fw.timed_out = 0;
        fw.motors_on = (fw_rx.u.f.cmd.mode != FW_MODE_IDLE) ? 1u : 0u;
        hal_irq_enable();
    } else if (id == FW_MSG_GET_STATUS) {
        if (tx_busy() == 0u) {
            fw_status();
            send_frame(FW_MSG_STATUS, fw_rx.u.buf[3]); /* same SEQ */
        }
#if FW_LAW_COMPUTED_TORQUE
    } else if (id == FW_MSG_CT_SETPOINT) { /* every 20 ms or so: straight-line (CV), not jobs */
        CV2(fw_law.ct_pd, fw_computed_torque_p_d_t, fw_rx.u.f.cmd.ct_sp.p_d, COMPUTED_TORQUE, P_D, Q16, Q16);
        CV2(fw_law.ct_pv, fw_computed_torque_p_d_dot_t, fw_rx.u.f.cmd.ct_sp.p_d_dot, COMPUTED_TORQUE, P_D_DOT, Q16, Q16);
        CV2(fw_law.ct_pa, fw_computed_torque_p_d_ddot_t, fw_rx.u.f.cmd.ct_sp.p_d_ddot, COMPUTED_TORQUE, P_D_DDOT, Q16,
            Q16);
#endif
    } else if (id <= FW_MSG_SET_POSE) { /* setpoints, gains, pose: into their formats */
        id = cmd_jobs[(uint8_t)(id - FW_MSG_LYAP_SETPOINT)];
        fw_cvs(id);
    } else {
        /* HEARTBEAT: nothing else */
    }
}

/* 1 if a gain i < n of the message is outside [min, min + span] of gain k + i (one modular
 * compare: v - min <= span in uint32) */
static uint8_t out_of_range(uint8_t k, uint8_t n) {
    uint8_t i;
    uint8_t j;
    uint8_t out = 0;
    for (i = 0; i < n; i++) {
        j = (uint8_t)(k + i);
        if (((uint32_t)fw_rx.u.f.cmd.i32[i] - GAIN_MIN(j)) > gain_span[j]) {
            out = 1;
        }
    }
    return out;
}

/* 1 if the message asks for something the generated code cannot do (gains outside its
 * range, a law that is not linked) */
static uint8_t rejected(void) {
    uint8_t id = fw_rx.u.buf[2];
    if (id == FW_MSG_SET_MODE) {
#if !FW_LAW_LYAPUNOV
        if (fw_rx.u.f.cmd.mode == FW_MODE_LYAPUNOV) {
            return 1;
        }
#endif
#if !FW_LAW_COMPUTED_TORQUE
        if (fw_rx.u.f.cmd.mode == FW_MODE_COMPUTED_TORQUE) {
            return 1;
        }
#endif
#if !FW_LAW_FRONT
        if (fw_rx.u.f.cmd.mode == FW_MODE_FRONT) {
            return 1; /* d != 0 or no computed torque */
        }
#endif
        return 0;
    }
    if (id == FW_MSG_LYAP_GAINS) {
        return out_of_range(0, 6);
    }
    if (id == FW_MSG_CT_GAINS) {
        return out_of_range(6, 4);
    }
    return 0;
}

static void deliver(void) {
    uint8_t bad = fw_frame_check();
    if (bad == 0u) {
        bad = rejected();
    }
    if (bad != 0u) {
        fw_cnt_inc(FW_CNT_RX_BAD_MSG);
    } else {
        handle();
    }
}

void fw_link_poll(uint8_t budget) {
    uint8_t left = budget;
    uint16_t c;
    while (left != 0u) {
        c = hal_uart_getc();
        if (c == 0u) {
            break; /* nothing more received */
        }
        left--;
        fw.rx_quiet = 0;
        fw_parser_push((uint8_t)c);
        while (fw_parser_poll(0) != 0u) {
            deliver();
        }
    }
}

void fw_link_idle(void) {
    while (fw_parser_poll(1) != 0u) {
        deliver();
    }
}

/* ------------------------------------------------------------------ background */

void fw_background(void) {
    fw_axis_link_poll();
    if (fw.release != fw.done) {
        fw_motion_step();
        fw.telem_cnt++;
        if (fw.telem_cnt >= (uint8_t)FW_TELEM_DIV) {
            fw.telem_cnt = 0;
            send_telemetry();
        }
        /* a line quiet for FW_RX_GAP motion periods ends any frame in progress */
        if (fw.rx_quiet < FW_RX_GAP) {
            fw.rx_quiet++;
        } else if (fw_rx.n != 0u) {
            fw_link_idle();
        } else {
            /* quiet, nothing pending */
        }
    }
    if ((fw.motors_on == 0u) && (fw.mode != FW_MODE_IDLE)) {
        fw.mode = FW_MODE_IDLE; /* watchdog fired */
    }
    fw_link_poll(FW_LINK_BUDGET);
}
