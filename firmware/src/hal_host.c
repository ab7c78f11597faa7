/* hal_host.c: the HALs on the host. The "hardware" is structs the test or simulator
 * writes (sensors) and reads (PWM); the timer is simulated by fw_host_api.c. The structs
 * are those of the instance being run (hal_inst_cur, set at each API entry). */
#include <assert.h>
#include <string.h>
#include "hal.h"
#include "hal_axis.h"
#include "fw_ring.h"
#include "hal_host.h"

FW_HOST_TLS hal_host_inst_t *hal_inst_cur;
FW_HOST_TLS hal_axis_host_t *hal_ax_cur;

void hal_host_reset(void) {
    (void)memset(hal_inst_cur, 0, sizeof(*hal_inst_cur));
    hal_ax_host[0].id = 0;
    hal_ax_host[1].id = HAL_AX_ID_WHEEL;
    hal_ax_host[0].adc = 512u;
    hal_ax_host[1].adc = 512u;
}

/* ---- motion board ---- */
void hal_init(void) {}

uint16_t hal_uart_getc(void) {
    uint8_t b;
    return fw_ring_get(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, &b) ? (uint16_t)(0x100u | b) : 0u;
}

uint8_t hal_uart_write(const uint8_t *p, uint8_t n) {
    uint8_t ok = 0u;
    if ((hal_host.tx_n + n) <= HAL_HOST_TX_SIZE) {
        (void)memcpy(&hal_host.tx[hal_host.tx_n], p, n);
        hal_host.tx_n += n;
        ok = 1u;
    }
    return ok;
}

uint8_t hal_uart_tx_busy(void) { return 0; }

uint32_t hal_uart_rx_overflows(void) { return hal_host.rx_overflow; }

uint16_t hal_al_getc(void) {
    uint8_t b;
    return fw_ring_get(&hal_host.alr, hal_host.al, HAL_HOST_RX_MASK, &b) ? (uint16_t)(0x100u | b) : 0u;
}

/* the request bus reaches both axes (each takes the frames addressed to it) */
uint8_t hal_al_write(const uint8_t *p, uint8_t n) {
    uint8_t k;
    uint8_t i;
    if (hal_host.bus_off == 0u) {
        for (k = 0; k < 2u; k++) {
            if (hal_ax_host[k].cut == 0u) {
                for (i = 0; i < n; i++) {
                    (void)fw_ring_put(&hal_ax_host[k].rxr, hal_ax_host[k].rx, HAL_HOST_RX_MASK, p[i]);
                }
            }
        }
    }
    return 1;
}

void hal_irq_disable(void) {
    assert(!hal_host.irq_off && "critical sections do not nest");
    hal_host.irq_off = 1;
}
void hal_irq_enable(void) {
    assert(hal_host.irq_off);
    hal_host.irq_off = 0;
}

/* ---- axis boards ---- */
void hal_ax_init(void) {}
uint8_t hal_ax_id(void) { return hal_ax_cur->id; }
void hal_ax_adc_read(uint16_t *adc) { *adc = hal_ax_cur->adc & 0x3FFu; /* 10-bit converter */ }
uint16_t hal_ax_qei_read(void) { return hal_ax_cur->qei; }
void hal_ax_pwm_write(int16_t duty_q15, uint8_t enable) {
    hal_ax_cur->pwm = enable ? duty_q15 : 0;
    hal_ax_cur->pwm_enable = enable;
}
uint16_t hal_ax_link_getc(void) {
    uint8_t b;
    return fw_ring_get(&hal_ax_cur->rxr, hal_ax_cur->rx, HAL_HOST_RX_MASK, &b) ? (uint16_t)(0x100u | b) : 0u;
}
void hal_ax_link_write(const uint8_t *p, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++) {
        (void)fw_ring_put(&hal_host.alr, hal_host.al, HAL_HOST_RX_MASK, p[i]);
    }
}
void hal_ax_irq_disable(void) {
    assert(!hal_ax_cur->irq_off && "critical sections do not nest");
    hal_ax_cur->irq_off = 1;
}
void hal_ax_irq_enable(void) {
    assert(hal_ax_cur->irq_off);
    hal_ax_cur->irq_off = 0;
}
