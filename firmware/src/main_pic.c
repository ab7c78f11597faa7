/* main_pic.c: PIC18F4431 entry point and interrupt vectors (sdcc). */
#include <pic18fregs.h>
#include "fw_app.h"
#include "hal.h"
#include "hal_pic18f4431.h"

#pragma config OSC = HSPLL, WDTEN = OFF, LVP = OFF, PWMPIN = OFF
/* software stack (FSR1): libsdcc's default takes a whole 256-byte bank, which leaves the
 * 18F4431's 768 B too small for the statics. 168 B at the top of bank 2 (0x258..0x2FF;
 * sdcc's small stack model keeps it within one bank). tools/pic_stack.py computes the worst
 * case (main + both interrupts: 164 B for the default image when this was set) and
 * `make -C firmware pic` fails if the map reserves less than that. */
#pragma stack 0x258 168

/* high priority: the PWM time-base interrupt at current_hz is the scheduler's tick */
void isr_high(void) __interrupt(1) {
    if (PIR3 & 0x10) {        /* PTIF */
        PIR3 &= (uint8_t)~0x10u;
        fw_tick_isr();
        /* the next tick came before we finished (fw_cnt_inc is the background's) */
        if (PIR3 & 0x10) fw_cnt[FW_CNT_CURRENT_OVERRUN]++;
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
