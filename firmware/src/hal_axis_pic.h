/* hal_axis_pic.h: an axis board's HAL state shared with its interrupts, and the two
 * interrupt handlers in assembly (expanded in main_axis_pic.c): the link's (at 1 Mbaud a
 * byte arrives every 100 instruction cycles) and the tick's vector around the C
 * fw_axis_tick_isr(), each saving only what it changes. The link's registers are the same
 * on the 18F4431 and the 18F4520 stand-in; the tick's flag, ADC and PWM are per part. */
#ifndef HAL_AXIS_PIC_H
#define HAL_AXIS_PIC_H

#include <stdint.h>
#include "fw_port.h"

#define AX_RX_MASK 31u
extern uint8_t ax_rx_buf[AX_RX_MASK + 1u];
extern uint8_t ax_rx_tick[AX_RX_MASK + 1u];   /* fw_ax.ticks when each byte was read */
extern volatile uint8_t ax_rx_head;
extern volatile uint8_t ax_rx_tail;
extern const uint8_t FW_DATA *ax_tx_p;
extern volatile uint8_t ax_tx_n;

/* a reply is still being sent from its buffer (hal_ax_link_write would refuse another) */
#define HAL_AX_PIC_LINK_BUSY() (ax_tx_n != 0u)

/* the receive ring holds the bytes [ax_rx_tail, ax_rx_head) with the tick count of each
 * (fw_axis_poll reads it in place; the axis watchdog counts from the ticks, fw_axis.c) */

/* the link's interrupt, in assembly (sdcc's prologue and epilogue of the C version saved
 * 14 registers: ~110 cycles an entry, against ~55 here): EUSART receive into the ring with
 * the tick count, taken before the byte (a tick that comes between makes it one tick
 * early, never late; a full ring drops the byte: the link's CRC catches it), the overrun
 * restart, transmit from the reply buffer (TXIE off after the last byte), and the RS-485
 * driver (RD2) off once the last stop bit is out (TRMT). It saves the registers it uses
 * (STATUS, W, BSR, FSR0) and PCLATU, whose read at entry and write at exit mark the
 * interrupt for tools/pil/image_run.py, into ax_link_ctx (main_axis_pic.c). SFRs by
 * address, the same on the 18F4431 and the 18F4520 (access bank): PIR1 0xF9E, PIE1
 * 0xF9D, RCSTA 0xFAB, TXSTA 0xFAC, TXREG 0xFAD, RCREG 0xFAE, LATD 0xF8C. fw_ax.ticks is at
 * offset 4 of fw_ax (checked in main_axis_pic.c); the ring mask is AX_RX_MASK (31). */
#define HAL_AX_PIC_LINK_ASM() __asm__( \
    "\tMOVFF\t0xFD8, _ax_link_ctx\n\tMOVFF\t0xFE8, _ax_link_ctx+1\n\tMOVFF\t0xFE0, _ax_link_ctx+2\n" \
    "\tMOVFF\t0xFE9, _ax_link_ctx+3\n\tMOVFF\t0xFEA, _ax_link_ctx+4\n\tMOVFF\t0xFFB, _ax_link_ctx+5\n" \
    "\tBTFSS\t0xF9E, 5, 0\n\tBRA\tax_link_rx_done\n" \
    "\tMOVFF\t_ax_rx_head, 0xFE8\n" \
    "\tLFSR\t0, _ax_rx_tick\n\tMOVFF\t_fw_ax+4, 0xFEB\n" \
    "\tLFSR\t0, _ax_rx_buf\n\tMOVFF\t0xFAE, 0xFEB\n" \
    "\tINCF\t0xFE8, 0, 0\n\tANDLW\t0x1F\n" \
    "\tBANKSEL\t_ax_rx_tail\n\tCPFSEQ\t_ax_rx_tail, 1\n\tMOVFF\t0xFE8, _ax_rx_head\n" \
    "ax_link_rx_done:\n" \
    "\tBTFSS\t0xFAB, 1, 0\n\tBRA\tax_link_oe_done\n\tBCF\t0xFAB, 4, 0\n\tBSF\t0xFAB, 4, 0\n" \
    "ax_link_oe_done:\n" \
    "\tBTFSS\t0xF9D, 4, 0\n\tBRA\tax_link_tx_done\n\tBTFSS\t0xF9E, 4, 0\n\tBRA\tax_link_tx_done\n" \
    "\tMOVFF\t_ax_tx_p, 0xFE9\n\tMOVFF\t_ax_tx_p+1, 0xFEA\n\tMOVFF\t0xFEE, 0xFAD\n" \
    "\tMOVFF\t0xFE9, _ax_tx_p\n\tMOVFF\t0xFEA, _ax_tx_p+1\n" \
    "\tBANKSEL\t_ax_tx_n\n\tDECF\t_ax_tx_n, 1, 1\n\tBTFSC\t0xFD8, 2, 0\n\tBCF\t0xF9D, 4, 0\n" \
    "ax_link_tx_done:\n" \
    "\tBANKSEL\t_ax_tx_n\n\tMOVF\t_ax_tx_n, 1, 1\n\tBNZ\tax_link_de_done\n" \
    "\tBTFSC\t0xFAC, 1, 0\n\tBCF\t0xF8C, 2, 0\n" \
    "ax_link_de_done:\n" \
    "\tMOVFF\t_ax_link_ctx+5, 0xFFB\n\tMOVFF\t_ax_link_ctx+4, 0xFEA\n\tMOVFF\t_ax_link_ctx+3, 0xFE9\n" \
    "\tMOVFF\t_ax_link_ctx+2, 0xFE0\n\tMOVFF\t_ax_link_ctx+1, 0xFE8\n\tMOVFF\t_ax_link_ctx, 0xFD8\n" \
    "\tRETFIE\t0\n")
