/* hal_axis_pic.h: an axis board's HAL state shared with its interrupts, and the two
 * interrupt handlers in assembly (expanded in main_axis_pic.c): the link's (at 1 Mbaud a
 * byte arrives every 100 instruction cycles) and the tick's vector around the C
 * fw_axis_tick_isr(), each saving only what it changes. The link's registers are the same
 * on the 18F4431 and the 18F4520 stand-in; the tick's flag, ADC and PWM are per part. */
#ifndef HAL_AXIS_PIC_H
#define HAL_AXIS_PIC_H

#include <stdint.h>
#include "fw_port.h"
#include "fw_config.h"
#include "fw_formats.h"

#define HAL_AX_S_(x) #x
#define HAL_AX_S(x) HAL_AX_S_(x)

#define AX_RX_MASK 31u
extern uint8_t ax_rx_buf[AX_RX_MASK + 1u];
extern uint8_t ax_rx_tick[AX_RX_MASK + 1u];   /* fw_ax.ticks when each byte was read */
/* the link interrupt's block, the ring's tail and the send count in the access bank (below
 * 0x60 on both parts, above sdcc's own registers, which gplink places around them): the
 * interrupt reaches them without BSR, so the low-priority one need not save it */
#define HAL_AX_ACS_LINK_CTX 0x58
#define HAL_AX_ACS_RX_TAIL 0x5D
#define HAL_AX_ACS_TX_N 0x5E
extern volatile uint8_t ax_rx_head;
extern volatile uint8_t __at(HAL_AX_ACS_RX_TAIL) ax_rx_tail;
extern const uint8_t FW_DATA *ax_tx_p;
extern volatile uint8_t __at(HAL_AX_ACS_TX_N) ax_tx_n;

/* a reply is still being sent from its buffer (hal_ax_link_write would refuse another) */
#define HAL_AX_PIC_LINK_BUSY() (ax_tx_n != 0u)

/* the receive ring holds the bytes [ax_rx_tail, ax_rx_head) with the tick count of each
 * (fw_axis_poll reads it in place; the axis watchdog counts from the ticks, fw_axis.c) */

/* which interrupt goes to which vector (main_axis_pic.c). 18F4431: the link high (a byte
 * every 10 us must not wait behind the current loop), the tick low. The 18F4520 stand-in:
 * the tick high and the link low at 250 kbaud (a byte every 40 us: the EUSART's 2-byte
 * FIFO outlasts the tick), because gpsim garbles received bytes when a high-priority
 * receive interrupt preempts a low-priority one (checked with a small program: 0x40 read
 * as the byte before) */
#if defined(__SDCC_PIC18F4520) || defined(__18f4520)
#define HAL_AX_TICK_HIGH 1
#else
#define HAL_AX_TICK_HIGH 0
#endif

/* the save and restore of each interrupt: the high-priority one returns by RETFIE 1, the
 * hardware restoring W, STATUS and BSR from its shadow registers (a high-priority interrupt
 * is never preempted, so its shadows stay its own; the low-priority one, which the high one
 * may preempt, saves them itself); each saves the other registers it changes. The first
 * save writes slot 0 of the handler's block and the last restore reads it: the entry and
 * exit that tools/pil/image_run.py logs (no other code touches the blocks). Link: FSR0
 * (slots 0-1), low priority also STATUS and W (2-3; it leaves BSR alone: its variables are
 * in the access bank). Tick: PROD (slots 0-1), low priority also STATUS, W, BSR (2-4). */
#if HAL_AX_TICK_HIGH
#define HAL_AX_TICK_SAVE3_ASM ""
#define HAL_AX_TICK_REST3_ASM ""
#define HAL_AX_TICK_RETFIE_ASM "\tRETFIE\t1\n"
#define HAL_AX_LINK_SAVE3_ASM "\tMOVFF\t0xFD8, _ax_link_ctx+2\n\tMOVWF\t_ax_link_ctx+3, 0\n"
#define HAL_AX_LINK_REST3_ASM "\tMOVF\t_ax_link_ctx+3, 0, 0\n\tMOVFF\t_ax_link_ctx+2, 0xFD8\n"
#define HAL_AX_LINK_RETFIE_ASM "\tRETFIE\t0\n"
#else
#define HAL_AX_TICK_SAVE3_ASM                                                          \
    "\tMOVFF\t0xFD8, _ax_tick_ctx+2\n\tMOVFF\t0xFE8, _ax_tick_ctx+3\n\tMOVFF\t0xFE0, _ax_tick_ctx+4\n"
#define HAL_AX_TICK_REST3_ASM                                                          \
    "\tMOVFF\t_ax_tick_ctx+4, 0xFE0\n\tMOVFF\t_ax_tick_ctx+3, 0xFE8\n\tMOVFF\t_ax_tick_ctx+2, 0xFD8\n"
#define HAL_AX_TICK_RETFIE_ASM "\tRETFIE\t0\n"
#define HAL_AX_LINK_SAVE3_ASM ""
#define HAL_AX_LINK_REST3_ASM ""
#define HAL_AX_LINK_RETFIE_ASM "\tRETFIE\t1\n"
#endif

/* the link's interrupt, in assembly (sdcc's prologue and epilogue of the C version saved
 * 14 registers: ~110 cycles an entry): EUSART receive into the ring with
 * the tick count, taken before the byte (a tick that comes between makes it one tick
 * early, never late; a full ring drops the byte: the link's CRC catches it), the overrun
 * restart, transmit from the reply buffer (TXIE off after the last byte) and, while
 * nothing is being sent, the RS-485 driver (RD2) off once the last stop bit is out (TRMT).
 * It saves what it changes (FSR0; STATUS and W at low priority, above) into ax_link_ctx
 * (the HAL's). SFRs by
 * address, the same on the 18F4431 and the 18F4520 (access bank): PIR1 0xF9E, PIE1
 * 0xF9D, RCSTA 0xFAB, TXSTA 0xFAC, TXREG 0xFAD, RCREG 0xFAE, LATD 0xF8C. fw_ax.ticks is at
 * offset 4 of fw_ax (checked in main_axis_pic.c); the ring mask is AX_RX_MASK (31). */
