/* fw_axis.h: the axis controller (one wheel, fig. 14 "control of one-axis motor").
 *
 *   fw_axis_tick_isr()  timer interrupt at current_hz: ADC -> i_meas, axis watchdog, the
 *                       one-wheel current loop (or bridge off), PWM; starts the reply in
 *                       its slot. C on the host (fw_axis.c); on the PIC the same steps
 *                       in assembly (hal_axis_pic.h), with current_loop_1's fixed-address
 *                       rendering (WMR_CURRENT_LOOP_1_AT_ASM, wmr_asm16.h) in line.
 *   fw_axis_poll()      background: axis-link frames -> request (i_ref, mode) -> reply
 *                       (encoder, i_meas, duty, bridge state, counters). It leaves the
 *                       bytes in the link's ring until a whole request can be there, then
 *                       takes a request that starts at the ring's tail in one step (its
 *                       CRC checked against the stored one); anything else goes through
 *                       the receiver fw_al_poll in runs (FW_AL_ROOM).
 * Watchdog: no valid request for FW_AXIS_TIMEOUT_TICKS (2 motion periods) -> bridge off,
 * counted from the tick in which the request's last byte arrived (the link interrupt notes
 * it with the byte), not from the tick that first sees the decoded request, which comes
 * later by the background's decoding time.
 * One image for both wheels: the wheel and the motor's direction come from hal_ax_id(). */
#ifndef FW_AXIS_H
#define FW_AXIS_H

#include <stdint.h>
#include "fw_config.h"
#include "fw_formats.h"
#include "fw_alink.h"
#include "hal_axis.h"

/* ticks from the one in which a request's last byte arrived to the one that turns the
 * bridge off: at most 2 motion periods after that byte */
#define FW_AXIS_TIMEOUT_TICKS ((uint8_t)(2u * (uint8_t)FW_MOTION_DIV))

/* the host's receive ring (the PIC's is the HAL's, hal_axis_pic.h: the same size) */
#define FW_AXIS_RING_MASK 31u

typedef struct {
    /* ---- shared between ISR and background ---- */
    volatile uint8_t kick;          /* background: a valid request arrived */
    volatile uint8_t on;            /* background sets/clears per request; ISR clears on timeout */
    volatile uint8_t tripped;       /* ISR: watchdog fired since the last ON */
    volatile uint8_t tx_wait;       /* background sets: ticks until the reply goes out */
    volatile uint8_t ticks;         /* ISR: ticks served, mod 256 */
    uint8_t stamp;                  /* background (with kick): ticks when the request's last byte arrived */
    fw_current_loop_i_ref_t i_ref;  /* motor current reference (background, under irq off) */
    fw_current_loop_i_meas_t i_meas;/* ISR */
    int16_t duty;                   /* ISR: Q15 as written to the PWM (motor direction) */
    uint16_t overruns;              /* ISR (the interrupt entry counts them) */
    /* ---- ISR only ---- */
    uint8_t age;                    /* ticks since the last valid request */
    uint16_t adc;
    fw_current_loop_integ_t integ;
    /* ---- background only ---- */
    uint8_t wheel;                  /* 0 right, 1 left */
    uint8_t reverse;                /* 1: motor values are negated against the wheel's */
    uint8_t last_seq;
    uint8_t have_seq;
    uint16_t missed;                /* requests missed (SEQ gaps) */
    uint8_t rx_ticks;               /* ticks when the last byte taken had arrived */
    fw_al_rx_t rx;
    uint8_t tx[FW_AL_REP_FRAME];
#if !HAL_AX_TICK_IO_IN_VECTOR
    /* host: the link's bytes with the tick each was taken in, as the PIC's link interrupt
     * keeps them (hal_axis_pic.h), so that fw_axis_poll reads the same kind of ring */
    uint8_t ring[FW_AXIS_RING_MASK + 1u];
    uint8_t ring_tick[FW_AXIS_RING_MASK + 1u];
    uint8_t ring_head;
    uint8_t ring_tail;
#endif
} fw_axis_t;

/* host: one process runs two axes, fw_ax is the one being run (fw_host_api.c) */
#ifdef FW_HOST
extern FW_HOST_TLS fw_axis_t *fw_ax_cur;
#define fw_ax (*fw_ax_cur)
#else
extern fw_axis_t fw_ax;
#endif

void fw_axis_init(void);
/* on the PIC an assembly routine of the HAL's (hal_axis_pic.h, main_axis_pic.c) that does
 * what fw_axis.c's C does on the host */
#if defined(__SDCC_pic16)
void fw_axis_tick_isr(void) __naked;
#else
void fw_axis_tick_isr(void);
#endif
void fw_axis_poll(void);

#endif
