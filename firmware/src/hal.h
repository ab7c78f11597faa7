/* hal.h: the hardware the application uses. Two implementations: hal_pic18f4431.c (the
 * robot) and hal_host.c (gcc; the simulator or a test drives the "hardware"). Index 0 is
 * the right wheel, 1 the left, everywhere. Arrays are in RAM (FW_DATA: sdcc's 2-byte
 * pointers instead of generic ones). */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>
#include "fw_port.h"

void hal_init(void);

/* current sensors: latest 10-bit conversions, sampled once per PWM period by the PWM
 * special-event trigger (mid-period, away from switching edges); without a new pair
 * adc[] is left as it was (the caller keeps the last one) */
void hal_adc_read(uint16_t FW_DATA *adc);

/* wheel encoders: free-running 16-bit up/down counters, positive = wheel forward */
void hal_qei_read(uint16_t FW_DATA *counts);

/* motor voltages as signed fractions of the bus voltage, Q15 (duty_q15[2]); enable = 0
 * switches the bridge off (all outputs inactive) */
void hal_pwm_write(const int16_t FW_DATA *duty_q15, uint8_t enable);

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