#define HAL_AX_PIC_LINK_ASM() __asm__( \
    "\tMOVFF\t0xFE9, _ax_link_ctx\n\tMOVFF\t0xFEA, _ax_link_ctx+1\n" HAL_AX_LINK_SAVE3_ASM \
    "\tBTFSS\t0xF9E, 5, 0\n\tBRA\tax_link_rx_done\n" \
    "\tMOVFF\t_ax_rx_head, 0xFE8\n" \
    "\tLFSR\t0, _ax_rx_tick\n\tMOVFF\t_fw_ax+4, 0xFEB\n" \
    "\tLFSR\t0, _ax_rx_buf\n\tMOVFF\t0xFAE, 0xFEB\n" \
    "\tINCF\t0xFE8, 0, 0\n\tANDLW\t0x1F\n" \
    "\tCPFSEQ\t_ax_rx_tail, 0\n\tMOVFF\t0xFE8, _ax_rx_head\n" \
    "ax_link_rx_done:\n" \
    "\tBTFSC\t0xFAB, 1, 0\n\tBRA\tax_link_oe\n" \
    "ax_link_oe_done:\n" \
    "\tBTFSS\t0xF9D, 4, 0\n\tBRA\tax_link_idle\n\tBTFSS\t0xF9E, 4, 0\n\tBRA\tax_link_out\n" \
    "\tMOVFF\t_ax_tx_p, 0xFE9\n\tMOVFF\t_ax_tx_p+1, 0xFEA\n\tMOVFF\t0xFEE, 0xFAD\n" \
    "\tMOVFF\t0xFE9, _ax_tx_p\n\tMOVFF\t0xFEA, _ax_tx_p+1\n" \
    "\tDECF\t_ax_tx_n, 1, 0\n\tBTFSC\t0xFD8, 2, 0\n\tBCF\t0xF9D, 4, 0\n" \
    "\tBRA\tax_link_out\n" \
    "ax_link_oe:\n\tBCF\t0xFAB, 4, 0\n\tBSF\t0xFAB, 4, 0\n\tBRA\tax_link_oe_done\n" \
    "ax_link_idle:\n" \
    "\tMOVF\t_ax_tx_n, 1, 0\n\tBNZ\tax_link_out\n" \
    "\tBTFSC\t0xFAC, 1, 0\n\tBCF\t0xF8C, 2, 0\n" \
    "ax_link_out:\n" \
    HAL_AX_LINK_REST3_ASM "\tMOVFF\t_ax_link_ctx+1, 0xFEA\n\tMOVFF\t_ax_link_ctx, 0xFE9\n" \
    HAL_AX_LINK_RETFIE_ASM)
extern uint8_t __at(HAL_AX_ACS_LINK_CTX) ax_link_ctx[4]; /* FSR0L, FSR0H; STATUS, W (low priority) */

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
/* the encoder (hal_ax_qei_read) into ax_rq_w[2..3]: TMR0L (0xFD6) first, which latches
 * TMR0H (0xFD7) */
#define HAL_AX_PIC_QEI_ASM() "\tMOVFF\t0xFD6, _ax_rq_w+2\n\tMOVFF\t0xFD7, _ax_rq_w+3\n"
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
#define HAL_AX_FULL_ASM "(" HAL_AX_S(FW_PWM_DUTY_FULL) ")"
#define HAL_AX_PIC_TICK_FLAG_ASM "0xFA4, 4"
#define HAL_AX_PIC_PWM_EXTERN "\textern\t_fw_mul16_isr\n"
#define HAL_AX_PIC_ADC_ASM()                                                           \
    "\tBTFSC\t0xFC1, 3, 0\n\tBRA\tax_tick_adc\n"                                        \
    "\tMOVF\t0xFC4, 0, 0\n\tANDLW\t0x03\n\tMOVFF\t0xFE8, _fw_ax+16\n"                  \
    "\tMOVFF\t0xFC3, _fw_ax+15\nax_tick_adc:\n"
/* the encoder (hal_ax_qei_read) into ax_rq_w[2..3]: POSCNTH (0xF67), POSCNTL (0xF66),
 * again while the high byte moved (no latch) */
#define HAL_AX_PIC_QEI_ASM()                                                           \
    "ax_rq_qei:\n\tMOVFF\t0xF67, _ax_rq_w+3\n\tMOVFF\t0xF66, _ax_rq_w+2\n"             \
    "\tMOVFF\t0xF67, 0xFE8\n\tBANKSEL\t_ax_rq_w\n\tCPFSEQ\t_ax_rq_w+3, 1\n\tBRA\tax_rq_qei\n"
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

/* the RS-485 driver (RD2, LATD 0xF8C bit 2) off at the first tick after a reply's last
 * stop bit: nothing left to send (ax_tx_n 0) and the shift register empty (TXSTA 0xFAC,
 * TRMT bit 1). The link interrupt switches it off too, but it runs only when a byte comes
 * in, which on the request pair is the next request's: until then this axis's driver held
 * the shared reply pair through the other axis's slot. */
#define HAL_AX_PIC_DRIVER_OFF_ASM \
    "\tMOVF\t_ax_tx_n, 1, 0\n\tBNZ\tax_tick_de\n\tBTFSC\t0xFAC, 1, 0\n\tBCF\t0xF8C, 2, 0\nax_tick_de:\n"

/* the tick's interrupt, in assembly around the C fw_axis_tick_isr() (sdcc's prologue and
 * epilogue of the C vector saved 14 registers, ~60 cycles, and its flag, ADC and PWM code
 * took ~50): the tick's flag, the ADC read (HAL_AX_PIC_ADC_ASM), fw_axis_tick_isr(), the
 * PWM write (HAL_AX_PIC_PWM_ASM), and the overrun count when the next tick came first; what
 * they do is what hal_ax_adc_read() and hal_ax_pwm_write() do on the host. It saves what
 * fw_axis_tick_isr() and the 18F4431's multiply change (PROD; STATUS, W, BSR at low
 * priority, above; neither uses an FSR, the stack, PCLATH or TBLPTR: the current loop is
 * the fixed-address rendering in line and the reply's start is in line too) into
 * ax_tick_ctx. fw_ax's fields by offset (checked in main_axis_pic.c): on 1, duty 10,
 * overruns 12, adc 15. */
