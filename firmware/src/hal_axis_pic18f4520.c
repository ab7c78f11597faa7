/* hal_axis_pic18f4520.c: the axis board's HAL on the PIC18F4520, the closest part gpsim
 * models (it has no 18F4431): the axis application (fw_axis.c, fw_alink.c, main_axis_pic.c
 * and the generated current loop) is compiled unchanged for it; only this file differs.
 *
 * What the stand-in does not model of the 18F4431 board: the power-control PWM (here
 * CCP1 at 1/current_hz gives the duty magnitude, no complementary outputs, no dead time,
 * no output override: "bridge off" is duty 0); the QEI (here Timer0 counts T0CKI pulses,
 * up only); the ADC trigger on the PWM special event (here a conversion is started in the
 * tick and read in the next); its time-base interrupt (here Timer2, 1:10 postscale, the
 * same 1/current_hz); the axis link's rate: 250 kbaud instead of FW_AL_BAUD (1 Mbaud).
 * Two gpsim limits, each checked with a small program: its EUSART mis-samples below ~16
 * instruction cycles per bit (10 and 13 garble, 20 work), and a byte that arrives while
 * the previous one is still unread in the 2-byte FIFO is read as that previous byte; so
 * every byte must be read before the next one ends, i.e. a byte must outlast the longest
 * tick (320 cycles at most; the link's interrupt is low priority here, hal_axis_pic.h). At
 * 250 kbaud a byte takes 400 cycles, the request (11 bytes) 0.44 ms and the reply (18
 * bytes) 0.72 ms of the 1 ms period, so every request is answered, as on the 18F4431.
 * (125 kbaud, needed while the tick took up to ~610 cycles, dropped every other reply.)
 * Same clock (40 MHz, 10 MIPS),
 * EUSART, interrupt priorities and tick. */
#define AX4520_LINK_BAUD 250000uL
#define AX4520_SPBRG ((uint16_t)(((uint32_t)FW_AX_FOSC_HZ / (4uL * AX4520_LINK_BAUD)) - 1uL))
#include <pic18fregs.h>
#include "hal_axis.h"
#include "hal_pic.h"
#include "hal_axis_pic.h"
#include "fw_config.h"

#pragma config OSC = HSPLL, WDT = OFF, LVP = OFF, XINST = OFF, PBADEN = OFF

#if FW_AX_TICK_CYCLES % 10 != 0 || FW_AX_TICK_CYCLES / 10 > 256
#error "the current tick must be a multiple of 10 cycles up to 2560 (Timer2 1:1, 1:10)"
#endif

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
    ADCON1 = 0x0E;            /* AN0 analog, the rest digital */
    TRISA = 0xFF;
    TRISC = (uint8_t)((TRISC | 0x80u) & (uint8_t)~0x44u); /* RC7 RX in; RC6 TX, RC2 CCP1 out */
    TRISD = (uint8_t)((TRISD | 0x03u) & (uint8_t)~0x04u);
    LATD &= (uint8_t)~0x04u;

    /* Timer2: the tick and the PWM's time base: T2OUTPS 1:10, TMR2ON, prescale 1:1 */
    PR2 = (uint8_t)(((uint32_t)FW_AX_TICK_CYCLES / 10u) - 1u);
    TMR2 = 0;
    T2CON = (uint8_t)(0x48u | 0x04u);
    CCPR1L = 0;
    CCP1CON = 0x0C;           /* PWM mode */
    IPR1 |= 0x02;             /* TMR2IP high (hal_axis_pic.h) */
    PIE1 |= 0x02;             /* TMR2IE */

    T0CON = 0xA8;             /* TMR0ON, 16-bit, T0CKI, no prescaler: the encoder */

    ADCON2 = 0x86;            /* ADFM, Fosc/64 */
    ADCON0 = 0x01;            /* AN0, ADON */

    BAUDCON = 0x08;           /* BRG16 */
    SPBRGH = (uint8_t)(AX4520_SPBRG >> 8u);
    SPBRG = (uint8_t)(AX4520_SPBRG & 0xFFu);
    TXSTA = 0x24;
    RCSTA = 0x90;
    IPR1 &= (uint8_t)~0x30u;  /* RCIP, TXIP low (hal_axis_pic.h) */
    PIE1 |= 0x20;
}

uint8_t hal_ax_id(void) {
    return (uint8_t)(((PORTD & 0x01u) ? HAL_AX_ID_WHEEL : 0u) | ((PORTD & 0x02u) ? HAL_AX_ID_REVERSE : 0u));
}

uint16_t hal_ax_qei_read(void) {
    uint8_t l = TMR0L;        /* reading the low byte latches the high byte */
    return (uint16_t)(((uint16_t)TMR0H << 8) | l);
}

void hal_ax_link_write(const uint8_t FW_DATA *p, uint8_t n) {
    if ((ax_tx_n == 0u) && (n != 0u)) {
        ax_tx_p = p;
        ax_tx_n = n;
        LATD |= 0x04u;
        PIE1 |= 0x10u;
    }
}

void hal_ax_irq_disable(void) { INTCON &= (uint8_t)~0x80u; }
void hal_ax_irq_enable(void) { INTCON |= 0x80; }
