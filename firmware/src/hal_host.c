/* hal_host.c: the HAL on the host. The "hardware" is a struct the test or simulator
 * writes (sensors) and reads (PWM); the timer is simulated by fw_host_api.c. */
#include <assert.h>
#include <string.h>
#include "hal.h"
#include "fw_ring.h"
#include "hal_host.h"

hal_host_t hal_host;

void hal_host_reset(void) { memset(&hal_host, 0, sizeof(hal_host)); }

void hal_init(void) {}

void hal_adc_read(uint16_t *adc) {
    adc[0] = hal_host.adc[0] & 0x3FFu; /* 10-bit converter */
    adc[1] = hal_host.adc[1] & 0x3FFu;
}

void hal_qei_read(uint16_t *counts) {
    counts[0] = hal_host.qei[0];
    counts[1] = hal_host.qei[1];
}

void hal_pwm_write(const int16_t *duty_q15, uint8_t enable) {
    hal_host.pwm[0] = enable ? duty_q15[0] : 0;
    hal_host.pwm[1] = enable ? duty_q15[1] : 0;
    hal_host.pwm_enable = enable;
}

uint16_t hal_uart_getc(void) {
    uint8_t b;
    return fw_ring_get(&hal_host.rxr, hal_host.rx, HAL_HOST_RX_MASK, &b) ? (uint16_t)(0x100u | b) : 0u;
}

uint8_t hal_uart_write(const uint8_t *p, uint8_t n) {
    if (hal_host.tx_n + n > HAL_HOST_TX_SIZE) return 0;
    memcpy(&hal_host.tx[hal_host.tx_n], p, n);
    hal_host.tx_n += n;
    return 1;
}

uint8_t hal_uart_tx_busy(void) { return 0; }

uint32_t hal_uart_rx_overflows(void) { return hal_host.rx_overflow; }

void hal_irq_disable(void) {
    assert(!hal_host.irq_off && "critical sections do not nest");
    hal_host.irq_off = 1;
}
void hal_irq_enable(void) {
    assert(hal_host.irq_off);
    hal_host.irq_off = 0;
}
