/* main_axis_pic.c: an axis controller's entry point and interrupt vectors (sdcc); the
 * same for the 18F4431 and its gpsim stand-in (only the HAL differs). */
#include <stddef.h>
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

/* the two vectors: the tick in C (HAL_AX_PIC_ISR_TICK), the link in assembly
 * (HAL_AX_PIC_LINK_ASM); which is in which is the HAL's (hal_axis_pic.h) */
uint8_t ax_link_ctx[6];
/* the link interrupt's assembly reads fw_ax.ticks at _fw_ax+4 */
typedef char ax_ticks_offset_is_4[(offsetof(fw_axis_t, ticks) == 4u) ? 1 : -1];
#pragma save
#pragma disable_warning 85
#if HAL_AX_TICK_HIGH
void isr_high(void) __interrupt(1) { HAL_AX_PIC_ISR_TICK(); }
void isr_low(void) __interrupt(2) __naked { HAL_AX_PIC_LINK_ASM("isr_l_link"); }
#else
/* a naked high-priority handler is placed at the vector itself: it jumps to the handler */
void ax_link_isr(void) __naked;
void isr_high(void) __interrupt(1) __naked { __asm__("\tGOTO\t_ax_link_isr\n"); }
void ax_link_isr(void) __naked { HAL_AX_PIC_LINK_ASM("ax_link"); }
void isr_low(void) __interrupt(2) { HAL_AX_PIC_ISR_TICK(); }
#endif
#pragma restore

void main(void) {
    hal_ax_init();
    fw_axis_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) fw_axis_poll();
}
