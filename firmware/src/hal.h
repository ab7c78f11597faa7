/* hal.h: the hardware the motion controller uses. Two implementations: hal_pic18f26k22.c
 * (the robot) and hal_host.c (gcc; the simulator or a test drives the "hardware"). Index 0
 * is the right wheel, 1 the left, everywhere. Arrays are in RAM (FW_DATA: sdcc's 2-byte
 * pointers instead of generic ones). */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>
#include "fw_port.h"

void hal_init(void);

/* axis link (fw_alink.h), the bus to both axis controllers: 0x100 | byte if a received
 * byte was waiting, else 0; send n bytes from p, all or nothing (1 if accepted; p must
 * stay unchanged until sent) */
uint16_t hal_al_getc(void);
uint8_t hal_al_write(const uint8_t FW_DATA *p, uint8_t n);

/* serial link: 0x100 | byte if a received byte was waiting, else 0 */
uint16_t hal_uart_getc(void);
/* send n bytes, all or nothing: 1 if accepted. The PIC sends straight from p (no copy, no
 * send ring: saves 64 B of RAM), so p must stay unchanged while hal_uart_tx_busy(). */
uint8_t hal_uart_write(const uint8_t FW_DATA *p, uint8_t n);
/* 1 while a frame given to hal_uart_write is still being sent (host: always 0) */
uint8_t hal_uart_tx_busy(void);
/* received bytes lost because the receive ring was full */
uint32_t hal_uart_rx_overflows(void);

/* critical section of the background against the timer interrupt (not nested) */
void hal_irq_disable(void);
void hal_irq_enable(void);

#endif
