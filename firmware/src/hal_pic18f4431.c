/* hal_pic18f4431.c: the HAL on the PIC18F4431 at 40 MHz (board in ../board.toml).
 *
 * Pins and peripherals (register names from the device header, p18f4431.inc):
 *   PWM0/1  right H-bridge, legs A and B    PWM2/3  left H-bridge, legs A and B
 *           power-control PWM, free-running time base at FW_PWM_POSTSCALE x current_hz,
 *           complementary pairs with 1 us dead time; the time-base interrupt (postscaled
 *           to current_hz, high priority) is the scheduler's tick
 *   AN0/AN1 right/left current sensors, sampled together (groups A and B) on the PWM
 *           special-event trigger; results read from the ADC FIFO in the tick
 *   QEA/QEB (RA3/RA4) right encoder on the motion-feedback module's QEI, x4, 16 bits
 *   T0CKI (RC3) / T1CKI (RC0): left encoder, through a quadrature-to-up/down-pulse
 *           converter (LS7183): Timer0 counts up pulses, Timer1 down pulses, and the
 *           position is their difference (the 18F4431 has one QEI)
 *   RC6/RC7 EUSART TX/RX, FW_UART_BAUD, low-priority interrupts into a byte ring
 *
 * Compiled only by sdcc (make pic). Bit values are written as masks on whole registers
 * (datasheet DS39616 names in the comments) so that only register names are needed from
 * the device header. Not yet run on silicon or in gpsim (gpsim has no 18F4431 model). */
#include <pic18fregs.h>
#include "hal.h"
#include "hal_pic18f4431.h"
#include "fw_config.h"

#define RX_MASK 31u  /* 32-byte receive ring: 2.8 ms of line at 115200 baud */
static uint8_t rx_buf[RX_MASK + 1u];
static volatile uint8_t rx_head, rx_tail; /* head: interrupt, tail: background; one slot stays empty */
/* send: no ring, the interrupt sends the caller's frame buffer (fw_tx) in place */
static const uint8_t FW_DATA *tx_p;
static volatile uint8_t tx_n;   /* bytes still to send */
static uint32_t rx_lost;

#define HALF_DUTY (FW_PWM_DUTY_FULL / 2)

void hal_init(void) {
    /* statics set here too: the PIL start-up (crt0i) does not clear RAM */
    rx_head = rx_tail = 0;
    tx_n = 0;
    rx_lost = 0;
    /* ports: AN0, AN1 analog; RA2-RA4 encoder inputs; RC0, RC3 pulse inputs; RC7 RX in, RC6 TX out */
    ANSEL0 = 0x03;
    ANSEL1 = 0x00;
    TRISA = 0xFF;
    TRISC = (uint8_t)((TRISC | 0x89u) & (uint8_t)~0x40u);

    /* PWM time base: PTCON0 = PTOPS (postscale - 1) << 4, PTCKPS 1:1, PTMOD free-running */
    PTCON0 = (uint8_t)((FW_PWM_POSTSCALE - 1) << 4);
    PTPERL = (uint8_t)(FW_PWM_PTPER & 0xFF);
    PTPERH = (uint8_t)(FW_PWM_PTPER >> 8);
    PWMCON0 = 0x40;           /* PWMEN = 100: PWM0-PWM7 outputs; PMOD = 0000: complementary */
    PWMCON1 = 0x01;           /* OSYNC: override synchronised to the time base; updates enabled */
    DTCON = 20;               /* dead time 20 x 2 Tosc = 1 us */
    SEVTCMPL = (uint8_t)((FW_PWM_PTPER / 2) & 0xFF); /* ADC trigger mid-period */
    SEVTCMPH = (uint8_t)((FW_PWM_PTPER / 2) >> 8);
    OVDCONS = 0x00;           /* overridden outputs inactive */
    OVDCOND = 0x00;           /* bridge off until the firmware enables it */
    PDC0L = PDC1L = PDC2L = PDC3L = (uint8_t)(HALF_DUTY & 0xFF);
    PDC0H = PDC1H = PDC2H = PDC3H = (uint8_t)(HALF_DUTY >> 8);
    PTCON1 = 0x80;            /* PTEN */
    IPR3 |= 0x10;             /* PTIP: tick is high priority */
    PIE3 |= 0x10;             /* PTIE */

    /* right encoder: QEICON = VELM off (bit 7), QEIM = 110 (x4, reset on MAXCNT) */
    MAXCNTL = 0xFF;
    MAXCNTH = 0xFF;
    QEICON = 0x98;
    /* left encoder pulse counters: Timer0 16-bit on T0CKI, Timer1 16-bit (RD16) on T1CKI */
    T0CON = 0xA8;             /* TMR0ON, T0CS external, PSA no prescaler, 16-bit */
    T1CON = 0x83;             /* RD16, TMR1CS external, synchronised, TMR1ON */

    /* ADC: simultaneous groups A (AN0) and B (AN1), FIFO, right-justified, Fosc/64,
     * triggered by the PWM special event */
    ADCHS = 0x00;
    ADCON1 = 0x10;            /* FIFOEN */
    ADCON2 = 0x86;            /* ADFM, ACQT = 0, ADCS = Fosc/64 */
    ADCON3 = 0x10;            /* SSRC4: PWM special-event trigger */
    ADCON0 = 0x05;            /* ACMOD = 01 (groups A and B together), ADON */

    /* EUSART: BRG16 + BRGH, 8N1, receive interrupt low priority */
    BAUDCTL = 0x08;
    SPBRGH = (uint8_t)(FW_UART_SPBRG >> 8);
    SPBRG = (uint8_t)(FW_UART_SPBRG & 0xFF);
    TXSTA = 0x24;             /* TXEN, BRGH */
    RCSTA = 0x90;             /* SPEN, CREN */
    IPR1 &= (uint8_t)~0x30u;  /* RCIP, TXIP low */
    PIE1 |= 0x20;             /* RCIE */
}

