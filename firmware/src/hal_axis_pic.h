/* hal_axis_pic.h: an axis board's HAL state shared with its interrupt vector, and the
 * vector's link handling written out in place (main_axis_pic.c), so that the interrupt
 * calls nothing and sdcc saves only what it uses: at 1 Mbaud a byte arrives every 100
 * instruction cycles. The same registers on the 18F4431 and the 18F4520 stand-in. */
#ifndef HAL_AXIS_PIC_H
#define HAL_AXIS_PIC_H

#include <stdint.h>
#include "fw_port.h"

#define AX_RX_MASK 31u
extern uint8_t ax_rx_buf[AX_RX_MASK + 1u];
extern volatile uint8_t ax_rx_head;
extern volatile uint8_t ax_rx_tail;
extern const uint8_t FW_DATA *ax_tx_p;
extern volatile uint8_t ax_tx_n;

/* high-priority interrupt: EUSART receive into the ring (a full ring drops the byte: the
 * link's CRC catches it), transmit from the reply buffer; the RS-485 driver (RD2) goes off
 * once the last stop bit is out (TRMT) */
#define HAL_AX_PIC_ISR_LINK()                                                           \
    do {                                                                                \
        uint8_t h_;                                                                     \
        if (PIR1 & 0x20) {             /* RCIF */                                       \
            h_ = ax_rx_head;                                                            \
            ax_rx_buf[h_] = RCREG;                                                      \
            h_ = (uint8_t)((h_ + 1u) & AX_RX_MASK);                                     \
            if (h_ != ax_rx_tail) ax_rx_head = h_;                                      \
        }                                                                               \
        if (RCSTA & 0x02) {            /* OERR: restart the receiver */                 \
            RCSTA &= (uint8_t)~0x10u;                                                   \
            RCSTA |= 0x10;                                                              \
        }                                                                               \
        if ((PIE1 & 0x10) && (PIR1 & 0x10)) { /* TXIE, TXIF */                          \
            TXREG = *ax_tx_p++;                                                         \
            if (--ax_tx_n == 0u) PIE1 &= (uint8_t)~0x10u;                               \
        }                                                                               \
        if (!ax_tx_n && (TXSTA & 0x02)) LATD &= (uint8_t)~0x04u;                        \
    } while (0)

/* the tick: the current loop, and the overrun count when the next tick came first */
#define HAL_AX_PIC_ISR_TICK()                                                           \
    do {                                                                                \
        if (hal_ax_pic_tick_pending()) {                                                \
            fw_axis_tick_isr();                                                         \
            if (hal_ax_pic_tick_again()) fw_ax.overruns++;                              \
        }                                                                               \
    } while (0)

/* which interrupt goes to which vector. 18F4431: the link high (a byte every 10 us must
 * not wait behind the current loop), the tick low. The 18F4520 stand-in: the tick high and
 * the link low at 250 kbaud (a byte every 40 us: the EUSART's 2-byte FIFO outlasts the
 * tick), because gpsim garbles received bytes when a high-priority receive interrupt
 * preempts a low-priority one (checked with a small program: 0x40 read as the byte before) */
#if defined(__SDCC_PIC18F4520) || defined(__18f4520)
#define HAL_AX_PIC_ISR_HIGH() HAL_AX_PIC_ISR_TICK()
#define HAL_AX_PIC_ISR_LOW() HAL_AX_PIC_ISR_LINK()
#define HAL_AX_TICK_HIGH 1
#else
#define HAL_AX_PIC_ISR_HIGH() HAL_AX_PIC_ISR_LINK()
#define HAL_AX_PIC_ISR_LOW() HAL_AX_PIC_ISR_TICK()
#define HAL_AX_TICK_HIGH 0
#endif

#endif
