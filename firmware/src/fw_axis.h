/* fw_axis.h: the axis controller (one wheel, fig. 14 "control of one-axis motor").
 *
 *   fw_axis_tick_isr()  timer interrupt at current_hz: ADC -> i_meas, axis watchdog, the
 *                       current loop (or bridge off), PWM; starts the reply in its slot.
 *   fw_axis_poll()      background: axis-link bytes -> request (i_ref, mode) -> reply
 *                       (encoder, i_meas, duty, bridge state, counters).
 * Watchdog: no valid request for FW_AXIS_TIMEOUT_TICKS (2 motion periods) -> bridge off.
 * One image for both wheels: the wheel and the motor's direction come from hal_ax_id(). */
#ifndef FW_AXIS_H
#define FW_AXIS_H

#include <stdint.h>
#include "fw_config.h"
#include "fw_formats.h"
#include "fw_alink.h"

/* the ISR sees a request at its next tick: off 2 motion periods after the last request */
#define FW_AXIS_TIMEOUT_TICKS (2u * FW_MOTION_DIV - 1u)

typedef struct {
    /* ---- shared between ISR and background ---- */
    volatile uint8_t kick;          /* background: a valid request arrived */
    volatile uint8_t on;            /* background sets/clears per request; ISR clears on timeout */
    volatile uint8_t tripped;       /* ISR: watchdog fired since the last ON */
    volatile uint8_t tx_wait;       /* background sets: ticks until the reply goes out */
    fw_current_loop_i_ref_t i_ref;  /* motor current reference (background, under irq off) */
    fw_current_loop_i_meas_t i_meas;/* ISR */
    int16_t duty;                   /* ISR: Q15 as written to the PWM (motor direction) */
    uint16_t overruns;              /* ISR (the interrupt entry counts them) */
    /* ---- ISR only ---- */
    uint16_t age;                   /* ticks since the last valid request */
    uint16_t adc;
    fw_current_loop_integ_t integ;
    /* ---- background only ---- */
    uint8_t wheel;                  /* 0 right, 1 left */
    uint8_t reverse;                /* 1: motor values are negated against the wheel's */
    uint8_t last_seq;
    uint8_t have_seq;
    uint16_t missed;                /* requests missed (SEQ gaps) */
    fw_al_rx_t rx;
    uint8_t tx[FW_AL_REP_FRAME];
} fw_axis_t;

/* host: one process runs two axes, fw_ax is the one being run (fw_host_api.c) */
#ifdef FW_HOST
extern FW_HOST_TLS fw_axis_t *fw_ax_cur;
#define fw_ax (*fw_ax_cur)
#else
extern fw_axis_t fw_ax;
#endif

void fw_axis_init(void);
void fw_axis_tick_isr(void);
void fw_axis_poll(void);

#endif