#define HAL_AX_PIC_TICK_ASM() __asm__( \
    HAL_AX_PIC_PWM_EXTERN \
    "\tMOVFF\t0xFF3, _ax_tick_ctx\n\tMOVFF\t0xFF4, _ax_tick_ctx+1\n" HAL_AX_TICK_SAVE3_ASM \
    "\tBTFSS\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n\tBRA\tax_tick_out\n" \
    "\tBCF\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n" \
    HAL_AX_PIC_ADC_ASM() \
    "\tCALL\t_fw_axis_tick_isr\n" \
    HAL_AX_PIC_PWM_ASM() \
    HAL_AX_PIC_DRIVER_OFF_ASM \
    "\tBTFSS\t" HAL_AX_PIC_TICK_FLAG_ASM ", 0\n\tBRA\tax_tick_out\n" \
    "\tBANKSEL\t(_fw_ax+12)\n\tINCF\t(_fw_ax+12), 1, 1\n" \
    "\tBANKSEL\t(_fw_ax+13)\n\tBTFSC\t0xFD8, 2, 0\n\tINCF\t(_fw_ax+13), 1, 1\n" \
    "ax_tick_out:\n" \
    HAL_AX_TICK_REST3_ASM "\tMOVFF\t_ax_tick_ctx+1, 0xFF4\n\tMOVFF\t_ax_tick_ctx, 0xFF3\n" \
    HAL_AX_TICK_RETFIE_ASM)
extern uint8_t ax_tick_ctx[5]; /* PRODL, PRODH; STATUS, W, BSR (low priority) */

/* fw_axis_tick_isr() on the PIC, in assembly (main_axis_pic.c; the host's is the C of
 * fw_axis.c, which it does step for step): ticks++, i_meas from the ADC, the axis watchdog,
 * the current loop (WMR_CURRENT_LOOP_1_AT_ASM of the generated wmr_asm16.h: the code of
 * wmr_current_loop_1 with the arguments at the fixed addresses below, in line: no CALL, no
 * pushed addresses, no FSR) or bridge off, the duty to Q15, the reply's slot (what
 * hal_ax_link_write does, in line). Its constants are
 * gpasm expressions of fw_config.h's and the formats' integers (HAL_AX_S: each must be a
 * plain integer literal there, or gpasm stops the build):
 *   i_meas = (v MUL + 2^(SHR-1)) >> SHR with v = adc - ZERO clamped first to where the
 *   result fits int16 (u = v ^ 0x8000 against U_HI/U_LO, as in fw_axis.c), else INT16_MAX /
 *   INT16_MIN; v MUL by MULLW (v signed, MUL < 2^15 unsigned: the high byte's sign
 *   corrected by subtracting MUL << 16), rounded, then bytes SHR / 8 .. + 2 shifted right
 *   by SHR % 8 (at most 7, so 24 bits hold the 16 taken);
 *   duty = du << (15 - F) saturated, F the duty's fractional bits.
 * It changes W, STATUS, BSR and PROD (saved by the vector), no FSR. fw_ax and ax_tick_w
 * are each one udata section, which gplink
 * places inside one bank region of the linker script (DATABANK gpr0, gpr1, ...), so one
 * BANKSEL reaches every field. fw_ax's fields by offset (checked in main_axis_pic.c):
 * kick 0, on 1, tripped 2, tx_wait 3, ticks 4, stamp 5, i_ref 6, i_meas 8, duty 10, age 14,
 * adc 15, integ 17, tx HAL_AX_TX_OFF. ax_tick_w: v 0-1, v's high byte ^ 0x80 2, the
 * product 3-6. The loop's duty du is written into fw_ax.duty and shifted to Q15 there (the
 * flipped high byte of its bound check in PRODH). */
#define HAL_AX_TX_OFF 51
/* the current loop's arguments (integ_next written over integ: their formats agree) */
#define WMR_CURRENT_LOOP_1_AT_I_REF "(_fw_ax+6)"
#define WMR_CURRENT_LOOP_1_AT_I_MEAS "(_fw_ax+8)"
#define WMR_CURRENT_LOOP_1_AT_INTEG "(_fw_ax+17)"
#define WMR_CURRENT_LOOP_1_AT_DUTY "(_fw_ax+10)"     /* shifted to Q15 in place */
#define WMR_CURRENT_LOOP_1_AT_INTEG_NEXT "(_fw_ax+17)"
#define HAL_AX_ZERO_A HAL_AX_S(FW_ADC_ZERO)
#define HAL_AX_MUL_A HAL_AX_S(FW_K_ADC_MUL_0)
#define HAL_AX_SHR_A HAL_AX_S(FW_K_ADC_SHR_0)
#define HAL_AX_TO_A "(2*" HAL_AX_S(FW_MOTION_DIV) ")"
#define HAL_AX_DSHL_A "(15-" HAL_AX_S(WMR_CURRENT_LOOP_1_DUTY_FRAC_0) ")"
#define HAL_AX_UHI_A "(0x8000+(((0x7FFF<<" HAL_AX_SHR_A ")+(1<<(" HAL_AX_SHR_A "-1))-1)/" HAL_AX_MUL_A "))"
#define HAL_AX_ULO_A "(0x8000-(((0x8000<<" HAL_AX_SHR_A ")+(1<<(" HAL_AX_SHR_A "-1)))/" HAL_AX_MUL_A "))"
#define HAL_AX_RND_A "(1<<(" HAL_AX_SHR_A "-1))"
#define HAL_AX_DHI_A "(0x8000|(0x7FFF>>" HAL_AX_DSHL_A "))"
#define HAL_AX_DLO_A "(0x8000-(0x8000>>" HAL_AX_DSHL_A "))"
#if (FW_K_ADC_MUL_0 < 1) || (FW_K_ADC_MUL_0 > 32767) || (FW_K_ADC_SHR_0 < 1) || (FW_K_ADC_SHR_0 > 15)
#error "the tick's assembly takes an ADC multiplier of 1..32767 and a shift of 1..15"
#endif
#if WMR_CURRENT_LOOP_1_INTEG_NEXT_FRAC_0 != WMR_CURRENT_LOOP_1_INTEG_FRAC_0
#error "the tick's assembly writes integ_next over integ: their formats must agree"
#endif
/* v MUL: the partial products of MUL's low byte only when it is not 0; vL LOW(MUL) sets
 * bytes 0-1 (or they are cleared), vH HIGH(MUL) sets bytes 2-3, the cross products are
 * added at byte 1 */
#if (FW_K_ADC_MUL_0 & 0xFF) == 0
#define HAL_AX_MUL_A_() "\tCLRF\t_ax_tick_w+3, 1\n\tCLRF\t_ax_tick_w+4, 1\n"
#define HAL_AX_MUL_B_() ""
#else
#define HAL_AX_MUL_A_()                                                                \
    "\tMOVF\t_ax_tick_w, 0, 1\n\tMULLW\tLOW(" HAL_AX_MUL_A ")\n"                         \
    "\tMOVF\t0xFF3, 0, 0\n\tMOVWF\t_ax_tick_w+3, 1\n\tMOVF\t0xFF4, 0, 0\n\tMOVWF\t_ax_tick_w+4, 1\n"
