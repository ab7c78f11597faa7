/* hal_axis.h: the hardware of an axis controller (one wheel). Implementations:
 * hal_axis_pic18f4431.c (power PWM, QEI, ADC, EUSART), hal_axis_pic18f4520.c (the gpsim
 * stand-in: CCP PWM, a Timer0 counter for the encoder, ADC, EUSART) and the host's
 * (fw_host_api.c). */
#ifndef HAL_AXIS_H
#define HAL_AXIS_H

#include <stdint.h>
#include "fw_port.h"

#define HAL_AX_ID_WHEEL 0x01u   /* 1: left wheel (axis 1), 0: right (axis 0) */
#define HAL_AX_ID_REVERSE 0x02u /* the motor turns backwards for a forward wheel */

/* PIC: the tick's interrupt vector reads the ADC and writes the PWM in line around
 * fw_axis_tick_isr() (hal_axis_pic.h), so that the tick calls no HAL routine; the host
 * calls hal_ax_adc_read() and hal_ax_pwm_write() from fw_axis_tick_isr() */
#if defined(__SDCC_pic16)
#define HAL_AX_TICK_IO_IN_VECTOR 1
#else
#define HAL_AX_TICK_IO_IN_VECTOR 0
#endif

void hal_ax_init(void);
/* wheel index and direction, read once at reset (strap pins / EEPROM) */
uint8_t hal_ax_id(void);
#if !HAL_AX_TICK_IO_IN_VECTOR
/* the latest 10-bit current conversion; without a new one *adc is left as it was */
void hal_ax_adc_read(uint16_t FW_DATA *adc);
/* motor voltage as a signed Q15 fraction of the bus; enable = 0: bridge off */
void hal_ax_pwm_write(int16_t duty_q15, uint8_t enable);
#endif
/* free-running 16-bit encoder counter, + = motor forward */
uint16_t hal_ax_qei_read(void);
/* axis link: 0x100 | byte if one was waiting, else 0 (host; on the PIC the background
 * reads the link interrupt's ring in place, with each byte's tick count, hal_axis_pic.h);
 * send n bytes from p (kept until sent) */
#if !HAL_AX_TICK_IO_IN_VECTOR
uint16_t hal_ax_link_getc(void);
#endif
void hal_ax_link_write(const uint8_t FW_DATA *p, uint8_t n);
void hal_ax_irq_disable(void);
void hal_ax_irq_enable(void);

#endif
