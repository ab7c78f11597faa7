/* fw_app.c: scheduler, motion loop, current loop and link of the PIC18F4431 firmware.
 * Pure C99 on top of hal.h and the generated laws; builds for the PIC (sdcc) and the
 * host (gcc). See fw_app.h for the timing and README.md for the protocol. */
#include "fw_app.h"
#include "fw_fixed.h"
#include "hal.h"

#ifdef FW_HOST
void fw_host_trace(uint8_t ev);
void fw_host_busy(void);
void fw_host_on_msg(const fw_msg_t *m);
#define FW_TRACE(ev) fw_host_trace(ev)
#define FW_BUSY() fw_host_busy()
#define FW_ON_MSG(m) fw_host_on_msg(m)
#else
#define FW_TRACE(ev) ((void)0)
#define FW_BUSY() ((void)0)
#define FW_ON_MSG(m) ((void)0)
#endif

fw_state_t fw;
fw_link_t fw_link;

/* motion laws linked into this image (make FW_LAWS=..., see README.md): the 18F4431's
 * 16 KB of ROM cannot hold every generated law. SET_MODE of a law that is not linked is
 * rejected (counted in rx_bad_msg) and the mode stays as it was. */
#ifndef FW_LAW_LYAPUNOV
#define FW_LAW_LYAPUNOV 1
#endif
#ifndef FW_LAW_COMPUTED_TORQUE
#define FW_LAW_COMPUTED_TORQUE 1
#endif

