/* main_pic.c: PIC18F4431 entry point and interrupt vectors (sdcc). */
#include <pic18fregs.h>
#include "fw_app.h"
#include "hal.h"
#include "hal_pic18f4431.h"

#pragma config OSC = HSPLL, WDTEN = OFF, LVP = OFF, PWMPIN = OFF
/* software stack (FSR1): libsdcc's default takes a whole 256-byte bank, which leaves the
 * 18F4431's 768 B too small for the statics. `make -C firmware pic` compiles this file once
 * with the fallback below, computes the worst case of main + both interrupts from the
 * image's .asm (tools/pic_stack.py) and compiles it again with FW_STACK_GEN: fw_stack.h then
 * reserves exactly that, rounded up to 8 B, at the top of bank 2 (sdcc's small stack model
 * keeps it in one bank); after linking, pic_stack.py --check verifies it against the map. */
#ifdef FW_STACK_GEN
#include "fw_stack.h"
#else
#pragma stack 0x258 168
#endif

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
