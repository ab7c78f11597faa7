/* main_motion_pic.c: the motion controller's entry point and interrupt vectors (sdcc). */
#include <pic18fregs.h>
#include "fw_app.h"
#include "hal.h"
#include "hal_pic.h"
#include "hal_pic18f26k22.h"

/* software stack (FSR1), sized by tools/pic_stack.py: `make -C firmware pic` compiles this
 * file once with the fallback below, computes the worst case of main + both interrupts
 * from the image's .asm and compiles it again with FW_STACK_GEN: fw_stack.h then reserves
 * that, rounded up to 8 B, at the top of the bank given by the Makefile (sdcc's small
 * stack model keeps it in one bank); pic_stack.py --check verifies it against the map. */
#ifdef FW_STACK_GEN
#include "fw_stack.h"
#else
#pragma stack 0x300 256
#endif

/* high priority: the motion tick (PC-link watchdog, release of the motion step) */
void isr_high(void) __interrupt(1) {
    if (hal_pic_tick_pending()) fw_tick_isr();
}

/* low priority: PC link and axis link */
void isr_low(void) __interrupt(2) { HAL_PIC_ISR_UARTS(); }

void main(void) {
    hal_init();
    fw_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) fw_background();
}