extern uint8_t ax_link_ctx[6]; /* STATUS, W, BSR, FSR0L, FSR0H, PCLATU */

/* the tick's part-specific work in the vector, around fw_axis_tick_isr() (which on the PIC
 * leaves it to the vector, hal_axis.h: HAL_AX_TICK_IO_IN_VECTOR): its flag, the ADC read
 * and the PWM write, as hal_ax_adc_read() and hal_ax_pwm_write() do on the host */
#if defined(__SDCC_PIC18F4520) || defined(__18f4520)
/* 18F4520 stand-in: Timer2 (TMR2IF, PIR1 bit 1); a conversion started in the previous
 * tick is read when GO/DONE is clear, then the next is started; CCP1 takes the duty's
 * magnitude (7 bits of it), RD3 its sign. In assembly (HAL_AX_PIC_TICK_ASM): TMR2IF is PIR1 (0xF9E) bit 1; ADCON0 0xFC2,
 * ADRESL 0xFC3, ADRESH 0xFC4; the duty's magnitude in PROD (saved by the vector), RD3
 * (LATD 0xF8C bit 3) its sign, CCPR1L (0xFBE) its high byte, 0 when the bridge is off */
#define HAL_AX_PIC_TICK_FLAG_ASM "0xF9E, 1"
#define HAL_AX_PIC_PWM_EXTERN ""
#define HAL_AX_PIC_ADC_ASM()                                                           \
    "\tBTFSC\t0xFC2, 1, 0\n\tBRA\tax_tick_adc\n"                                        \
    "\tMOVF\t0xFC4, 0, 0\n\tANDLW\t0x03\n\tMOVFF\t0xFE8, _fw_ax+16\n"                  \
    "\tMOVFF\t0xFC3, _fw_ax+15\n\tBSF\t0xFC2, 1, 0\nax_tick_adc:\n"
#define HAL_AX_PIC_PWM_ASM()                                                           \
    "\tMOVFF\t_fw_ax+10, 0xFF3\n\tMOVFF\t_fw_ax+11, 0xFF4\n"                          \
    "\tBTFSS\t0xFF4, 7, 0\n\tBRA\tax_tick_pos\n"                                         \
    "\tCOMF\t0xFF4, 1, 0\n\tNEGF\t0xFF3, 0\n\tBTFSC\t0xFD8, 2, 0\n\tINCF\t0xFF4, 1, 0\n" \
    "\tBSF\t0xF8C, 3, 0\n\tBRA\tax_tick_sgn\n"                                           \
    "ax_tick_pos:\n\tBCF\t0xF8C, 3, 0\nax_tick_sgn:\n"                                         \
    "\tMOVF\t0xFF4, 0, 0\n\tBANKSEL\t(_fw_ax+1)\n\tMOVF\t(_fw_ax+1), 1, 1\n"            \
    "\tBTFSC\t0xFD8, 2, 0\n\tMOVLW\t0x00\n\tMOVWF\t0xFBE, 0\n"