/* value v with SRC frac bits -> element i of argument A of generated function F */
#define TO_ARG(f, F, a, A, i, v, SRC) \
    FW_ARG(fw_##f##_##a##_t, FW_##F##_##A##_LO, FW_##F##_##A##_HI, FW_REQ((v), (SRC), WMR_##F##_##A##_FRAC_##i))
#define Q16 FW_WIRE_FRAC

static const int32_t lyap_kp0[3] = FW_LYAP_KP_INIT, lyap_kd0[3] = FW_LYAP_KD_INIT;
static const int32_t ct_kp0[2] = FW_CT_KP_INIT, ct_kd0[2] = FW_CT_KD_INIT;

void fw_init(void) {
    uint8_t *b = (uint8_t *)&fw;
    uint16_t i;
    for (i = 0; i < (uint16_t)sizeof(fw); i++) b[i] = 0;
    b = (uint8_t *)&fw_link;
    for (i = 0; i < (uint16_t)sizeof(fw_link); i++) b[i] = 0;
    fw_parser_init(&fw_link.rx, FW_DIR_CMD);
    for (i = 0; i < 3; i++) {
        fw.lyap_kp[i] = lyap_kp0[i];
        fw.lyap_kd[i] = lyap_kd0[i];
    }
    for (i = 0; i < 2; i++) {
        fw.ct_kp[i] = ct_kp0[i];
        fw.ct_kd[i] = ct_kd0[i];
    }
    fw.link_age = FW_LINK_TIMEOUT_TICKS; /* no command yet: motors stay off */
}

/* ------------------------------------------------------------------ timer interrupt */

void fw_tick_isr(void) {
    uint16_t adc[2];
    fw_current_loop_duty_t du[2];
    fw_current_loop_integ_next_t in[2];

    FW_TRACE(FW_EV_CURRENT);
    hal_adc_read(adc);
    fw.i_meas[0] = FW_ARG(fw_current_loop_i_meas_t, FW_CURRENT_LOOP_I_MEAS_LO, FW_CURRENT_LOOP_I_MEAS_HI,
                          fw_scale((int32_t)adc[0] - FW_ADC_ZERO, FW_K_ADC_MUL_0, FW_K_ADC_SHR_0));
    fw.i_meas[1] = FW_ARG(fw_current_loop_i_meas_t, FW_CURRENT_LOOP_I_MEAS_LO, FW_CURRENT_LOOP_I_MEAS_HI,
                          fw_scale((int32_t)adc[1] - FW_ADC_ZERO, FW_K_ADC_MUL_1, FW_K_ADC_SHR_1));

    /* link watchdog: FW_LINK_TIMEOUT_TICKS ticks without a valid command -> motors off */
    if (fw.link_kick) {
        fw.link_kick = 0;
        fw.link_age = 0;
    } else if (fw.link_age < FW_LINK_TIMEOUT_TICKS) {
        fw.link_age++;
    }
    if (fw.link_age >= FW_LINK_TIMEOUT_TICKS && fw.motors_on) {
        fw.motors_on = 0;
        fw.timed_out = 1;
        fw.link_timeouts++;
    }

    if (fw.motors_on) {
        wmr_current_loop(fw.i_ref, fw.i_meas, fw.integ, du, in);
        fw.integ[0] = TO_ARG(current_loop, CURRENT_LOOP, integ, INTEG, 0, in[0], WMR_CURRENT_LOOP_INTEG_NEXT_FRAC_0);
        fw.integ[1] = TO_ARG(current_loop, CURRENT_LOOP, integ, INTEG, 1, in[1], WMR_CURRENT_LOOP_INTEG_NEXT_FRAC_1);
        fw.duty[0] = (int16_t)fw_sat16(FW_REQ(du[0], WMR_CURRENT_LOOP_DUTY_FRAC_0, 15));
        fw.duty[1] = (int16_t)fw_sat16(FW_REQ(du[1], WMR_CURRENT_LOOP_DUTY_FRAC_1, 15));
    } else {
        fw.integ[0] = fw.integ[1] = 0;
        fw.duty[0] = fw.duty[1] = 0;
    }
    hal_pwm_write(fw.duty, fw.motors_on);

    if (++fw.div >= FW_MOTION_DIV) {
        fw.div = 0;
        hal_qei_read(fw.enc_snap);
        fw.release++;
        FW_TRACE(FW_EV_RELEASE);
    }
}

/* ------------------------------------------------------------------ motion loop */

/* encoder increment -> wheel-angle increment in the odometry's format, with the rounding
 * residual carried over, so that the sum of the increments tracks the counts exactly */
#define DTHETA(k)                                                                   \
    do {                                                                            \
        int32_t acc_ = (int32_t)d[k] * (int32_t)FW_K_DTHETA_MUL_##k + fw.dth_res[k]; \
        int32_t out_ = acc_ >> FW_K_DTHETA_SHR_##k;                                 \
        fw.dth_res[k] = acc_ - out_ * ((int32_t)1 << FW_K_DTHETA_SHR_##k);          \
        dth[k] = FW_ARG(fw_odometry_dtheta_t, FW_ODOMETRY_DTHETA_LO,               \
                        FW_ODOMETRY_DTHETA_HI, out_);                               \
    } while (0)

/* the laws, each in its own function: sdcc gives every function one RAM section */
/* the laws' arguments: sdcc places every function's locals in RAM of their own, and the
 * two laws never run together, so their arguments share one union (saves ~50 B on the PIC) */
static union {
    struct {
        fw_lyapunov_x_t x[5];
        fw_lyapunov_q_d_t qd[3];
        fw_lyapunov_Kp_t kp[3];
        fw_lyapunov_Kd_t kd[3];
        fw_lyapunov_tau_t tau[2];
    } ly;
    struct {
        fw_computed_torque_x_t x[5];
        fw_computed_torque_p_d_t pd[2];
        fw_computed_torque_p_d_dot_t pv[2];
        fw_computed_torque_p_d_ddot_t pa[2];
        fw_computed_torque_Kp_t kp[2];
        fw_computed_torque_Kd_t kd[2];
        fw_computed_torque_tau_t tau[2];
    } ct;
} la;

#if FW_LAW_LYAPUNOV
static void law_lyapunov(fw_torque_to_current_tau_t tau_c[2]) {
    la.ly.x[0] = TO_ARG(lyapunov, LYAPUNOV, x, X, 0, fw.q[0], WMR_ODOMETRY_Q_FRAC_0);
    la.ly.x[1] = TO_ARG(lyapunov, LYAPUNOV, x, X, 1, fw.q[1], WMR_ODOMETRY_Q_FRAC_1);
    la.ly.x[2] = TO_ARG(lyapunov, LYAPUNOV, x, X, 2, fw.q[2], WMR_ODOMETRY_Q_FRAC_2);
    la.ly.x[3] = TO_ARG(lyapunov, LYAPUNOV, x, X, 3, fw.eta_q16[0], Q16);
    la.ly.x[4] = TO_ARG(lyapunov, LYAPUNOV, x, X, 4, fw.eta_q16[1], Q16);
    la.ly.qd[0] = TO_ARG(lyapunov, LYAPUNOV, q_d, Q_D, 0, fw.lyap_qd[0], Q16);
    la.ly.qd[1] = TO_ARG(lyapunov, LYAPUNOV, q_d, Q_D, 1, fw.lyap_qd[1], Q16);
    la.ly.qd[2] = TO_ARG(lyapunov, LYAPUNOV, q_d, Q_D, 2, fw.lyap_qd[2], Q16);
    la.ly.kp[0] = TO_ARG(lyapunov, LYAPUNOV, Kp, KP, 0, fw.lyap_kp[0], Q16);
    la.ly.kp[1] = TO_ARG(lyapunov, LYAPUNOV, Kp, KP, 1, fw.lyap_kp[1], Q16);
    la.ly.kp[2] = TO_ARG(lyapunov, LYAPUNOV, Kp, KP, 2, fw.lyap_kp[2], Q16);
    la.ly.kd[0] = TO_ARG(lyapunov, LYAPUNOV, Kd, KD, 0, fw.lyap_kd[0], Q16);
    la.ly.kd[1] = TO_ARG(lyapunov, LYAPUNOV, Kd, KD, 1, fw.lyap_kd[1], Q16);
    la.ly.kd[2] = TO_ARG(lyapunov, LYAPUNOV, Kd, KD, 2, fw.lyap_kd[2], Q16);
    wmr_lyapunov(la.ly.x, la.ly.qd, la.ly.kp, la.ly.kd, la.ly.tau);
    tau_c[0] = TO_ARG(torque_to_current, TORQUE_TO_CURRENT, tau, TAU, 0, la.ly.tau[0], WMR_LYAPUNOV_TAU_FRAC_0);
    tau_c[1] = TO_ARG(torque_to_current, TORQUE_TO_CURRENT, tau, TAU, 1, la.ly.tau[1], WMR_LYAPUNOV_TAU_FRAC_1);
}
#endif

#if FW_LAW_COMPUTED_TORQUE
static void law_computed_torque(fw_torque_to_current_tau_t tau_c[2]) {
    la.ct.x[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, x, X, 0, fw.q[0], WMR_ODOMETRY_Q_FRAC_0);
    la.ct.x[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, x, X, 1, fw.q[1], WMR_ODOMETRY_Q_FRAC_1);
    la.ct.x[2] = TO_ARG(computed_torque, COMPUTED_TORQUE, x, X, 2, fw.q[2], WMR_ODOMETRY_Q_FRAC_2);
    la.ct.x[3] = TO_ARG(computed_torque, COMPUTED_TORQUE, x, X, 3, fw.eta_q16[0], Q16);
    la.ct.x[4] = TO_ARG(computed_torque, COMPUTED_TORQUE, x, X, 4, fw.eta_q16[1], Q16);
    la.ct.pd[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d, P_D, 0, fw.ct_pd[0], Q16);
    la.ct.pd[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d, P_D, 1, fw.ct_pd[1], Q16);
    la.ct.pv[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d_dot, P_D_DOT, 0, fw.ct_pd_dot[0], Q16);
    la.ct.pv[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d_dot, P_D_DOT, 1, fw.ct_pd_dot[1], Q16);
    la.ct.pa[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d_ddot, P_D_DDOT, 0, fw.ct_pd_ddot[0], Q16);
    la.ct.pa[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, p_d_ddot, P_D_DDOT, 1, fw.ct_pd_ddot[1], Q16);
    la.ct.kp[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, Kp, KP, 0, fw.ct_kp[0], Q16);
    la.ct.kp[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, Kp, KP, 1, fw.ct_kp[1], Q16);
    la.ct.kd[0] = TO_ARG(computed_torque, COMPUTED_TORQUE, Kd, KD, 0, fw.ct_kd[0], Q16);
    la.ct.kd[1] = TO_ARG(computed_torque, COMPUTED_TORQUE, Kd, KD, 1, fw.ct_kd[1], Q16);
    wmr_computed_torque(la.ct.x, la.ct.pd, la.ct.pv, la.ct.pa, la.ct.kp, la.ct.kd, la.ct.tau);
    tau_c[0] = TO_ARG(torque_to_current, TORQUE_TO_CURRENT, tau, TAU, 0, la.ct.tau[0], WMR_COMPUTED_TORQUE_TAU_FRAC_0);
    tau_c[1] = TO_ARG(torque_to_current, TORQUE_TO_CURRENT, tau, TAU, 1, la.ct.tau[1], WMR_COMPUTED_TORQUE_TAU_FRAC_1);
}
#endif

void fw_motion_step(void) {
    uint8_t rel = fw.release, gap = (uint8_t)(rel - fw.done), k;
    uint16_t enc[2];
    int16_t d[2];
    fw_odometry_dtheta_t dth[2];
    fw_odometry_q_next_t qn[3];
    fw_torque_to_current_tau_t tau_c[2];
    fw_torque_to_current_i_ref_t ir[2];
    fw_current_loop_i_ref_t ic[2];

    if (gap == 0) return;
    if (gap > 1) fw.motion_skipped += (uint8_t)(gap - 1u);
    FW_TRACE(FW_EV_MOTION_START);

    hal_irq_disable();
    enc[0] = fw.enc_snap[0];
    enc[1] = fw.enc_snap[1];
    hal_irq_enable();
    if (!fw.have_enc) {
        fw.have_enc = 1;
        fw.enc_prev[0] = enc[0];
        fw.enc_prev[1] = enc[1];
    }
    for (k = 0; k < 2; k++) {
        d[k] = (int16_t)(uint16_t)(enc[k] - fw.enc_prev[k]); /* mod 2^16: counter wrap is harmless */
        fw.enc_prev[k] = enc[k];
        fw.vel_sum[k] += (int32_t)d[k] - fw.vel_hist[fw.vel_pos][k];
        fw.vel_hist[fw.vel_pos][k] = d[k];
    }
    fw.vel_pos = (uint8_t)((fw.vel_pos + 1u) & (FW_VEL_WINDOW - 1u));

    /* pose: odometry over this period (eq. 10 integrated by the generated code) */
    DTHETA(0);
    DTHETA(1);
    wmr_odometry(fw.q, dth, qn);
    fw.q[0] = TO_ARG(odometry, ODOMETRY, q, Q, 0, qn[0], WMR_ODOMETRY_Q_NEXT_FRAC_0);
    fw.q[1] = TO_ARG(odometry, ODOMETRY, q, Q, 1, qn[1], WMR_ODOMETRY_Q_NEXT_FRAC_1);
    fw.q[2] = TO_ARG(odometry, ODOMETRY, q, Q, 2, qn[2], WMR_ODOMETRY_Q_NEXT_FRAC_2);

    /* speeds: eta1 = r/2 (wR + wL), eta2 = r/(2l) (wR - wL), over the window */
    fw.eta_q16[0] = fw_scale(fw.vel_sum[0] + fw.vel_sum[1], FW_K_ETA1_MUL, FW_K_ETA1_SHR);
    fw.eta_q16[1] = fw_scale(fw.vel_sum[0] - fw.vel_sum[1], FW_K_ETA2_MUL, FW_K_ETA2_SHR);

#if FW_LAW_LYAPUNOV
    if (fw.mode == FW_MODE_LYAPUNOV) {
        law_lyapunov(tau_c);
    } else
#endif
#if FW_LAW_COMPUTED_TORQUE
    if (fw.mode == FW_MODE_COMPUTED_TORQUE) {
        law_computed_torque(tau_c);
    } else
#endif
    {
        tau_c[0] = tau_c[1] = 0;
    }
    wmr_torque_to_current(tau_c, ir);
    ic[0] = TO_ARG(current_loop, CURRENT_LOOP, i_ref, I_REF, 0, ir[0], WMR_TORQUE_TO_CURRENT_I_REF_FRAC_0);
    ic[1] = TO_ARG(current_loop, CURRENT_LOOP, i_ref, I_REF, 1, ir[1], WMR_TORQUE_TO_CURRENT_I_REF_FRAC_1);

    FW_BUSY(); /* host: the simulated timer may preempt here to model the step's run time */
    hal_irq_disable();
    fw.i_ref[0] = ic[0];
    fw.i_ref[1] = ic[1];
    hal_irq_enable();
    fw.tick++;
    fw.done = rel;
    FW_TRACE(FW_EV_MOTION_END);
    if (fw.release != rel) { /* the next release came before we finished */
        fw.motion_late++;
        fw.late_flag = 1;
    }
}

/* ------------------------------------------------------------------ link */

static void send_msg(void) {
    uint8_t n;
    if (hal_uart_tx_busy()) { /* txbuf is still going out (PIC: sent in place) */
        fw.tx_dropped++;
        return;
    }
    n = fw_msg_encode(&fw_link.msg, fw_link.txbuf);
    if (n == 0 || !hal_uart_write(fw_link.txbuf, n)) fw.tx_dropped++;
}

void fw_status(fw_status_t *s) {
    s->rx_frames = fw_link.rx.frames;
    s->rx_bad_header = fw_link.rx.bad_header;
    s->rx_bad_crc = fw_link.rx.bad_crc;
    s->rx_truncated = fw_link.rx.truncated;
    s->rx_bad_msg = fw.rx_bad_msg;
    s->rx_noise = fw_link.rx.noise;
    s->rx_overflow = fw_link.rx.overflow + hal_uart_rx_overflows();
    s->tx_dropped = fw.tx_dropped;
    s->motion_late = fw.motion_late;
    s->motion_skipped = fw.motion_skipped;
    hal_irq_disable();
    s->current_overrun = fw.current_overrun;
    s->link_timeouts = fw.link_timeouts;
    hal_irq_enable();
}

static void send_telemetry(void) {
    fw_telemetry_t *t = &fw_link.msg.u.tlm;
    fw_current_loop_i_meas_t im[2];
    fw_current_loop_i_ref_t ir[2];
    int16_t du[2];
    hal_irq_disable();
    im[0] = fw.i_meas[0]; im[1] = fw.i_meas[1];
    ir[0] = fw.i_ref[0]; ir[1] = fw.i_ref[1];
    du[0] = fw.duty[0]; du[1] = fw.duty[1];
    t->flags = (uint8_t)((fw.motors_on ? FW_FLAG_MOTORS_ON : 0u) | (fw.timed_out ? FW_FLAG_LINK_TIMEOUT : 0u) |
                         (fw.late_flag ? FW_FLAG_MOTION_LATE : 0u));
    hal_irq_enable();
    fw.late_flag = 0;
    fw_link.msg.id = FW_MSG_TELEMETRY;
    fw_link.msg.seq = (uint8_t)fw.tick;
    t->tick = fw.tick;
    t->mode = fw.mode;
    t->last_seq = fw.last_seq;
    t->reserved = 0;
    t->q[0] = FW_REQ(fw.q[0], WMR_ODOMETRY_Q_FRAC_0, Q16);
    t->q[1] = FW_REQ(fw.q[1], WMR_ODOMETRY_Q_FRAC_1, Q16);
    t->q[2] = FW_REQ(fw.q[2], WMR_ODOMETRY_Q_FRAC_2, Q16);
    t->eta[0] = fw.eta_q16[0];
    t->eta[1] = fw.eta_q16[1];
    t->i_meas[0] = FW_REQ(im[0], WMR_CURRENT_LOOP_I_MEAS_FRAC_0, Q16);
    t->i_meas[1] = FW_REQ(im[1], WMR_CURRENT_LOOP_I_MEAS_FRAC_1, Q16);
    t->i_ref[0] = FW_REQ(ir[0], WMR_CURRENT_LOOP_I_REF_FRAC_0, Q16);
    t->i_ref[1] = FW_REQ(ir[1], WMR_CURRENT_LOOP_I_REF_FRAC_1, Q16);
    t->duty[0] = du[0];
    t->duty[1] = du[1];
    send_msg();
}

void fw_handle(const fw_msg_t *m) {
    uint8_t k, seq = m->seq;
    FW_ON_MSG(m);
    fw.link_kick = 1; /* any valid command feeds the watchdog */
    fw.last_seq = seq;
    switch (m->id) {
    case FW_MSG_SET_MODE:
        hal_irq_disable();
        fw.mode = m->u.mode;
        fw.link_age = 0;
        fw.timed_out = 0;
        fw.motors_on = (uint8_t)(m->u.mode != FW_MODE_IDLE);
        hal_irq_enable();
        break;
    case FW_MSG_LYAP_SETPOINT:
        for (k = 0; k < 3; k++) fw.lyap_qd[k] = m->u.q_d[k];
        break;
    case FW_MSG_CT_SETPOINT:
        for (k = 0; k < 2; k++) {
            fw.ct_pd[k] = m->u.ct_sp.p_d[k];
            fw.ct_pd_dot[k] = m->u.ct_sp.p_d_dot[k];
            fw.ct_pd_ddot[k] = m->u.ct_sp.p_d_ddot[k];
        }
        break;
    case FW_MSG_LYAP_GAINS:
        for (k = 0; k < 3; k++) {
            fw.lyap_kp[k] = m->u.lyap_gains.kp[k];
            fw.lyap_kd[k] = m->u.lyap_gains.kd[k];
        }
        break;
    case FW_MSG_CT_GAINS:
        for (k = 0; k < 2; k++) {
            fw.ct_kp[k] = m->u.ct_gains.kp[k];
            fw.ct_kd[k] = m->u.ct_gains.kd[k];
        }
        break;
    case FW_MSG_SET_POSE:
        fw.q[0] = TO_ARG(odometry, ODOMETRY, q, Q, 0, m->u.pose[0], Q16);
        fw.q[1] = TO_ARG(odometry, ODOMETRY, q, Q, 1, m->u.pose[1], Q16);
        fw.q[2] = TO_ARG(odometry, ODOMETRY, q, Q, 2, m->u.pose[2], Q16);
        break;
    case FW_MSG_GET_STATUS:
        fw_link.msg.id = FW_MSG_STATUS; /* m may be &fw_link.msg: everything needed is read above */
        fw_link.msg.seq = seq;
        fw_status(&fw_link.msg.u.status);
        send_msg();
        break;
    default: /* HEARTBEAT */
        break;
    }
}

static const int32_t lyap_kp_min[3] = FW_LYAP_KP_MIN, lyap_kp_max[3] = FW_LYAP_KP_MAX;
static const int32_t lyap_kd_min[3] = FW_LYAP_KD_MIN, lyap_kd_max[3] = FW_LYAP_KD_MAX;
static const int32_t ct_kp_min[2] = FW_CT_KP_MIN, ct_kp_max[2] = FW_CT_KP_MAX;
static const int32_t ct_kd_min[2] = FW_CT_KD_MIN, ct_kd_max[2] = FW_CT_KD_MAX;

static uint8_t in_range(const int32_t *v, const int32_t *lo, const int32_t *hi, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++)
        if (v[i] < lo[i] || v[i] > hi[i]) return 0;
    return 1;
}

/* 1 if the message asks for something the generated code cannot do (gains outside its range) */
uint8_t fw_msg_rejected(const fw_msg_t *m) {
    if (m->id == FW_MSG_SET_MODE)
        return (uint8_t)((!FW_LAW_LYAPUNOV && m->u.mode == FW_MODE_LYAPUNOV) ||
                         (!FW_LAW_COMPUTED_TORQUE && m->u.mode == FW_MODE_COMPUTED_TORQUE));
    if (m->id == FW_MSG_LYAP_GAINS)
        return (uint8_t)!(in_range(m->u.lyap_gains.kp, lyap_kp_min, lyap_kp_max, 3) &&
                          in_range(m->u.lyap_gains.kd, lyap_kd_min, lyap_kd_max, 3));
    if (m->id == FW_MSG_CT_GAINS)
        return (uint8_t)!(in_range(m->u.ct_gains.kp, ct_kp_min, ct_kp_max, 2) &&
                          in_range(m->u.ct_gains.kd, ct_kd_min, ct_kd_max, 2));
    return 0;
}

static void deliver(const fw_frame_t *f) {
    if (fw_msg_decode(f, &fw_link.msg) || fw_msg_rejected(&fw_link.msg))
        fw.rx_bad_msg++;
    else
        fw_handle(&fw_link.msg);
}

void fw_link_poll(uint8_t budget) {
    uint8_t b;
    fw_frame_t f;
    while (budget && hal_uart_getc(&b)) {
        budget--;
        fw.rx_quiet = 0;
        fw_parser_push(&fw_link.rx, b);
        while (fw_parser_poll(&fw_link.rx, &f)) deliver(&f);
    }
}

void fw_link_idle(void) {
    fw_frame_t f;
    while (fw_parser_flush(&fw_link.rx, &f)) deliver(&f);
}

/* ------------------------------------------------------------------ background */

void fw_background(void) {
    if (fw.release != fw.done) {
        fw_motion_step();
        if (++fw.telem_cnt >= FW_TELEM_DIV) {
            fw.telem_cnt = 0;
            send_telemetry();
        }
        /* a line quiet for FW_RX_GAP motion periods ends any frame in progress */
        if (fw.rx_quiet < FW_RX_GAP) fw.rx_quiet++;
        else if (fw_link.rx.n) fw_link_idle();
    }
    if (!fw.motors_on && fw.mode != FW_MODE_IDLE) fw.mode = FW_MODE_IDLE; /* watchdog fired */
    fw_link_poll(FW_LINK_BUDGET);
}
