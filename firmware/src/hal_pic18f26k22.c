/* hal_pic18f26k22.c: the motion board's HAL on the PIC18F26K22 at 64 MHz (board.toml
 * [motion_board]).
 *
 *   Timer2   the motion tick: Fosc/4, prescale 1:16, PR2 = FW_MOTION_TICK_CYCLES / 160 - 1,
 *            postscale 1:10, interrupt (low priority) every 1/motion_hz; no reload jitter
 *   EUSART1  RC6/RC7, the PC link at FW_UART_BAUD, high-priority interrupts, receive ring
 *   EUSART2  RB6/RB7, the axis link at FW_AL_BAUD to the 4-wire RS-485 bus (the request
 *            pair driven by this board), high-priority interrupts, receive ring
 * Bit values are written as masks on whole registers (DS41412 names in the comments). */
#include <pic18fregs.h>
#include "hal.h"
#include "hal_pic.h"
#include "hal_pic18f26k22.h"
#include "fw_config.h"

#pragma config FOSC = HSHP, PLLCFG = ON, PRICLKEN = ON, WDTEN = OFF, LVP = OFF, XINST = OFF, PBADEN = OFF

#if FW_MOTION_TICK_CYCLES % 160 != 0 || FW_MOTION_TICK_CYCLES / 160 > 256
#error "the motion tick must be a multiple of 160 cycles up to 40960 (Timer2 1:16, 1:10)"
#endif

/* the rings and send pointers; the interrupt side is isr_high (main_motion_pic.c, assembly:
 * a byte every 10 us on the axis link, 47 interrupts per motion period) */
uint8_t rx_buf[RX_MASK + 1u];
volatile uint8_t rx_head;
volatile uint8_t rx_tail;
const uint8_t FW_DATA *tx_p;
volatile uint8_t tx_n;
uint32_t rx_lost;
uint8_t al_buf[AL_MASK + 1u];
volatile uint8_t al_head;
volatile uint8_t al_tail;
const uint8_t FW_DATA *al_p;
volatile uint8_t al_n;

void hal_init(void) {
    /* statics set here: the start-up (crt0i) does not clear RAM */
    rx_head = 0;
    rx_tail = 0;
    al_head = 0;
    al_tail = 0;
    tx_n = 0;
    al_n = 0;
    rx_lost = 0;
    ANSELB = 0x00;
    ANSELC = 0x00;
    TRISC = (uint8_t)((TRISC | 0x80u) & (uint8_t)~0x40u); /* RC7 RX1 in, RC6 TX1 out */
    TRISB = (uint8_t)((TRISB | 0x80u) & (uint8_t)~0x40u); /* RB7 RX2 in, RB6 TX2 out */

    /* Timer2: T2OUTPS = 1:10 (1001), TMR2ON, T2CKPS = 1:16 (1x) */
    PR2 = (uint8_t)(((uint32_t)FW_MOTION_TICK_CYCLES / 160u) - 1u);
    TMR2 = 0;
    T2CON = (uint8_t)(0x48u | 0x04u | 0x02u);
    IPR1 &= (uint8_t)~0x02u;  /* TMR2IP low */
    PIE1 |= 0x02;             /* TMR2IE */

    /* EUSART1: BRG16 + BRGH, 8N1 */
    BAUDCON1 = 0x08;
    SPBRGH1 = (uint8_t)((uint16_t)FW_UART_SPBRG >> 8);
    SPBRG1 = (uint8_t)((uint16_t)FW_UART_SPBRG & 0xFFu);
    TXSTA1 = 0x24;            /* TXEN, BRGH */
    RCSTA1 = 0x90;            /* SPEN, CREN */
    IPR1 |= 0x30;             /* RC1IP, TX1IP high */
    PIE1 |= 0x20;             /* RC1IE */
    /* EUSART2 at FW_AL_BAUD: Fosc / (4 (n + 1)) with n = FW_AL_SPBRG_MOTION (BRG16 + BRGH).
     * When n + 1 is a multiple of 4 (16 at 1 Mbaud from 64 MHz) the 8-bit generator gives
     * the same rate exactly, Fosc / (16 (n' + 1)) with n' = (n + 1) / 4 - 1 (BRG16 = 0,
     * BRGH = 1), and that is the setting gpsim's EUSART receives: with BRG16 = 1 and
     * SPBRG = 15 it garbles every byte at 16 cycles per bit (tools/pil/image_run.py). */
#if (FW_AL_SPBRG_MOTION + 1) % 4 == 0 && (FW_AL_SPBRG_MOTION + 1) / 4 <= 256
    BAUDCON2 = 0x00;
    SPBRGH2 = 0;
    SPBRG2 = (uint8_t)((((uint16_t)FW_AL_SPBRG_MOTION + 1u) / 4u) - 1u);
#else
    BAUDCON2 = 0x08;
    SPBRGH2 = (uint8_t)((uint16_t)FW_AL_SPBRG_MOTION >> 8);
    SPBRG2 = (uint8_t)((uint16_t)FW_AL_SPBRG_MOTION & 0xFFu);
#endif
    TXSTA2 = 0x24;
    RCSTA2 = 0x90;
    IPR3 |= 0x30;             /* RC2IP, TX2IP high */
    PIE3 |= 0x20;             /* RC2IE */
}