#else
/* 18F4431: the PWM time base (PTIF, PIR3 bit 4); the conversion of the special-event
 * trigger when the FIFO is not empty (BFEMT clear); each leg's complementary pair around
 * half duty, the outputs forced inactive when off */
#define HAL_AX_HALF_DUTY ((uint16_t)FW_PWM_DUTY_FULL / 2u)
/* in assembly (HAL_AX_PIC_TICK_ASM): PTIF is PIR3 (0xFA4) bit 4; BFEMT ADCON1
 * (0xFC1) bit 3, ADRESH 0xFC4 read before ADRESL 0xFC3; the duty
 * times HAL_AX_HALF_DUTY with fw_mul16_isr, bits 15..30 of the product (>> 15) taken by
 * one left shift of its upper three bytes into PROD, a = half + that, b = full - a: PDC0L/H (0xF79/0xF78), PDC1L/H
 * (0xF77/0xF76) and OVDCOND (0xF6B) outside the access bank, so by MOVFF */
#define HAL_AX_S_(x) #x
#define HAL_AX_S(x) HAL_AX_S_(x)
#define HAL_AX_FULL_ASM "(" HAL_AX_S(FW_PWM_DUTY_FULL) ")"
#define HAL_AX_PIC_TICK_FLAG_ASM "0xFA4, 4"
#define HAL_AX_PIC_PWM_EXTERN "\textern\t_fw_mul16_isr\n"
#define HAL_AX_PIC_ADC_ASM()                                                           \
    "\tBTFSC\t0xFC1, 3, 0\n\tBRA\tax_tick_adc\n"                                        \
    "\tMOVF\t0xFC4, 0, 0\n\tANDLW\t0x03\n\tMOVFF\t0xFE8, _fw_ax+16\n"                  \
    "\tMOVFF\t0xFC3, _fw_ax+15\nax_tick_adc:\n"
#define HAL_AX_PIC_PWM_ASM()                                                           \
    "\tMOVFF\t_fw_ax+10, _fw_mul_isr_s\n\tMOVFF\t_fw_ax+11, _fw_mul_isr_s+1\n"          \
    "\tMOVLW\tLOW(" HAL_AX_FULL_ASM "/2)\n\tMOVFF\t0xFE8, _fw_mul_isr_s+2\n"             \
    "\tMOVLW\tHIGH(" HAL_AX_FULL_ASM "/2)\n\tMOVFF\t0xFE8, _fw_mul_isr_s+3\n"            \
    "\tCALL\t_fw_mul16_isr\n\tBANKSEL\t_fw_mul_isr_s\n"                                \
    "\tRLCF\t_fw_mul_isr_s+5, 0, 1\n\tRLCF\t_fw_mul_isr_s+6, 0, 1\n\tMOVWF\t0xFF3, 0\n"  \
    "\tRLCF\t_fw_mul_isr_s+7, 0, 1\n\tMOVWF\t0xFF4, 0\n"                                \
    "\tMOVLW\tLOW(" HAL_AX_FULL_ASM "/2)\n\tADDWF\t0xFF3, 1, 0\n"                       \
    "\tMOVLW\tHIGH(" HAL_AX_FULL_ASM "/2)\n\tADDWFC\t0xFF4, 1, 0\n"                     \
    "\tMOVFF\t0xFF3, 0xF79\n\tMOVFF\t0xFF4, 0xF78\n"                                    \
    "\tMOVF\t0xFF3, 0, 0\n\tSUBLW\tLOW" HAL_AX_FULL_ASM "\n\tMOVFF\t0xFE8, 0xF77\n"     \
    "\tMOVLW\tHIGH" HAL_AX_FULL_ASM "\n\tSUBFWB\t0xFF4, 0, 0\n\tMOVFF\t0xFE8, 0xF76\n"   \
    "\tMOVLW\t0x0F\n\tBANKSEL\t(_fw_ax+1)\n\tMOVF\t(_fw_ax+1), 1, 1\n"                 \
    "\tBTFSC\t0xFD8, 2, 0\n\tMOVLW\t0x00\n\tMOVFF\t0xFE8, 0xF6B\n"
