/* hal_pic18f26k22.h: the motion board's HAL state shared with its interrupt vector
 * (main_motion_pic.c). */
#ifndef HAL_PIC18F26K22_H
#define HAL_PIC18F26K22_H

#include <stdint.h>
#include "fw_port.h"

#define RX_MASK 31u  /* 32-byte receive ring: 2.8 ms of line at 115200 baud */
#define AL_MASK 127u /* both replies (36 B) of 3 periods fit: a late step loses none */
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

/* up to max bytes of the axis link's receive ring into d (the number moved): hal_al_getc
 * in bulk, for the master's receiver (fw_app.c); reads al_tail once */
uint8_t hal_al_read(uint8_t FW_DATA *d, uint8_t max);
typedef struct {
    uint8_t FW_DATA *d;
    uint8_t n;            /* in: room */
    uint8_t k;            /* out: bytes moved */
    uint8_t t;            /* al_tail, then advanced */
    uint8_t h;            /* al_head */
    uint8_t bsr;          /* the caller's BSR */
    uint8_t b;            /* the byte being moved */
} hal_al_rd_t;
extern hal_al_rd_t hal_al_rd; /* its scratch block (hal_pic18f26k22.c) */

extern uint8_t isr_link_ctx[2]; /* isr_high's saved FSR0L, FSR0H */

/* the high-priority interrupt (EUSART2, the axis link, then EUSART1, the PC) is isr_high in
 * main_motion_pic.c, in assembly: it fills the rings and sends from the pointers above; a
 * full ring drops the byte (the link's CRC catches it; the PC's is counted in rx_lost).
 * The motion tick is the low-priority interrupt (isr_low). */

#endif