#define HAL_AX_MUL_B_()                                                                \
    "\tMOVF\t_ax_tick_w+1, 0, 1\n\tMULLW\tLOW(" HAL_AX_MUL_A ")\n"                       \
    "\tMOVF\t0xFF3, 0, 0\n\tADDWF\t_ax_tick_w+4, 1, 1\n\tMOVF\t0xFF4, 0, 0\n\tADDWFC\t_ax_tick_w+5, 1, 1\n" \
    "\tMOVLW\t0x00\n\tADDWFC\t_ax_tick_w+6, 1, 1\n"
#endif
#define HAL_AX_IMEAS_MUL_A()                                                           \
    HAL_AX_MUL_A_()                                                                    \
    "\tMOVF\t_ax_tick_w+1, 0, 1\n\tMULLW\tHIGH(" HAL_AX_MUL_A ")\n"                      \
    "\tMOVF\t0xFF3, 0, 0\n\tMOVWF\t_ax_tick_w+5, 1\n\tMOVF\t0xFF4, 0, 0\n\tMOVWF\t_ax_tick_w+6, 1\n" \
    "\tMOVF\t_ax_tick_w, 0, 1\n\tMULLW\tHIGH(" HAL_AX_MUL_A ")\n"                        \
    "\tMOVF\t0xFF3, 0, 0\n\tADDWF\t_ax_tick_w+4, 1, 1\n\tMOVF\t0xFF4, 0, 0\n\tADDWFC\t_ax_tick_w+5, 1, 1\n" \
    "\tMOVLW\t0x00\n\tADDWFC\t_ax_tick_w+6, 1, 1\n"                                     \
    HAL_AX_MUL_B_()                                                                    \
    "\tBTFSS\t_ax_tick_w+1, 7, 1\n\tBRA\tax_tick_vpos\n"                                 \
    "\tMOVLW\tLOW(" HAL_AX_MUL_A ")\n\tSUBWF\t_ax_tick_w+5, 1, 1\n"                     \
    "\tMOVLW\tHIGH(" HAL_AX_MUL_A ")\n\tSUBWFB\t_ax_tick_w+6, 1, 1\n"                   \
    "ax_tick_vpos:\n"                                                                  \
    "\tMOVLW\tLOW(" HAL_AX_RND_A ")\n\tADDWF\t_ax_tick_w+3, 1, 1\n"                     \
    "\tMOVLW\tHIGH(" HAL_AX_RND_A ")\n\tADDWFC\t_ax_tick_w+4, 1, 1\n"                   \
    "\tMOVLW\t0x00\n\tADDWFC\t_ax_tick_w+5, 1, 1\n\tADDWFC\t_ax_tick_w+6, 1, 1\n"
/* the three bytes from SHR / 8 on, shifted right by SHR % 8 (the bits shifted in at the
 * top are above the 16 taken) */
