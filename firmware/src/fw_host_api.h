/* fw_host_api.h: the host build's API (libwmr_fw.so), for tests and the SIL simulator.
 * It runs the same application code as the PICs, with hal_host.c as the hardware: the
 * motion controller and two axis controllers, joined by the axis link's real frames. The
 * caller sets the sensor inputs (encoder counters, ADC counts), advances a simulated timer
 * (current-loop ticks) and reads the PWM outputs.
 *
 * Instances: wmr_fw_create() (or wmr_fw_init on the caller's memory) gives one robot (its motion controller, both axes and their
 * simulated hardware, nothing shared), wmr_fwi_X(w, ...) runs X on it. An instance is run
 * by one thread at a time; different instances run in different threads at once (the
 * firmware's pointers to the instance being run, and its scratch, are per thread). The
 * functions wmr_fw_X(...) without an instance act on one default instance per process. */
#ifndef FW_HOST_API_H
#define FW_HOST_API_H

#include <stdint.h>
#include "fw_proto.h"

typedef struct wmr_fw wmr_fw_t;

typedef struct {
    uint32_t tick;          /* motion steps run */
    uint32_t now;           /* simulated timer ticks (current-loop periods) */
    uint8_t mode;
    uint8_t motors_on;
    uint8_t timed_out;
    uint8_t pwm_enable;
    int32_t q[3];           /* pose, Q16 */
    int32_t eta[2];         /* speeds, Q16 */
    int32_t i_meas[2];      /* A, Q16 */
    int32_t i_ref[2];       /* A, Q16 */
    int16_t duty[2];        /* Q15, as last written to the PWM */
    uint16_t link_age;      /* motion periods since the last valid command */
    int32_t tau[2];         /* the law's torque of the last motion step, N m, Q16 */
    uint8_t axis_on[2];     /* each axis controller's bridge */
    int16_t axis_duty[2];   /* each axis controller's duty (its motor's direction), Q15 */
    uint16_t axis_link_bad[2]; /* each axis's bad frames + missed requests */
    int32_t axis_integ[2];  /* each axis's current-loop integrator, its format (motor's direction) */
} wmr_fw_peek_t;

void wmr_fw_reset(void);
/* inputs of the next ticks: free-running encoder counters and current-sensor ADC counts */
void wmr_fw_set_sensors(const uint16_t qei[2], const uint16_t adc[2]);
/* duty last written to the PWM (Q15 fraction of bus voltage); returns the bridge enable */
uint8_t wmr_fw_get_pwm(int16_t duty_q15[2]);
/* the bus to axis k is cut (1) or restored (0): its requests stop arriving */
void wmr_fw_axis_cut(uint8_t axis, uint8_t cut);
/* axis k's strap pins (HAL_AX_ID_*), read again as at a reset of that axis */
void wmr_fw_axis_set_id(uint8_t axis, uint8_t id);
/* one current tick: the axes' ISRs (current loops), every FW_MOTION_DIV-th tick the motion
 * controller's, then every background until it is idle */
void wmr_fw_tick(void);
void wmr_fw_run(uint32_t ticks);
/* SIL at the current rate: set sensors, one tick, read the duty; returns the enable */
uint8_t wmr_fw_tick_io(const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]);
/* SIL at the motion rate with an ideal current loop: one motion step on these encoder
 * counters (bypasses the timer); i_ref_q16 is the current reference in A, Q16 */
