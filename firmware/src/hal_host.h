/* hal_host.h: state of the host HALs (simulated hardware): the motion board (hal.h) and
 * the two axis boards (hal_axis.h), joined by the axis-link bus. */
#ifndef HAL_HOST_H
#define HAL_HOST_H

#include <stdint.h>
#include "fw_port.h"
#include "fw_ring.h"

#define HAL_HOST_RX_MASK 255u
#define HAL_HOST_TX_SIZE 4096u
#define HAL_HOST_TRACE_MAX 65536u

typedef struct {
    uint8_t irq_off;
    uint8_t in_isr;
    uint8_t rx[HAL_HOST_RX_MASK + 1u];   /* PC -> motion board */
    fw_ring_t rxr;
    uint32_t rx_overflow;
    uint8_t tx[HAL_HOST_TX_SIZE];        /* motion board -> PC */
    uint32_t tx_n;
    uint8_t al[HAL_HOST_RX_MASK + 1u];   /* axis replies -> motion board */
    fw_ring_t alr;
    uint8_t bus_off;                     /* requests go nowhere (motion step alone) */
} hal_host_t;

typedef struct {
    uint16_t adc;
    uint16_t qei;
    int16_t pwm;
    uint8_t pwm_enable;
    uint8_t id;
    uint8_t irq_off;
    uint8_t cut;                         /* requests do not reach this axis */
    uint8_t rx[HAL_HOST_RX_MASK + 1u];   /* bus -> this axis */
    fw_ring_t rxr;
} hal_axis_host_t;

/* the simulated hardware of one instance (fw_host_api.c): the motion board and both axes */
typedef struct {
    hal_host_t mc;
    hal_axis_host_t ax[2];
} hal_host_inst_t;
extern FW_HOST_TLS hal_host_inst_t *hal_inst_cur; /* the instance being run */
extern FW_HOST_TLS hal_axis_host_t *hal_ax_cur;   /* the axis being run */
#define hal_host (hal_inst_cur->mc)
#define hal_ax_host (hal_inst_cur->ax)
void hal_host_reset(void);

#endif
