/* fw_app.h: the firmware application: scheduler, motion loop, current loop, link.
 *
 * Timing (rates from [rates] of the robot file, see fw_config.h):
 *   fw_tick_isr()   timer interrupt, every 1/current_hz: current loop of both wheels;
 *                   every FW_MOTION_DIV-th tick it latches the encoders and releases the
 *                   motion loop. It also runs the link watchdog, so the motors go to zero
 *                   even if the background is stuck.
 *   fw_background() main loop: a released motion step first (deadline: the next
 *                   release), then up to FW_LINK_BUDGET received bytes, then telemetry.
 */
#ifndef FW_APP_H
#define FW_APP_H

#include <stdint.h>
#include "fw_config.h"
#include "fw_formats.h"
#include "fw_proto.h"

#define FW_LINK_BUDGET 16u /* received bytes handled per background pass */
#define FW_RX_GAP 2u       /* motion periods of silence (>= 11 byte times) that end a frame */

/* trace points (host build only): the scheduler test checks order and deadlines */
#define FW_EV_CURRENT 1u
#define FW_EV_RELEASE 2u
#define FW_EV_MOTION_START 3u
#define FW_EV_MOTION_END 4u

typedef struct {
    /* ---- shared between ISR and background ---- */
    volatile uint8_t release;      /* motion releases, mod 256 (ISR writes) */
    volatile uint8_t link_kick;    /* background: a valid command arrived */
    volatile uint8_t motors_on;    /* background sets on SET_MODE, ISR clears on timeout */
    volatile uint8_t timed_out;    /* ISR: watchdog fired (cleared by SET_MODE) */
    uint16_t enc_snap[2];          /* encoders latched at the release (ISR writes) */
    fw_current_loop_i_ref_t i_ref[2]; /* published by the motion step under hal_irq_disable */
    /* ---- ISR only (the background reads them under hal_irq_disable) ---- */
    uint8_t div;
    uint16_t link_age;
    fw_current_loop_i_meas_t i_meas[2];
    fw_current_loop_integ_t integ[2];
    int16_t duty[2];               /* Q15, as written to the PWM */
    fw_counter_t link_timeouts, current_overrun;
    /* ---- background only ---- */
    uint8_t done;                  /* last release served */
    uint8_t mode, last_seq, late_flag, telem_cnt, vel_pos, have_enc, rx_quiet;
    uint32_t tick;                 /* motion steps run */
    fw_odometry_q_t q[3];          /* pose, in the odometry's own format */
    uint16_t enc_prev[2];
    int16_t vel_hist[FW_VEL_WINDOW][2];
    int32_t vel_sum[2];
    int32_t dth_res[2];            /* residuals of the count -> dtheta rounding */
    int32_t eta_q16[2];
    int32_t lyap_qd[3], lyap_kp[3], lyap_kd[3];                     /* Q16 */
    int32_t ct_pd[2], ct_pd_dot[2], ct_pd_ddot[2], ct_kp[2], ct_kd[2]; /* Q16 */
    fw_counter_t rx_bad_msg, tx_dropped, motion_late, motion_skipped, link_timeouts_seen;
} fw_state_t;

/* link state, kept apart from fw: on the PIC18 an object must fit one 256-byte RAM bank */
typedef struct {
    fw_parser_t rx;
    fw_msg_t msg;                  /* scratch for the message being handled or sent */
    uint8_t txbuf[FW_FRAME_MAX];
} fw_link_t;

extern fw_state_t fw;
extern fw_link_t fw_link;

void fw_init(void);
void fw_tick_isr(void);
void fw_background(void);
/* the pieces of fw_background, for the host API */
void fw_motion_step(void);
void fw_link_poll(uint8_t budget);
void fw_link_idle(void); /* line quiet: drop the unfinished frame, deliver what follows */
void fw_handle(const fw_msg_t *m);
uint8_t fw_msg_rejected(const fw_msg_t *m);
void fw_status(fw_status_t *s);

#endif