#if FW_K_ADC_SHR_0 >= 8
#define HAL_AX_B0 "_ax_tick_w+4"
#define HAL_AX_B1 "_ax_tick_w+5"
#define HAL_AX_B2 "_ax_tick_w+6"
#else
#define HAL_AX_B0 "_ax_tick_w+3"
#define HAL_AX_B1 "_ax_tick_w+4"
#define HAL_AX_B2 "_ax_tick_w+5"
#endif
#define HAL_AX_ASR1 "\tRRCF\t" HAL_AX_B2 ", 1, 1\n\tRRCF\t" HAL_AX_B1 ", 1, 1\n\tRRCF\t" HAL_AX_B0 ", 1, 1\n"
#define HAL_AX_ASR2 HAL_AX_ASR1 HAL_AX_ASR1
#define HAL_AX_ASR4 HAL_AX_ASR2 HAL_AX_ASR2
#if (FW_K_ADC_SHR_0 & 1) != 0
#define HAL_AX_ASR_B0 HAL_AX_ASR1
#else
#define HAL_AX_ASR_B0 ""
#endif
#if (FW_K_ADC_SHR_0 & 2) != 0
#define HAL_AX_ASR_B1 HAL_AX_ASR2
#else
#define HAL_AX_ASR_B1 ""
#endif
#if (FW_K_ADC_SHR_0 & 4) != 0
#define HAL_AX_ASR_B2 HAL_AX_ASR4
#else
#define HAL_AX_ASR_B2 ""
#endif
/* du << (15 - F) once it is known to fit: by bits of the shift */
#define HAL_AX_SHL1 "\tBCF\t0xFD8, 0, 0\n\tRLCF\t_fw_ax+10, 1, 1\n\tRLCF\t_fw_ax+11, 1, 1\n"
#define HAL_AX_SHL2 HAL_AX_SHL1 HAL_AX_SHL1
#define HAL_AX_SHL4 HAL_AX_SHL2 HAL_AX_SHL2
#define AX_DSHL_N (15 - WMR_CURRENT_LOOP_1_DUTY_FRAC_0)
#if (AX_DSHL_N & 1) != 0
#define HAL_AX_SHL_B0 HAL_AX_SHL1
#else
#define HAL_AX_SHL_B0 ""
#endif
#if (AX_DSHL_N & 2) != 0
#define HAL_AX_SHL_B1 HAL_AX_SHL2
#else
#define HAL_AX_SHL_B1 ""
#endif
#if (AX_DSHL_N & 4) != 0
#define HAL_AX_SHL_B2 HAL_AX_SHL4
#else
#define HAL_AX_SHL_B2 ""
#endif
#if (AX_DSHL_N & 8) != 0
#define HAL_AX_SHL_B3 "\tMOVFF\t_fw_ax+10, _fw_ax+11\n\tCLRF\t_fw_ax+10, 1\n"
#else
#define HAL_AX_SHL_B3 ""
#endif
#define HAL_AX_PIC_TICK_BODY_ASM() __asm__( \
    "\textern\t_wmr__v_current_loop_1\n" \
    "\tBANKSEL\t_fw_ax\n\tINCF\t_fw_ax+4, 1, 1\n" \
    "\tMOVLW\tLOW(" HAL_AX_ZERO_A ")\n\tSUBWF\t_fw_ax+15, 0, 1\n\tMOVWF\t0xFF3, 0\n" \
    "\tMOVLW\tHIGH(" HAL_AX_ZERO_A ")\n\tSUBWFB\t_fw_ax+16, 0, 1\n" \
    "\tBANKSEL\t_ax_tick_w\n\tMOVWF\t_ax_tick_w+1, 1\n\tXORLW\t0x80\n\tMOVWF\t_ax_tick_w+2, 1\n" \
    "\tMOVFF\t0xFF3, _ax_tick_w\n" \
    "\tMOVF\t_ax_tick_w, 0, 1\n\tSUBLW\tLOW(" HAL_AX_UHI_A ")\n" \
    "\tMOVLW\tHIGH(" HAL_AX_UHI_A ")\n\tSUBFWB\t_ax_tick_w+2, 0, 1\n\tBNC\tax_tick_imax\n" \
    "\tMOVLW\tLOW(" HAL_AX_ULO_A ")\n\tSUBWF\t_ax_tick_w, 0, 1\n" \
    "\tMOVLW\tHIGH(" HAL_AX_ULO_A ")\n\tSUBWFB\t_ax_tick_w+2, 0, 1\n\tBNC\tax_tick_imin\n" \
    HAL_AX_IMEAS_MUL_A() HAL_AX_ASR_B0 HAL_AX_ASR_B1 HAL_AX_ASR_B2 \
    "\tMOVFF\t" HAL_AX_B0 ", _fw_ax+8\n\tMOVFF\t" HAL_AX_B1 ", _fw_ax+9\n" \
    "\tBANKSEL\t_fw_ax\n\tBRA\tax_tick_wd\n" \
    "ax_tick_imax:\n\tBANKSEL\t_fw_ax\n\tSETF\t_fw_ax+8, 1\n\tMOVLW\t0x7F\n\tMOVWF\t_fw_ax+9, 1\n\tBRA\tax_tick_wd\n" \
    "ax_tick_imin:\n\tBANKSEL\t_fw_ax\n\tCLRF\t_fw_ax+8, 1\n\tMOVLW\t0x80\n\tMOVWF\t_fw_ax+9, 1\n" \
    "ax_tick_wd:\n" \
    "\tMOVF\t_fw_ax, 0, 1\n\tBZ\tax_tick_nokick\n" \
    "\tCLRF\t_fw_ax, 1\n\tMOVF\t_fw_ax+5, 0, 1\n\tSUBWF\t_fw_ax+4, 0, 1\n\tMOVWF\t_fw_ax+14, 1\n\tBRA\tax_tick_age\n" \
    "ax_tick_nokick:\n" \
    "\tMOVLW\t" HAL_AX_TO_A "\n\tCPFSLT\t_fw_ax+14, 1\n\tBRA\tax_tick_age\n\tINCF\t_fw_ax+14, 1, 1\n" \
    "ax_tick_age:\n" \
    "\tMOVLW\t" HAL_AX_TO_A "\n\tCPFSLT\t_fw_ax+14, 1\n\tBRA\tax_tick_old\n\tBRA\tax_tick_on\n" \
    "ax_tick_old:\n" \
    "\tMOVF\t_fw_ax+1, 0, 1\n\tBZ\tax_tick_on\n\tCLRF\t_fw_ax+1, 1\n\tMOVLW\t0x01\n\tMOVWF\t_fw_ax+2, 1\n" \
    "ax_tick_on:\n" \
    "\tMOVF\t_fw_ax+1, 0, 1\n\tBNZ\tax_tick_run\n\tBRA\tax_tick_off\n" \
    "ax_tick_run:\n" \
    WMR_CURRENT_LOOP_1_AT_ASM \
    "\tBANKSEL\t_fw_ax\n" \
    "\tMOVF\t_fw_ax+11, 0, 1\n\tXORLW\t0x80\n\tMOVWF\t0xFF4, 0\n" \
    "\tMOVF\t_fw_ax+10, 0, 1\n\tSUBLW\tLOW(" HAL_AX_DHI_A ")\n" \
    "\tMOVLW\tHIGH(" HAL_AX_DHI_A ")\n\tSUBFWB\t0xFF4, 0, 0\n\tBNC\tax_tick_dmax\n" \
    "\tMOVLW\tLOW(" HAL_AX_DLO_A ")\n\tSUBWF\t_fw_ax+10, 0, 1\n" \
    "\tMOVLW\tHIGH(" HAL_AX_DLO_A ")\n\tSUBWFB\t0xFF4, 0, 0\n\tBNC\tax_tick_dmin\n" \
    HAL_AX_SHL_B3 HAL_AX_SHL_B2 HAL_AX_SHL_B1 HAL_AX_SHL_B0 \
    "\tBRA\tax_tick_tx\n" \
    "ax_tick_dmax:\n\tSETF\t_fw_ax+10, 1\n\tMOVLW\t0x7F\n\tMOVWF\t_fw_ax+11, 1\n\tBRA\tax_tick_tx\n" \
    "ax_tick_dmin:\n\tCLRF\t_fw_ax+10, 1\n\tMOVLW\t0x80\n\tMOVWF\t_fw_ax+11, 1\n\tBRA\tax_tick_tx\n" \
    "ax_tick_off:\n" \
    "\tCLRF\t_fw_ax+17, 1\n\tCLRF\t_fw_ax+18, 1\n\tCLRF\t_fw_ax+10, 1\n\tCLRF\t_fw_ax+11, 1\n" \
    "ax_tick_tx:\n" \
    "\tMOVF\t_fw_ax+3, 0, 1\n\tBZ\tax_tick_ret\n\tDECFSZ\t_fw_ax+3, 1, 1\n\tBRA\tax_tick_ret\n" \
    "\tBANKSEL\t_ax_tx_n\n\tMOVF\t_ax_tx_n, 0, 1\n\tBNZ\tax_tick_ret\n" \
    "\tMOVLW\tLOW(_fw_ax+" HAL_AX_S(HAL_AX_TX_OFF) ")\n\tMOVFF\t0xFE8, _ax_tx_p\n" \
    "\tMOVLW\tHIGH(_fw_ax+" HAL_AX_S(HAL_AX_TX_OFF) ")\n\tMOVFF\t0xFE8, _ax_tx_p+1\n" \
    "\tMOVLW\t0x12\n\tMOVWF\t_ax_tx_n, 1\n\tBSF\t0xF8C, 2, 0\n\tBSF\t0xF9D, 4, 0\n" \
    "ax_tick_ret:\n\tRETURN\t0\n")
