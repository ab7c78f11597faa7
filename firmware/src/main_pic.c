/* main_pic.c: PIC18F4431 entry point and interrupt vectors (sdcc). */
#include <pic18fregs.h>
#include "fw_app.h"
#include "hal.h"
#include "hal_pic18f4431.h"

#pragma config OSC = HSPLL, WDTEN = OFF, LVP = OFF, PWMPIN = OFF
/* software stack (FSR1): libsdcc's default takes a whole 256-byte bank, which leaves the
 * 18F4431's 768 B too small for the statics. 80 B at the top of bank 2; see README.md
 * ("Stack") for why this is NOT shown to be enough yet. */
#pragma stack 0x2B0 80

/* high priority: the PWM time-base interrupt at current_hz is the scheduler's tick */
void isr_high(void) __interrupt(1) {
    if (PIR3 & 0x10) {        /* PTIF */
        PIR3 &= (uint8_t)~0x10u;
        fw_tick_isr();
        if (PIR3 & 0x10) fw_cnt_inc(FW_CNT_CURRENT_OVERRUN); /* the next tick came before we finished */
    }
}

/* low priority: serial link */
void isr_low(void) __interrupt(2) { hal_pic_isr_uart(); }

void main(void) {
    hal_init();
    fw_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) fw_background();
}
