/* pil_axes.c: the two axis controllers of the host build (firmware/src/fw_axis.c on
 * hal_host.c, application code unchanged) alone, for the processor-in-the-loop run
 * (pyruntime/pil): the motion controller is the PIC image on gpsim, so the axes take the
 * request bytes that came off its axis-link UART and hand back the reply bytes to put on
 * it. One current tick is split in two, as the host build runs it (fw_host_api.c: the
 * axes' tick interrupts, then their background): pil_ax_isr() then pil_ax_poll().
 * The sensor and PWM conventions (a reversed axis sees its motor's values) are those of
 * fw_host_api.c's do_set_sensors / do_get_pwm. */
#include <stdlib.h>
#include <string.h>
#include "fw_axis.h"
#include "hal_axis.h"
#include "hal_host.h"

FW_HOST_TLS fw_axis_t *fw_ax_cur; /* fw_axis.h: the axis being run (fw_host_api.c's, not linked) */

typedef struct {
    hal_host_inst_t hal; /* the motion board's part is only the axes' reply ring (hal.alr) */
    fw_axis_t ax[2];
} pil_ax_t;

static void sel(pil_ax_t *h, uint8_t k) {
    hal_inst_cur = &h->hal;
    hal_ax_cur = &h->hal.ax[k];
    fw_ax_cur = &h->ax[k];
}

pil_ax_t *pil_ax_new(void) {
    pil_ax_t *h = calloc(1, sizeof(*h));
    uint8_t k;
    if (!h) return NULL;
    hal_inst_cur = &h->hal;
    hal_host_reset();
    for (k = 0; k < 2u; k++) {
        sel(h, k);
        hal_ax_init();
        fw_axis_init();
    }
    return h;
}

void pil_ax_free(pil_ax_t *h) { free(h); }

/* the tick interrupt of both axes on these sensors; duty_q15 per wheel (+ = forward);
 * returns 1 if both bridges are on */
uint8_t pil_ax_isr(pil_ax_t *h, const uint16_t qei[2], const uint16_t adc[2], int16_t duty_q15[2]) {
    uint8_t k;
    for (k = 0; k < 2u; k++) {
        hal_axis_host_t *a = &h->hal.ax[k];
        if ((a->id & HAL_AX_ID_REVERSE) != 0u) {
            a->qei = (uint16_t)(0u - qei[k]);
            a->adc = (uint16_t)((2u * (uint16_t)FW_ADC_ZERO) - adc[k]);
        } else {
            a->qei = qei[k];
            a->adc = adc[k];
        }
        sel(h, k);
        fw_axis_tick_isr();
    }
    for (k = 0; k < 2u; k++) {
        int16_t d = h->hal.ax[k].pwm;
        if ((h->hal.ax[k].id & HAL_AX_ID_REVERSE) == 0u) duty_q15[k] = d;
        else duty_q15[k] = (d == INT16_MIN) ? INT16_MAX : (int16_t)-d;
    }
    return (uint8_t)((h->hal.ax[0].pwm_enable != 0u) && (h->hal.ax[1].pwm_enable != 0u));
}

/* bytes off the bus (both axes hear them, unless cut), then both axes' background */
void pil_ax_poll(pil_ax_t *h, const uint8_t *p, uint32_t n) {
    uint32_t i = 0;
    uint8_t k;
    do {
        for (k = 0; k < 2u; k++) {
            hal_axis_host_t *a = &h->hal.ax[k];
            uint32_t j;
            for (j = i; j < n && (j - i) < HAL_HOST_RX_MASK; j++) {
                if (a->cut == 0u) (void)fw_ring_put(&a->rxr, a->rx, HAL_HOST_RX_MASK, p[j]);
            }
        }
        i += (n - i) < HAL_HOST_RX_MASK ? (n - i) : HAL_HOST_RX_MASK;
        for (k = 0; k < 2u; k++) {
            sel(h, k);
            fw_axis_poll();
        }
    } while (i < n);
}

/* the reply bytes the axes wrote since the last call */
uint32_t pil_ax_tx(pil_ax_t *h, uint8_t *out, uint32_t max) {
    uint32_t n = 0;
    uint8_t b;
    while (n < max && fw_ring_get(&h->hal.mc.alr, h->hal.mc.al, HAL_HOST_RX_MASK, &b)) out[n++] = b;
    return n;
}

/* the bus to axis k is cut (1) or restored (0) */
void pil_ax_cut(pil_ax_t *h, uint8_t k, uint8_t cut) { h->hal.ax[k & 1u].cut = cut; }

/* per axis: bridge on, duty (Q15, its motor's direction), integrator, bad frames + missed */
void pil_ax_peek(const pil_ax_t *h, uint8_t on[2], int16_t duty[2], int32_t integ[2], uint16_t bad[2]) {
    uint8_t k;
    for (k = 0; k < 2u; k++) {
        on[k] = h->ax[k].on;
        duty[k] = h->ax[k].duty;
        integ[k] = h->ax[k].integ;
        bad[k] = (uint16_t)(h->ax[k].rx.bad + h->ax[k].missed);
    }
}

/* ticks until the next reply goes out (the smaller of the axes' waits; 0: none pending) */
uint8_t pil_ax_tx_wait(const pil_ax_t *h) {
    uint8_t a = h->ax[0].tx_wait, b = h->ax[1].tx_wait;
    if (a == 0u) return b;
    if (b == 0u) return a;
    return a < b ? a : b;
}