void wmr_fw_motion_step_io(const uint16_t qei[2], int32_t i_ref_q16[2]);
/* serial link: bytes from the PC (handled at once) and bytes to the PC */
uint32_t wmr_fw_rx(const uint8_t *p, uint32_t n);
uint32_t wmr_fw_tx(uint8_t *out, uint32_t max);
/* the line went quiet (as after FW_RX_GAP silent motion periods): end the frame in progress */
void wmr_fw_link_idle(void);
void wmr_fw_status(fw_status_t *s);
void wmr_fw_peek(wmr_fw_peek_t *p);
uint32_t wmr_fw_msgs_handled(void);
void wmr_fw_set_msg_hook(void (*hook)(const fw_msg_t *m));
/* scheduler simulation: a motion step takes this many timer ticks (preempted by the ISR) */
void wmr_fw_sim_set_motion_cost(uint32_t ticks);
/* trace of FW_EV_* events with their tick; returns the number copied */
void wmr_fw_trace_enable(uint8_t on);
uint32_t wmr_fw_trace(uint32_t *ticks, uint8_t *events, uint32_t max);
/* protocol alone: parse one frame for direction dir, decode and re-encode it into out;
 * returns the length written, 0 if the frame or its content was rejected */
uint32_t wmr_fw_proto_roundtrip(const uint8_t *frame, uint32_t n, uint8_t dir, uint8_t *out);
/* the state of an instance as bytes (save, load into another instance: a copy of the robot) */
uint32_t wmr_fw_state_size(void);
void wmr_fw_state_save(void *buf);
void wmr_fw_state_load(const void *buf);


/* ---- the same on an instance ---- */
/* in caller's memory (wmr_fw_size() bytes, aligned as malloc's): a reset robot; release
 * before the memory is freed. firmware/host/wmr_fw_new.c: wmr_fw_create / _destroy on the heap */
uint32_t wmr_fw_size(void);
wmr_fw_t *wmr_fw_init(void *mem);
void wmr_fw_release(wmr_fw_t *w);
wmr_fw_t *wmr_fw_create(void);   /* a reset robot, NULL if out of memory */
void wmr_fw_destroy(wmr_fw_t *w);
wmr_fw_t *wmr_fw_default(void);  /* the instance of the wmr_fw_X functions */
void wmr_fwi_reset(wmr_fw_t *w);
void wmr_fwi_set_sensors(wmr_fw_t *w, const uint16_t qei[2], const uint16_t adc[2]);
uint8_t wmr_fwi_get_pwm(wmr_fw_t *w, int16_t duty_q15[2]);
void wmr_fwi_axis_cut(wmr_fw_t *w, uint8_t axis, uint8_t cut);
void wmr_fwi_axis_set_id(wmr_fw_t *w, uint8_t axis, uint8_t id);
void wmr_fwi_tick(wmr_fw_t *w);
void wmr_fwi_run(wmr_fw_t *w, uint32_t ticks);
uint8_t wmr_fwi_tick_io(wmr_fw_t *w, const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]);
void wmr_fwi_motion_step_io(wmr_fw_t *w, const uint16_t qei[2], int32_t i_ref_q16[2]);
uint32_t wmr_fwi_rx(wmr_fw_t *w, const uint8_t *p, uint32_t n);
uint32_t wmr_fwi_tx(wmr_fw_t *w, uint8_t *out, uint32_t max);
void wmr_fwi_link_idle(wmr_fw_t *w);
void wmr_fwi_status(wmr_fw_t *w, fw_status_t *s);
void wmr_fwi_peek(wmr_fw_t *w, wmr_fw_peek_t *p);
uint32_t wmr_fwi_msgs_handled(wmr_fw_t *w);
void wmr_fwi_set_msg_hook(wmr_fw_t *w, void (*hook)(const fw_msg_t *m));
void wmr_fwi_sim_set_motion_cost(wmr_fw_t *w, uint32_t ticks);
void wmr_fwi_trace_enable(wmr_fw_t *w, uint8_t on);
uint32_t wmr_fwi_trace(wmr_fw_t *w, uint32_t *ticks, uint8_t *events, uint32_t max);
uint32_t wmr_fwi_proto_roundtrip(wmr_fw_t *w, const uint8_t *frame, uint32_t n, uint8_t dir, uint8_t *out);
void wmr_fwi_state_save(wmr_fw_t *w, void *buf);
void wmr_fwi_state_load(wmr_fw_t *w, const void *buf);

#endif
