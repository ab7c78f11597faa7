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

/* high priority: the axis link's EUSART (a byte every 10 us at 1 Mbaud) */
void isr_high(void) __interrupt(1) { HAL_AX_PIC_ISR_LINK(); }

/* low priority: the current-loop tick */
void isr_low(void) __interrupt(2) {
    if (hal_ax_pic_tick_pending()) {
        fw_axis_tick_isr();
        if (hal_ax_pic_tick_again()) fw_ax.overruns++; /* the next tick came before we finished */
    }
}

void main(void) {
    hal_ax_init();
    fw_axis_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) fw_axis_poll();
}
