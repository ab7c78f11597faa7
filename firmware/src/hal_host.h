/* hal_host.h: state of the host HAL (simulated hardware). */
#ifndef HAL_HOST_H
#define HAL_HOST_H

#include <stdint.h>
#include "fw_ring.h"

#define HAL_HOST_RX_MASK 255u
#define HAL_HOST_TX_SIZE 4096u
#define HAL_HOST_TRACE_MAX 65536u

typedef struct {
    uint16_t adc[2], qei[2];
    int16_t pwm[2];
    uint8_t pwm_enable, irq_off, in_isr;
    uint8_t rx[HAL_HOST_RX_MASK + 1u];
    fw_ring_t rxr;
    uint32_t rx_overflow;
    uint8_t tx[HAL_HOST_TX_SIZE];
    uint32_t tx_n;
} hal_host_t;

extern hal_host_t hal_host;
void hal_host_reset(void);

#endif