extern uint8_t ax_tick_w[7]; /* the tick's scratch (above) */

/* the CRC-32 of the frames in line (the background's, in hal_ax_frame_check and
 * hal_ax_request): zlib's byte-wise step c = (c >> 8) ^ T[(c ^ b) & 0xFF] on fw_alink.c's
 * table (fw_crc_t: T[i]'s 4 bytes at 4 i), unrolled, with the state's bytes renamed instead
 * of moved: before byte k the state is ax_crc_s[k .. k+3] (little-endian), after it
 * [k+1 .. k+4], so each step XORs three table bytes in place and stores the fourth (~25
 * cycles a byte, against ~31 for fw_crc32's loop, which also moves the state, and ~55 for
 * its call). Each run starts from the state after the frame's TA, which takes one of two
 * values per direction (the request's mode bit, the replying axis): ax_crc_ta holds the
 * four (main_axis_pic.c computes them with fw_crc32 at reset), so a request needs 5 steps
 * and a reply 12. The byte from POSTINC0; BSR at ax_crc_s, TBLPTRU at the table's. */
#define HAL_AX_CRC_S(k) "_ax_crc_s+" HAL_AX_S(k)
#define HAL_AX_CRC_STEP(k)                                                             \
    "\tMOVF\t0xFEE, 0, 0\n\tXORWF\t" HAL_AX_CRC_S(k) ", 0, 1\n\tMULLW\t0x04\n"            \
    "\tMOVLW\tLOW(_fw_crc_t)\n\tADDWF\t0xFF3, 0, 0\n\tMOVWF\t0xFF6, 0\n"                \
    "\tMOVLW\tHIGH(_fw_crc_t)\n\tADDWFC\t0xFF4, 0, 0\n\tMOVWF\t0xFF7, 0\n"              \
    "\tTBLRD*+\n\tMOVF\t0xFF5, 0, 0\n\tXORWF\t" HAL_AX_CRC_S(k) "+1, 1, 1\n"              \
    "\tTBLRD*+\n\tMOVF\t0xFF5, 0, 0\n\tXORWF\t" HAL_AX_CRC_S(k) "+2, 1, 1\n"              \
    "\tTBLRD*+\n\tMOVF\t0xFF5, 0, 0\n\tXORWF\t" HAL_AX_CRC_S(k) "+3, 1, 1\n"              \
    "\tTBLRD*+\n\tMOVFF\t0xFF5, " HAL_AX_CRC_S(k) "+4\n"
/* the start: ax_crc_ta[o .. o+3] into ax_crc_s[0 .. 3], TBLPTRU */
#define HAL_AX_CRC_START(o)                                                            \
    "\tMOVFF\t_ax_crc_ta+" HAL_AX_S(o) ", _ax_crc_s\n\tMOVFF\t_ax_crc_ta+" HAL_AX_S(o) "+1, _ax_crc_s+1\n" \
    "\tMOVFF\t_ax_crc_ta+" HAL_AX_S(o) "+2, _ax_crc_s+2\n\tMOVFF\t_ax_crc_ta+" HAL_AX_S(o) "+3, _ax_crc_s+3\n"
/* TBLPTRU 0: both parts' program memory is below 64 KB (gpasm cannot relocate UPPER() of an
 * external symbol) */
#define HAL_AX_CRC_TBLU "\tCLRF\t0xFF8, 0\n"
#define HAL_AX_CRC_REQ_STEPS                                                           \
    HAL_AX_CRC_STEP(0) HAL_AX_CRC_STEP(1) HAL_AX_CRC_STEP(2) HAL_AX_CRC_STEP(3) HAL_AX_CRC_STEP(4)
#define HAL_AX_CRC_REP_STEPS                                                           \
    HAL_AX_CRC_REQ_STEPS HAL_AX_CRC_STEP(5) HAL_AX_CRC_STEP(6) HAL_AX_CRC_STEP(7)          \
    HAL_AX_CRC_STEP(8) HAL_AX_CRC_STEP(9) HAL_AX_CRC_STEP(10) HAL_AX_CRC_STEP(11)
extern uint8_t ax_crc_s[16]; /* the state's window: 4 + 12 bytes */
extern uint8_t ax_crc_ta[16]; /* the state after TA = FW_AL_REQ, FW_AL_REQ | 1, FW_AL_REP, FW_AL_REP | 1 */

/* the background's check of the request frame's worth of bytes at ring index t, in
 * assembly (sdcc's code of fw_axis.c's ax_frame_at / ax_crc_ok took ~470 cycles besides
 * the CRC: 11 registers saved around the CRC's call, the stored CRC compared through
 * pointers): in ax_fc_w[0] t, out ax_fc_w[1] 1 if they are a valid frame (SYNC, TA in
 * [rx.ta_lo, rx.ta_hi] = [FW_AL_REQ, FW_AL_REQ | 1] (fw_axis_init), the CRC of TA ..
 * payload, in line from the state after TA, equal to the stored one, little-endian) else 0. It copies the 11 bytes (wrapping round the ring: the index masked
 * with AX_RX_MASK) into fw_ax.rx.buf first (the receiver holds nothing: ax_frame_at's
 * contract) and checks them there; if valid, it sets fw_ax.rx_ticks to the tick of the
 * frame's last byte (ax_rx_tick[(t + 10) & 31]). It changes W, STATUS, BSR (saved in
 * ax_fc_w[2]), FSR0, PROD and TBLPTR, as sdcc's functions may. fw_ax's fields by offset
 * (checked in main_axis_pic.c): rx_ticks 25, rx.buf 26, rx.ta_lo 47, rx.ta_hi 48. */