#endif

/* the tick's interrupt, in assembly around the C fw_axis_tick_isr() (sdcc's prologue and
 * epilogue of the C vector saved 14 registers, ~60 cycles, and its flag, ADC and PWM code
 * took ~50): the tick's flag, the ADC read (HAL_AX_PIC_ADC_ASM), fw_axis_tick_isr(), the
 * PWM write (HAL_AX_PIC_PWM_ASM), and the overrun count when the next tick came first; what
 * they do is what hal_ax_adc_read() and hal_ax_pwm_write() do on the host. It saves what
 * fw_axis_tick_isr() and its callees change without restoring (STATUS, W, BSR, FSR0,
 * PROD: sdcc's functions save the r0x registers and FSR2L they use, the current loop and
 * the multiply save BSR, none writes PCLATH, PCLATU or TBLPTR) and PCLATU, the marker of
 * tools/pil/image_run.py, into ax_tick_ctx. fw_ax's fields by offset (checked in
 * main_axis_pic.c): on 1, duty 10, overruns 12, adc 15. */
#define HAL_AX_PIC_TICK_ASM() __asm__( \
    "\textern\t_fw_axis_tick_isr\n" HAL_AX_PIC_PWM_EXTERN \
    "\tMOVFF\t0xFD8, _ax_tick_ctx\n\tMOVFF\t0xFE8, _ax_tick_ctx+1\n\tMOVFF\t0xFE0, _ax_tick_ctx+2\n" \
    "\tMOVFF\t0xFE9, _ax_tick_ctx+3\n\tMOVFF\t0xFEA, _ax_tick_ctx+4\n\tMOVFF\t0xFF3, _ax_tick_ctx+5\n" \
    "\tMOVFF\t0xFF4, _ax_tick_ctx+6\n\tMOVFF\t0xFFB, _ax_tick_ctx+7\n" \
    "\tBTFSS\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n\tBRA\tax_tick_out\n" \
    "\tBCF\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n" \
    HAL_AX_PIC_ADC_ASM() \
    "\tCALL\t_fw_axis_tick_isr\n" \
    HAL_AX_PIC_PWM_ASM() \
    "\tBTFSS\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n\tBRA\tax_tick_out\n" \
    "\tBANKSEL\t(_fw_ax+12)\n\tINCF\t(_fw_ax+12), 1, 1\n" \
    "\tBANKSEL\t(_fw_ax+13)\n\tBTFSC\t0xFD8, 2, 0\n\tINCF\t(_fw_ax+13), 1, 1\n" \
    "ax_tick_out:\n" \
    "\tMOVFF\t_ax_tick_ctx+7, 0xFFB\n\tMOVFF\t_ax_tick_ctx+6, 0xFF4\n\tMOVFF\t_ax_tick_ctx+5, 0xFF3\n" \
    "\tMOVFF\t_ax_tick_ctx+4, 0xFEA\n\tMOVFF\t_ax_tick_ctx+3, 0xFE9\n\tMOVFF\t_ax_tick_ctx+2, 0xFE0\n" \
    "\tMOVFF\t_ax_tick_ctx+1, 0xFE8\n\tMOVFF\t_ax_tick_ctx, 0xFD8\n" \
    "\tRETFIE\t0\n")
extern uint8_t ax_tick_ctx[8]; /* STATUS, W, BSR, FSR0L, FSR0H, PRODL, PRODH, PCLATU */

/* which interrupt goes to which vector (main_axis_pic.c). 18F4431: the link high (a byte
 * every 10 us must not wait behind the current loop), the tick low. The 18F4520 stand-in:
 * the tick high and the link low at 125 kbaud (a byte every 80 us: the EUSART's 2-byte
 * FIFO outlasts the tick), because gpsim garbles received bytes when a high-priority
 * receive interrupt preempts a low-priority one (checked with a small program: 0x40 read
 * as the byte before) */
#if defined(__SDCC_PIC18F4520) || defined(__18f4520)
#define HAL_AX_TICK_HIGH 1
#else
#define HAL_AX_TICK_HIGH 0
#endif

#endif