uint8_t hal_pic_tick_pending(void) {
    if (!(PIR1 & 0x02)) return 0;
    PIR1 &= (uint8_t)~0x02u;
    return 1;
}

uint16_t hal_uart_getc(void) {
    uint8_t t = rx_tail;
    uint8_t b;
    if (rx_head == t) return 0;
    b = rx_buf[t];
    rx_tail = (uint8_t)((t + 1u) & RX_MASK);
    return (uint16_t)(0x100u | b);
}

uint8_t hal_uart_tx_busy(void) { return (tx_n != 0u) ? 1u : 0u; }

uint8_t hal_uart_write(const uint8_t FW_DATA *p, uint8_t n) {
    if (tx_n != 0u) return 0;
    if (n == 0u) return 1;
    tx_p = p;
    tx_n = n;
    PIE1 |= 0x10;             /* TX1IE */
    return 1;
}

uint32_t hal_uart_rx_overflows(void) {
    uint32_t v;
    INTCON &= (uint8_t)~0x80u; /* GIEH off while reading the 32-bit counter */
    v = rx_lost;
    INTCON |= 0x80;
    return v;
}

uint16_t hal_al_getc(void) {
    uint8_t t = al_tail;
    uint8_t b;
    if (al_head == t) return 0;
    b = al_buf[t];
    al_tail = (uint8_t)((t + 1u) & AL_MASK);
    return (uint16_t)(0x100u | b);
}

/* hal_al_read's loop in assembly on a scratch block (background only): d, n in, k out;
 * t, h the ring's indices (al_tail read once, al_head once), bsr saved, b the byte moved.
 * Per byte: al_buf[t] through FSR0 (PLUSW0), then *d++ through FSR0 (POSTINC0): 25 cycles
 * against ~47 for sdcc's code of the same loop in C. */
hal_al_rd_t hal_al_rd;
typedef char hal_al_rd_mask[AL_MASK == 127u ? 1 : -1]; /* ANDLW 0x7F below */
#pragma save
#pragma disable_warning 85
#define HAL__B(o) "_hal_al_rd+" #o
static void hal_al_read_run(void) __naked {
    __asm__(
        "\tMOVFF\t0xFE0, " HAL__B(6) "\n\tMOVFF\t_al_tail, " HAL__B(4) "\n\tMOVFF\t_al_head, " HAL__B(5) "\n"
        "\tBANKSEL\t_hal_al_rd\n\tCLRF\t" HAL__B(3) ", 1\n\tMOVF\t" HAL__B(2) ", 1, 1\n\tBZ\thal_al_rd_end\n"
        "hal_al_rd_loop:\n"
        "\tMOVF\t" HAL__B(4) ", 0, 1\n\tXORWF\t" HAL__B(5) ", 0, 1\n\tBZ\thal_al_rd_end\n"
        "\tMOVF\t" HAL__B(4) ", 0, 1\n\tLFSR\t0, _al_buf\n\tMOVFF\t0xFEB, " HAL__B(7) "\n"
        "\tINCF\t0xFE8, 0, 0\n\tANDLW\t0x7F\n\tMOVWF\t" HAL__B(4) ", 1\n"
        "\tMOVFF\t" HAL__B(0) ", 0xFE9\n\tMOVFF\t" HAL__B(1) ", 0xFEA\n\tMOVFF\t" HAL__B(7) ", 0xFEE\n"
        "\tMOVFF\t0xFE9, " HAL__B(0) "\n\tMOVFF\t0xFEA, " HAL__B(1) "\n"
        "\tINCF\t" HAL__B(3) ", 1, 1\n\tDECFSZ\t" HAL__B(2) ", 1, 1\n\tBRA\thal_al_rd_loop\n"
        "hal_al_rd_end:\n"
        "\tMOVFF\t" HAL__B(4) ", _al_tail\n\tMOVFF\t" HAL__B(6) ", 0xFE0\n\tRETURN\n");
}
#pragma restore

uint8_t hal_al_read(uint8_t FW_DATA *d, uint8_t max) {
    hal_al_rd.d = d;
    hal_al_rd.n = max;
    hal_al_read_run();
    return hal_al_rd.k;
}

uint8_t hal_al_write(const uint8_t FW_DATA *p, uint8_t n) {
    if (al_n != 0u) return 0; /* the last requests are still going out */
    if (n == 0u) return 1;
    al_p = p;
    al_n = n;
    PIE3 |= 0x10;             /* TX2IE */
    return 1;
}

void hal_irq_disable(void) { INTCON &= (uint8_t)~0x80u; } /* GIEH: masks both priorities */
void hal_irq_enable(void) { INTCON |= 0x80; }