#define HAL_AX_FC_B(k) "\tMOVFF\t0xFEB, _fw_ax+" #k "\n\tINCF\t0xFE8, 0, 0\n\tANDLW\t0x1F\n"
#define HAL_AX_FC_C(k, b) "\tMOVFF\t_fw_ax+" #b ", 0xFE8\n\tXORWF\t_ax_crc_s+" #k ", 0, 1\n\tXORLW\t0xFF\n\tBNZ\tax_fc_out\n"
/* (_fw_crc_t: sdcc declares it extern in the module, from fw_alink.h) */
#define HAL_AX_PIC_FRAME_CHECK_ASM() __asm__( \
    "\tMOVFF\t0xFE0, _ax_fc_w+2\n\tBANKSEL\t_ax_fc_w\n\tCLRF\t_ax_fc_w+1, 1\n" \
    "\tLFSR\t0, _ax_rx_buf\n\tMOVF\t_ax_fc_w, 0, 1\n" \
    HAL_AX_FC_B(26) HAL_AX_FC_B(27) HAL_AX_FC_B(28) HAL_AX_FC_B(29) HAL_AX_FC_B(30) HAL_AX_FC_B(31) \
    HAL_AX_FC_B(32) HAL_AX_FC_B(33) HAL_AX_FC_B(34) HAL_AX_FC_B(35) "\tMOVFF\t0xFEB, _fw_ax+36\n" \
    "\tBANKSEL\t_fw_ax\n\tMOVLW\t0x5A\n\tCPFSEQ\t_fw_ax+26, 1\n\tBRA\tax_fc_out\n" \
    "\tMOVF\t_fw_ax+47, 0, 1\n\tCPFSLT\t_fw_ax+27, 1\n\tBRA\tax_fc_lo\n\tBRA\tax_fc_out\n" \
    "ax_fc_lo:\n\tMOVF\t_fw_ax+48, 0, 1\n\tCPFSGT\t_fw_ax+27, 1\n\tBRA\tax_fc_ta\n\tBRA\tax_fc_out\n" \
    "ax_fc_ta:\n" HAL_AX_CRC_TBLU "\tLFSR\t0, _fw_ax+28\n" \
    "\tBTFSC\t_fw_ax+27, 0, 1\n\tBRA\tax_fc_ta1\n" HAL_AX_CRC_START(0) "\tBRA\tax_fc_crc\n" \
    "ax_fc_ta1:\n" HAL_AX_CRC_START(4) \
    "ax_fc_crc:\n\tBANKSEL\t_ax_crc_s\n" HAL_AX_CRC_REQ_STEPS \
    HAL_AX_FC_C(5, 33) HAL_AX_FC_C(6, 34) HAL_AX_FC_C(7, 35) HAL_AX_FC_C(8, 36) \
    "\tBANKSEL\t_ax_fc_w\n\tLFSR\t0, _ax_rx_tick\n\tMOVLW\t0x0A\n\tADDWF\t_ax_fc_w, 0, 1\n\tANDLW\t0x1F\n" \
    "\tMOVFF\t0xFEB, _fw_ax+25\n\tINCF\t_ax_fc_w+1, 1, 1\n" \
    "ax_fc_out:\n\tMOVFF\t_ax_fc_w+2, 0xFE0\n\tRETURN\t0\n")
extern uint8_t ax_fc_w[3]; /* t in, valid out, BSR */
void hal_ax_frame_check(void) __naked;

/* fw_axis.c's ax_request on the PIC, in assembly (sdcc's code of it saved 13 registers, and
 * called the HAL's irq routines): the request in fw_ax.rx.buf (TA = FW_AL_REQ | mode, SEQ,
 * i16 i_ref[2]) taken as the C does step for step: the SEQ gap added to missed, this
 * wheel's i_ref (negated, saturated, for a reversed motor), the encoder read (what
 * hal_ax_qei_read does, in line: HAL_AX_PIC_QEI_ASM), then with interrupts off (INTCON bit 7, as hal_ax_irq_disable) i_ref,
 * on/tripped by the mode, kick and stamp and, unless the previous reply is still going out
 * (ax_tx_n != 0), the reply's flags, i_meas, duty and overruns written straight into
 * fw_ax.tx; with interrupts on again the encoder, i_meas and duty negated for a reversed
 * motor (i_meas and duty saturated), link_bad = rx.bad + missed, the header, the CRC of TA ..
 * payload (in line from the state after this axis's TA) and tx_wait = 1 + 2 wheel (interrupts off). It changes W, STATUS,
 * BSR (saved in ax_rq_w[4]), FSR0, PROD and TBLPTR, as sdcc's functions may. fw_ax's fields
 * by offset (checked in main_axis_pic.c): kick 0, on 1, tripped 2, tx_wait 3, stamp 5,
 * i_ref 6, i_meas 8, duty 10, overruns 12, wheel 19, reverse 20, last_seq 21, have_seq 22,
 * missed 23, rx_ticks 25, rx.buf 26, rx.bad 49, tx 51. */
/* -v of the int16 at _sym+l (low byte), _sym+h (high byte), banked */
#define HAL_AX_NEG16(sym, l, h)                                                        \
    "\tCOMF\t_" HAL_AX_S(sym) "+" HAL_AX_S(h) ", 1, 1\n\tNEGF\t_" HAL_AX_S(sym) "+" HAL_AX_S(l) ", 1\n" \
    "\tBTFSC\t0xFD8, 2, 0\n\tINCF\t_" HAL_AX_S(sym) "+" HAL_AX_S(h) ", 1, 1\n"
/* -v saturated: -INT16_MIN (0x8000 again after the negation) is INT16_MAX; lab a label */
#define HAL_AX_NEG16S(sym, l, h, lab)                                                  \
    HAL_AX_NEG16(sym, l, h) "\tMOVLW\t0x80\n\tCPFSEQ\t_" HAL_AX_S(sym) "+" HAL_AX_S(h) ", 1\n" \
    "\tBRA\t" HAL_AX_S(lab) "\n\tMOVF\t_" HAL_AX_S(sym) "+" HAL_AX_S(l) ", 1, 1\n\tBNZ\t" HAL_AX_S(lab) "\n" \
    "\tSETF\t_" HAL_AX_S(sym) "+" HAL_AX_S(l) ", 1\n\tMOVLW\t0x7F\n\tMOVWF\t_" HAL_AX_S(sym) "+" HAL_AX_S(h) ", 1\n" \
    HAL_AX_S(lab) ":\n"
