/* hal_axis_pic18f4431.c: an axis board's HAL on the PIC18F4431 at 40 MHz (board.toml
 * [axis_board]); one wheel per board.
 *
 *   PWM0/1  the H-bridge, legs A and B: power-control PWM, free-running time base at
 *           FW_PWM_POSTSCALE x current_hz, a complementary pair per leg with 1 us dead
 *           time; the time-base interrupt (postscaled to current_hz, low priority) is the
 *           current-loop tick
 *   AN0     the current sensor, sampled on the PWM special-event trigger (mid-period)
 *   QEA/QEB (RA3/RA4) the encoder on the QEI, x4, 16 bits
 *   RD0/RD1 strap pins, read at reset: wheel (0 right, 1 left), motor reversed
 *   RC6/RC7 EUSART at FW_AL_BAUD, the axis link (RS-485; RD2 drives the reply pair's
 *           driver enable while a reply goes out); receive interrupt high priority: a
 *           byte every 10 us must not wait behind the current loop
 * Bit values are written as masks on whole registers (DS39616 names in the comments). */
#include <pic18fregs.h>
#include "hal_axis.h"
#include "hal_pic.h"
#include "hal_axis_pic.h"
#include "fw_config.h"

#pragma config OSC = HSPLL, WDTEN = OFF, LVP = OFF, PWMPIN = OFF

uint8_t ax_rx_buf[AX_RX_MASK + 1u];
uint8_t ax_rx_tick[AX_RX_MASK + 1u];
volatile uint8_t ax_rx_head;
volatile uint8_t __at(HAL_AX_ACS_RX_TAIL) ax_rx_tail;
const uint8_t FW_DATA *ax_tx_p;
volatile uint8_t __at(HAL_AX_ACS_TX_N) ax_tx_n;
uint8_t __at(HAL_AX_ACS_LINK_CTX) ax_link_ctx[4];

void hal_ax_init(void) {
    ax_rx_head = 0u;
    ax_rx_tail = 0u;
    ax_tx_n = 0u;
    ax_link_ctx[0] = 0u;     /* sdcc reserves an absolute (__at) object only where C uses it */
    ANSEL0 = 0x01;            /* AN0 analog */
    ANSEL1 = 0x00;
    TRISA = 0xFF;
    TRISC = (uint8_t)((TRISC | 0x80u) & (uint8_t)~0x40u);
    TRISD = (uint8_t)((TRISD | 0x03u) & (uint8_t)~0x04u); /* RD0, RD1 straps in; RD2 DE out */
    LATD &= (uint8_t)~0x04u;

    PTCON0 = (uint8_t)(((uint8_t)FW_PWM_POSTSCALE - 1u) << 4u);
    PTPERL = (uint8_t)((uint16_t)FW_PWM_PTPER & 0xFFu);
    PTPERH = (uint8_t)((uint16_t)FW_PWM_PTPER >> 8u);
    PWMCON0 = 0x20;           /* PWMEN = 010: PWM0-PWM3; PMOD = 0000: complementary */
    PWMCON1 = 0x01;           /* OSYNC */
    DTCON = 20;               /* dead time 20 x 2 Tosc = 1 us */
    SEVTCMPL = (uint8_t)(((uint16_t)FW_PWM_PTPER / 2u) & 0xFFu);
    SEVTCMPH = (uint8_t)(((uint16_t)FW_PWM_PTPER / 2u) >> 8u);
    OVDCONS = 0x00;
    OVDCOND = 0x00;           /* bridge off until the firmware enables it */
    PDC0L = (uint8_t)(HAL_AX_HALF_DUTY & 0xFFu);
    PDC1L = (uint8_t)(HAL_AX_HALF_DUTY & 0xFFu);
    PDC0H = (uint8_t)(HAL_AX_HALF_DUTY >> 8u);
    PDC1H = (uint8_t)(HAL_AX_HALF_DUTY >> 8u);
    PTCON1 = 0x80;            /* PTEN */
    IPR3 &= (uint8_t)~0x10u;  /* PTIP: the tick is low priority */
    PIE3 |= 0x10;             /* PTIE */

    MAXCNTL = 0xFF;
    MAXCNTH = 0xFF;
    QEICON = 0x98;            /* QEIM = 110: x4, reset on MAXCNT */

    ADCHS = 0x00;
    ADCON1 = 0x10;            /* FIFOEN */
    ADCON2 = 0x86;            /* ADFM, Fosc/64 */
    ADCON3 = 0x10;            /* SSRC4: PWM special-event trigger */
    ADCON0 = 0x01;            /* single channel AN0, ADON */

    BAUDCTL = 0x08;           /* BRG16 */
    SPBRGH = (uint8_t)((uint16_t)FW_AL_SPBRG_AXIS >> 8u);
    SPBRG = (uint8_t)((uint16_t)FW_AL_SPBRG_AXIS & 0xFFu);
    TXSTA = 0x24;
    RCSTA = 0x90;
    IPR1 |= 0x30;             /* RCIP, TXIP high */
    PIE1 |= 0x20;             /* RCIE */
}

uint8_t hal_ax_id(void) {
    return (uint8_t)(((PORTD & 0x01u) ? HAL_AX_ID_WHEEL : 0u) | ((PORTD & 0x02u) ? HAL_AX_ID_REVERSE : 0u));
}

uint16_t hal_ax_qei_read(void) {
    uint8_t h;
    uint8_t l;
    do { /* POSCNT has no latch: re-read if the high byte moved */
        h = POSCNTH;
        l = POSCNTL;
    } while (h != POSCNTH);
    return (uint16_t)(((uint16_t)h << 8) | l);
}

/* called from the tick (low priority): the high-priority interrupt sends */
void hal_ax_link_write(const uint8_t FW_DATA *p, uint8_t n) {
    if ((ax_tx_n == 0u) && (n != 0u)) {
        ax_tx_p = p;
        ax_tx_n = n;
        LATD |= 0x04u;        /* RS-485 driver on */
        PIE1 |= 0x10u;        /* TXIE */
    }
}

void hal_ax_irq_disable(void) { INTCON &= (uint8_t)~0x80u; }
void hal_ax_irq_enable(void) { INTCON |= 0x80; }
