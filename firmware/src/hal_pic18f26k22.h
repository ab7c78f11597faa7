/* hal_pic18f26k22.h: the motion board's HAL state shared with its interrupt vector, and the
 * vector's UART handling written out in place (main_motion_pic.c). */
#ifndef HAL_PIC18F26K22_H
#define HAL_PIC18F26K22_H

#include <stdint.h>
#include "fw_port.h"

#define RX_MASK 31u  /* 32-byte receive ring: 2.8 ms of line at 115200 baud */
#define AL_MASK 63u  /* both replies (36 B) fit */
extern uint8_t rx_buf[RX_MASK + 1u];
extern volatile uint8_t rx_head;
extern volatile uint8_t rx_tail;
extern const uint8_t FW_DATA *tx_p;
extern volatile uint8_t tx_n;
extern uint32_t rx_lost;
extern uint8_t al_buf[AL_MASK + 1u];
extern volatile uint8_t al_head;
extern volatile uint8_t al_tail;
extern const uint8_t FW_DATA *al_p;
extern volatile uint8_t al_n;

/* low-priority interrupt: EUSART2 (axis link) receive and transmit first, then EUSART1
 * (PC); a full ring drops the byte (the link's CRC catches it; the PC's is counted) */
#define HAL_PIC_ISR_UARTS()                                                             \
    do {                                                                                \
        uint8_t h_;                                                                     \
        if (PIR3 & 0x20) {             /* RC2IF */                                      \
            h_ = al_head;                                                               \
            al_buf[h_] = RCREG2;                                                        \
            h_ = (uint8_t)((h_ + 1u) & AL_MASK);                                        \
            if (h_ != al_tail) al_head = h_;                                            \
        }                                                                               \
        if (RCSTA2 & 0x02) {           /* OERR: restart the receiver */                 \
            RCSTA2 &= (uint8_t)~0x10u;                                                  \
            RCSTA2 |= 0x10;                                                             \
        }                                                                               \
        if ((PIE3 & 0x10) && (PIR3 & 0x10)) { /* TX2IE, TX2IF */                        \
            TXREG2 = *al_p++;                                                           \
            if (--al_n == 0u) PIE3 &= (uint8_t)~0x10u;                                  \
        }                                                                               \
        if (PIR1 & 0x20) {             /* RC1IF */                                      \
            h_ = rx_head;                                                               \
            rx_buf[h_] = RCREG1;                                                        \
            h_ = (uint8_t)((h_ + 1u) & RX_MASK);                                        \
            if (h_ == rx_tail) rx_lost++;                                               \
            else rx_head = h_;                                                          \
        }                                                                               \
        if (RCSTA1 & 0x02) {                                                            \
            RCSTA1 &= (uint8_t)~0x10u;                                                  \
            RCSTA1 |= 0x10;                                                             \
            rx_lost++;                                                                  \
        }                                                                               \
        if ((PIE1 & 0x10) && (PIR1 & 0x10)) { /* TX1IE, TX1IF */                        \
            TXREG1 = *tx_p++;                                                           \
            if (--tx_n == 0u) PIE1 &= (uint8_t)~0x10u;                                  \
        }                                                                               \
    } while (0)

#endif