#define HAL_AX_PIC_REQUEST_ASM() __asm__( \
    "\tMOVFF\t0xFE0, _ax_rq_w+4\n\tBANKSEL\t_fw_ax\n" \
    "\tMOVF\t_fw_ax+19, 0, 1\n\tBNZ\tax_rq_w1\n" \
    "\tMOVFF\t_fw_ax+29, _ax_rq_w\n\tMOVFF\t_fw_ax+30, _ax_rq_w+1\n\tBRA\tax_rq_w0\n" \
    "ax_rq_w1:\n\tMOVFF\t_fw_ax+31, _ax_rq_w\n\tMOVFF\t_fw_ax+32, _ax_rq_w+1\n" \
    "ax_rq_w0:\n\tMOVF\t_fw_ax+22, 0, 1\n\tBZ\tax_rq_seq\n" \
    "\tMOVF\t_fw_ax+21, 0, 1\n\tSUBWF\t_fw_ax+28, 0, 1\n\tADDLW\t0xFF\n" \
    "\tADDWF\t_fw_ax+23, 1, 1\n\tMOVLW\t0x00\n\tADDWFC\t_fw_ax+24, 1, 1\n" \
    "ax_rq_seq:\n\tMOVLW\t0x01\n\tMOVWF\t_fw_ax+22, 1\n\tMOVF\t_fw_ax+28, 0, 1\n\tMOVWF\t_fw_ax+21, 1\n" \
    "\tMOVF\t_fw_ax+20, 0, 1\n\tBZ\tax_rq_fwd\n\tBANKSEL\t_ax_rq_w\n" \
    HAL_AX_NEG16S(ax_rq_w, 0, 1, ax_rq_n1) \
    "ax_rq_fwd:\n" HAL_AX_PIC_QEI_ASM() \
    "\tBANKSEL\t_fw_ax\n\tBCF\t0xFF2, 7, 0\n" \
    "\tMOVFF\t_ax_rq_w, _fw_ax+6\n\tMOVFF\t_ax_rq_w+1, _fw_ax+7\n" \
    "\tBTFSS\t_fw_ax+27, 0, 1\n\tBRA\tax_rq_off\n" \
    "\tMOVF\t_fw_ax+1, 1, 1\n\tBTFSC\t0xFD8, 2, 0\n\tCLRF\t_fw_ax+2, 1\n" \
    "\tMOVLW\t0x01\n\tMOVWF\t_fw_ax+1, 1\n\tBRA\tax_rq_on\n" \
    "ax_rq_off:\n\tCLRF\t_fw_ax+1, 1\n" \
    "ax_rq_on:\n\tMOVLW\t0x01\n\tMOVWF\t_fw_ax, 1\n\tMOVF\t_fw_ax+25, 0, 1\n\tMOVWF\t_fw_ax+5, 1\n" \
    "\tMOVFF\t_ax_tx_n, 0xFE8\n\tIORLW\t0x00\n\tBNZ\tax_rq_busy\n" \
    "\tCLRF\t_fw_ax+54, 1\n\tTSTFSZ\t_fw_ax+1, 1\n\tBSF\t_fw_ax+54, 0, 1\n" \
    "\tTSTFSZ\t_fw_ax+2, 1\n\tBSF\t_fw_ax+54, 1, 1\n" \
    "\tMOVF\t_fw_ax+8, 0, 1\n\tMOVWF\t_fw_ax+57, 1\n\tMOVF\t_fw_ax+9, 0, 1\n\tMOVWF\t_fw_ax+58, 1\n" \
    "\tMOVF\t_fw_ax+10, 0, 1\n\tMOVWF\t_fw_ax+59, 1\n\tMOVF\t_fw_ax+11, 0, 1\n\tMOVWF\t_fw_ax+60, 1\n" \
    "\tMOVF\t_fw_ax+12, 0, 1\n\tMOVWF\t_fw_ax+61, 1\n\tMOVF\t_fw_ax+13, 0, 1\n\tMOVWF\t_fw_ax+62, 1\n" \
    "\tBSF\t0xFF2, 7, 0\n" \
    "\tMOVFF\t_ax_rq_w+2, _fw_ax+55\n\tMOVFF\t_ax_rq_w+3, _fw_ax+56\n" \
    "\tMOVF\t_fw_ax+20, 0, 1\n\tBZ\tax_rq_fwd2\n" \
    HAL_AX_NEG16(fw_ax, 55, 56) \
    HAL_AX_NEG16S(fw_ax, 57, 58, ax_rq_n2) \
    HAL_AX_NEG16S(fw_ax, 59, 60, ax_rq_n3) \
    "ax_rq_fwd2:\n" \
    "\tMOVF\t_fw_ax+49, 0, 1\n\tADDWF\t_fw_ax+23, 0, 1\n\tMOVWF\t_fw_ax+63, 1\n" \
    "\tMOVF\t_fw_ax+50, 0, 1\n\tADDWFC\t_fw_ax+24, 0, 1\n\tMOVWF\t_fw_ax+64, 1\n" \
    "\tMOVLW\t0x5A\n\tMOVWF\t_fw_ax+51, 1\n\tMOVLW\t0x80\n\tIORWF\t_fw_ax+19, 0, 1\n\tMOVWF\t_fw_ax+52, 1\n" \
    "\tMOVF\t_fw_ax+28, 0, 1\n\tMOVWF\t_fw_ax+53, 1\n" \
    HAL_AX_CRC_TBLU "\tLFSR\t0, _fw_ax+53\n" \
    "\tMOVF\t_fw_ax+19, 1, 1\n\tBNZ\tax_rq_ta1\n" HAL_AX_CRC_START(8) "\tBRA\tax_rq_crc\n" \
    "ax_rq_ta1:\n" HAL_AX_CRC_START(12) \
    "ax_rq_crc:\n\tBANKSEL\t_ax_crc_s\n" HAL_AX_CRC_REP_STEPS \
    "\tCOMF\t_ax_crc_s+12, 1, 1\n\tCOMF\t_ax_crc_s+13, 1, 1\n\tCOMF\t_ax_crc_s+14, 1, 1\n\tCOMF\t_ax_crc_s+15, 1, 1\n" \
    "\tMOVFF\t_ax_crc_s+12, _fw_ax+65\n\tMOVFF\t_ax_crc_s+13, _fw_ax+66\n" \
    "\tMOVFF\t_ax_crc_s+14, _fw_ax+67\n\tMOVFF\t_ax_crc_s+15, _fw_ax+68\n" \
    "\tBANKSEL\t_fw_ax\n\tRLNCF\t_fw_ax+19, 0, 1\n\tADDLW\t0x01\n" \
    "\tBCF\t0xFF2, 7, 0\n\tMOVWF\t_fw_ax+3, 1\n\tBSF\t0xFF2, 7, 0\n\tBRA\tax_rq_out\n" \
    "ax_rq_busy:\n\tBSF\t0xFF2, 7, 0\n" \
    "ax_rq_out:\n\tMOVFF\t_ax_rq_w+4, 0xFE0\n\tRETURN\t0\n")
extern uint8_t ax_rq_w[5]; /* i_ref, enc, BSR */
void hal_ax_request(void) __naked;


#endif
