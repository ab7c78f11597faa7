/* main_axis_pic.c: an axis controller's entry point and interrupt vectors (sdcc); the
 * same for the 18F4431 and its gpsim stand-in (only the HAL differs). */
#include "fw_axis.h"
#include "hal_axis.h"
#include <pic18fregs.h>
#include "hal_pic.h"
#include "hal_axis_pic.h"

#ifdef FW_STACK_GEN
#include "fw_stack.h"
#else
#pragma stack 0x200 128
#endif

/* the two vectors: which interrupt is in which is the HAL's (hal_axis_pic.h) */
void isr_high(void) __interrupt(1) { HAL_AX_PIC_ISR_HIGH(); }
void isr_low(void) __interrupt(2) { HAL_AX_PIC_ISR_LOW(); }

void main(void) {
    hal_ax_init();
    fw_axis_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) fw_axis_poll();
}