void hal_adc_read(uint16_t FW_DATA *adc) {
    uint8_t FW_DATA *b = (uint8_t FW_DATA *)adc; /* little-endian */
    if (!(ADCON1 & 0x08)) {   /* BFEMT clear: the FIFO holds this period's pair */
        b[0] = ADRESL;
        b[1] = (uint8_t)(ADRESH & 0x03u);
        b[2] = ADRESL;
        b[3] = (uint8_t)(ADRESH & 0x03u);
    }                         /* else adc[] keeps the last pair */
}

void hal_qei_read(uint16_t FW_DATA *counts) {
    uint8_t h, l;
    do { /* POSCNT has no latch: re-read if the high byte moved */
        h = POSCNTH;
        l = POSCNTL;
    } while (h != POSCNTH);
    counts[0] = (uint16_t)(((uint16_t)h << 8) | l);
    l = TMR0L;                /* reading the low byte latches the high byte */
    h = TMR0H;
    counts[1] = (uint16_t)(((uint16_t)h << 8) | l);
    l = TMR1L;                /* RD16: same */
    h = TMR1H;
    counts[1] -= (uint16_t)(((uint16_t)h << 8) | l);
}

/* leg A duty of a bridge; leg B gets FULL - A: V = (A - B) / FULL x V_bus = d */
static uint16_t leg_a(int16_t d) {
    int32_t p;
    FW_MUL16_ISR(p, d, HALF_DUTY); /* tick interrupt only */
    return (uint16_t)(HALF_DUTY + (int16_t)FW_ASR32(p, 15));
}

void hal_pwm_write(const int16_t FW_DATA *duty_q15, uint8_t enable) {
    uint16_t a = leg_a(duty_q15[0]), b = (uint16_t)(FW_PWM_DUTY_FULL - a);
    PDC0L = (uint8_t)a; PDC0H = (uint8_t)(a >> 8);
    PDC1L = (uint8_t)b; PDC1H = (uint8_t)(b >> 8);
    a = leg_a(duty_q15[1]);
    b = (uint16_t)(FW_PWM_DUTY_FULL - a);
    PDC2L = (uint8_t)a; PDC2H = (uint8_t)(a >> 8);
    PDC3L = (uint8_t)b; PDC3H = (uint8_t)(b >> 8);
    OVDCOND = enable ? 0xFF : 0x00; /* off: all outputs forced inactive, the motors coast */
}

uint16_t hal_uart_getc(void) {
    uint8_t t = rx_tail, b;
    if (rx_head == t) return 0;
    b = rx_buf[t];
    rx_tail = (uint8_t)((t + 1u) & RX_MASK);
    return (uint16_t)(0x100u | b);
}

uint8_t hal_uart_tx_busy(void) { return (uint8_t)(tx_n != 0u); }

uint8_t hal_uart_write(const uint8_t FW_DATA *p, uint8_t n) {
    if (tx_n) return 0;       /* previous frame still going out */
    if (n == 0) return 1;
    tx_p = p;
    tx_n = n;                 /* the background writes these only while TXIE is off */
    PIE1 |= 0x10;             /* TXIE: the interrupt sends tx_p[0..n) */
    return 1;
}

uint32_t hal_uart_rx_overflows(void) {
    uint32_t v;
    INTCON &= (uint8_t)~0x40u; /* GIEL off while reading the 32-bit counter */
    v = rx_lost;
    INTCON |= 0x40;
    return v;
}

void hal_irq_disable(void) { INTCON &= (uint8_t)~0x80u; } /* GIEH: masks both priorities */
void hal_irq_enable(void) { INTCON |= 0x80; }

void hal_pic_isr_uart(void) {
    uint8_t h;
    while (PIR1 & 0x20) {     /* RCIF */
        h = rx_head;
        rx_buf[h] = RCREG;    /* the slot at head is free: one stays empty */
        h = (uint8_t)((h + 1u) & RX_MASK);
        if (h == rx_tail) rx_lost++;  /* full: the byte is dropped */
        else rx_head = h;
    }
    if (RCSTA & 0x02) {       /* OERR: restart the receiver */
        RCSTA &= (uint8_t)~0x10u;
        RCSTA |= 0x10;
        rx_lost++;
    }
    if ((PIE1 & 0x10) && (PIR1 & 0x10)) { /* TXIE and TXIF */
        if (tx_n) {
            TXREG = *tx_p++;
            tx_n--;
        }
        if (!tx_n) PIE1 &= (uint8_t)~0x10u;
    }
}
