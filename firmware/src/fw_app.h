/* fw_app.h: the motion controller: scheduler, motion loop, PC link, axis-link master.
 *
 * Timing (rates from contract.json, see fw_config.h):
 *   fw_tick_isr()   timer interrupt, every 1/motion_hz: the PC-link watchdog (so the
 *                   motors go to zero even if the background is stuck) and the release
 *                   of the motion loop.
 *   fw_background() main loop: a released motion step first (deadline: the next
 *                   release; it ends by sending both axes their request), then the
 *                   axes' replies, then up to FW_LINK_BUDGET bytes from the PC, telemetry.
 * The current loops run on the axis controllers (fw_axis.h), one per wheel.
 */
#ifndef FW_APP_H
#define FW_APP_H

#include <stdint.h>
#include "fw_config.h"
#include "fw_formats.h"
#include "fw_proto.h"
#include "fw_alink.h"

#define FW_LINK_BUDGET 16u /* received bytes handled per background pass */
#define FW_RX_GAP 2u       /* motion periods of silence (>= 11 byte times) that end a frame */

/* motion laws linked into this image (make FW_LAWS=..., see README.md) */
#ifndef FW_LAW_LYAPUNOV
#define FW_LAW_LYAPUNOV 1
#endif
#ifndef FW_LAW_COMPUTED_TORQUE
#define FW_LAW_COMPUTED_TORQUE 1
#endif

/* the front output point (SET_MODE 3, computed torque l3 ahead via the d = 0 mirror
 * symmetry) needs computed torque linked in and a robot symmetric front/back */
#define FW_LAW_FRONT (FW_LAW_COMPUTED_TORQUE && FW_FRONT_POINT)

/* trace points (host build only): the scheduler test checks order and deadlines */
#define FW_EV_CURRENT 1u
#define FW_EV_RELEASE 2u
#define FW_EV_MOTION_START 3u
#define FW_EV_MOTION_END 4u

/* the axes' current loops as the motion controller sees them (telemetry copies them) */
typedef struct {
    fw_current_loop_i_ref_t i_ref[2]; /* sent to the axes at the end of the motion step */
    fw_current_loop_i_meas_t i_meas[2]; /* the axes' last replies */
    int16_t duty[2];               /* Q15, + = wheel forward, from the replies */
} fw_io_t;

/* per wheel, background only */
typedef struct {
    uint16_t enc_prev;
    int32_t vel_sum;               /* counts over the velocity window */
    int32_t dth_res;               /* residual of the count -> dtheta rounding */
} fw_wheel_t;

typedef struct {
    /* ---- shared between ISR and background ---- */
    volatile uint8_t release;      /* motion releases, mod 256 (ISR writes) */
    volatile uint8_t link_kick;    /* background: a valid command arrived */
    volatile uint8_t motors_on;    /* background sets on SET_MODE, ISR clears on timeout */
    volatile uint8_t timed_out;    /* ISR: watchdog fired (cleared by SET_MODE) */
    /* ---- ISR only ---- */
    uint16_t link_age;             /* motion ticks since the last valid command */
    /* ---- background only ---- */
    uint16_t enc_snap[2];          /* encoders of the axes' last valid replies */
    fw_io_t io;
    /* axis link (master): request SEQ, replies to it seen, the replies' state */
    uint8_t al_seq;
    uint8_t al_sent;
    uint8_t al_fresh[2];
    uint8_t al_flags[2];
    uint16_t al_overruns[2];
    uint16_t al_link_bad[2];
    fw_al_rx_t al_rx;
    uint8_t al_tx[FW_AL_REQ_FRAME];  /* the request to both axes */
    uint8_t done;                  /* last release served */
    uint8_t mode;
    uint8_t last_seq;
    uint8_t late_flag;
    uint8_t telem_cnt;
    uint8_t vel_pos;
    uint8_t have_enc;
    uint8_t rx_quiet;
    uint32_t tick;                 /* motion steps run */
    fw_odometry_q_t q[3];          /* pose, in the odometry's own format */
    int32_t eta_q16[2];            /* speeds, Q16 */
    fw_wheel_t whl[2];
    int16_t vel_hist[FW_VEL_WINDOW][2];
} fw_state_t;

/* the generated functions' arguments, each in its own format: setpoints and gains are
 * converted from Q16 once, when their command arrives (background only) */
typedef struct {
    /* scratch that is live in one phase of the background only, so the phases share their
     * bytes (RAM: the stack and the statics just fit the 18F4431's 768 B): the odometry's
     * dtheta in and q_next out (ms_sense), the state in and torque out of the law run in
     * this step (ms_law: one law per step), the copy of fw.io for the telemetry */
    union {
        struct {
            fw_odometry_dtheta_t dth[2];
            fw_odometry_q_next_t qn[3];
        } odo;
        fw_io_t snap;
#if FW_LAW_LYAPUNOV
        struct {
            fw_lyapunov_x_t x[5];
            fw_lyapunov_tau_t tau[2];
        } ly;
#endif
#if FW_LAW_COMPUTED_TORQUE
        struct {
            fw_computed_torque_x_t x[5];
            fw_computed_torque_tau_t tau[2];
        } ct;
#endif
        uint8_t none;
    } step;
#if FW_LAW_LYAPUNOV
    fw_lyapunov_q_d_t ly_qd[3];
    fw_lyapunov_Kp_t ly_kp[3];
    fw_lyapunov_Kd_t ly_kd[3];
#endif
#if FW_LAW_COMPUTED_TORQUE
    fw_computed_torque_p_d_t ct_pd[2];
    fw_computed_torque_p_d_dot_t ct_pv[2];
    fw_computed_torque_p_d_ddot_t ct_pa[2];
    fw_computed_torque_Kp_t ct_kp[2];
    fw_computed_torque_Kd_t ct_kd[2];
#endif
    /* scratch of the motion step from the law's torque on (ms_law -> ms_publish) */
    fw_torque_to_current_tau_t tau_c[2];
    fw_torque_to_current_i_ref_t ir[2];
    fw_current_loop_i_ref_t ic[2];
} fw_law_t;


#ifdef FW_HOST
/* host: the command being handled, decoded for the test hook (the firmware itself handles
 * it in place from fw_rx; frames to the PC are built in fw_tx, fw_proto.h) */
typedef struct {
    fw_msg_t msg;
} fw_link_t;
/* host: the motion controller's state of the instance being run (fw_host_api.c sets the
 * pointer); the conversion jobs of fw_app.c address it by offset */
typedef struct {
    fw_proto_inst_t proto;
    fw_state_t st;
    fw_law_t law;
    fw_link_t link;
} fw_app_inst_t;
extern FW_HOST_TLS fw_app_inst_t *fw_app_cur;
/* the host simulator's hooks (fw_host_api.c): trace events, the step's run time, messages */
void fw_host_trace(uint8_t ev);
void fw_host_busy(void);
void fw_host_on_msg(const fw_msg_t *m);
#define fw (fw_app_cur->st)
#define fw_law (fw_app_cur->law)
#define fw_link (fw_app_cur->link)
#else
extern fw_state_t fw;
extern fw_law_t fw_law;
#endif

void fw_init(void);
void fw_tick_isr(void);
void fw_background(void);
/* the pieces of fw_background, for the host API */
void fw_motion_step(void);
void fw_link_poll(uint8_t budget);
void fw_link_idle(void); /* line quiet: drop the unfinished frame, deliver what follows */
void fw_status(void); /* the counters -> fw_tx.s.status (STATUS payload) */
void fw_axis_link_poll(void); /* the axes' replies */

#endif
