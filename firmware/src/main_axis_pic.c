/* main_axis_pic.c: an axis controller's entry point and interrupt vectors (sdcc); the
 * same for the 18F4431 and its gpsim stand-in (only the HAL differs). */
#include <stddef.h>
#include "fw_axis.h"
#include "hal_axis.h"
#include <pic18fregs.h>
#include "hal_pic.h"
#include "hal_axis_pic.h"
#define WMR_ASM16_AT_ONLY 1
#include "wmr_asm16.h"          /* WMR_CURRENT_LOOP_1_AT_ASM, in the tick (hal_axis_pic.h) */

#ifdef FW_STACK_GEN
#include "fw_stack.h"
#else
#pragma stack 0x200 128
#endif

/* the two interrupts, both in assembly: the tick (HAL_AX_PIC_TICK_ASM, around the C
 * fw_axis_tick_isr) and the link (HAL_AX_PIC_LINK_ASM); which is in which vector is the
 * HAL's (hal_axis_pic.h). sdcc places a __naked handler at its vector, where the high one
 * has no room before the low vector: it jumps to its handler, isr_high; the low one, isr_low,
 * is placed at its vector (0x18) whole, nothing following it there (the names
 * tools/pil/image_run.py and tools/pic_stack.py look for). */
uint8_t ax_tick_ctx[5];
uint8_t ax_tick_w[7];
uint8_t ax_fc_w[3];
uint8_t ax_rq_w[5];
uint8_t ax_crc_s[16];
uint8_t ax_crc_ta[16];

/* ax_crc_ta (hal_axis_pic.h): zlib's CRC state, before its final complement, after the one
 * byte TA, for the request's two TAs and the two axes' replies (little-endian, 4 bytes
 * each) */
static void ax_crc_ta_init(void) {
    static uint8_t ta;
    uint8_t i;
    uint32_t c;
    for (i = 0u; i < 4u; i++) {
        ta = (uint8_t)(((i < 2u) ? FW_AL_REQ : FW_AL_REP) | (i & 1u));
        c = ~fw_crc32(&ta, 1u);
        ax_crc_ta[4u * i] = (uint8_t)c;
        ax_crc_ta[(4u * i) + 1u] = (uint8_t)(c >> 8);
        ax_crc_ta[(4u * i) + 2u] = (uint8_t)(c >> 16);
        ax_crc_ta[(4u * i) + 3u] = (uint8_t)(c >> 24);
    }
}
/* the assembly reads and writes fw_ax's fields at these offsets, and masks the ring's
 * index with 0x1F */
typedef char ax_asm_layout[((AX_RX_MASK == 31u) && (offsetof(fw_axis_t, kick) == 0u) && (offsetof(fw_axis_t, on) == 1u) &&
                               (offsetof(fw_axis_t, tripped) == 2u) && (offsetof(fw_axis_t, tx_wait) == 3u) &&
                               (offsetof(fw_axis_t, ticks) == 4u) && (offsetof(fw_axis_t, stamp) == 5u) &&
                               (offsetof(fw_axis_t, i_ref) == 6u) && (offsetof(fw_axis_t, i_meas) == 8u) &&
                               (offsetof(fw_axis_t, duty) == 10u) && (offsetof(fw_axis_t, overruns) == 12u) &&
                               (offsetof(fw_axis_t, age) == 14u) && (offsetof(fw_axis_t, adc) == 15u) &&
                               (offsetof(fw_axis_t, integ) == 17u) && (offsetof(fw_axis_t, tx) == HAL_AX_TX_OFF) &&
                               (offsetof(fw_axis_t, rx_ticks) == 25u) && (offsetof(fw_axis_t, rx) == 26u) &&
                               (offsetof(fw_al_rx_t, buf) == 0u) && (offsetof(fw_al_rx_t, ta_lo) == 21u) &&
                               (offsetof(fw_al_rx_t, ta_hi) == 22u) &&
                               (FW_AL_REQ_FRAME == 11u) && (FW_AL_SYNC == 0x5Au) &&
                               (offsetof(fw_axis_t, wheel) == 19u) && (offsetof(fw_axis_t, reverse) == 20u) &&
                               (offsetof(fw_axis_t, last_seq) == 21u) && (offsetof(fw_axis_t, have_seq) == 22u) &&
                               (offsetof(fw_axis_t, missed) == 23u) && (offsetof(fw_al_rx_t, bad) == 23u) &&
                               (FW_AL_REP == 0x80u) && (FW_AL_REQ == 0x40u) && (FW_AL_MODE_ON == 1u) && (FW_AL_BRIDGE_ON == 1u) &&
                               (FW_AL_WD_TRIPPED == 2u) &&
                               (FW_AL_REP_FRAME == 0x12u)) ? 1 : -1];
void isr_high(void) __naked;
void ax_vec_high(void) __interrupt(1) __naked;
void isr_low(void) __interrupt(2) __naked;
#pragma save
#pragma disable_warning 85
void ax_vec_high(void) __interrupt(1) __naked { __asm__("\tGOTO\t_isr_high\n"); }
void fw_axis_tick_isr(void) __naked { HAL_AX_PIC_TICK_BODY_ASM(); }
#if HAL_AX_TICK_HIGH
void isr_high(void) __naked { HAL_AX_PIC_TICK_ASM(); }
void isr_low(void) __interrupt(2) __naked { HAL_AX_PIC_LINK_ASM(); }
#else
void isr_high(void) __naked { HAL_AX_PIC_LINK_ASM(); }
void isr_low(void) __interrupt(2) __naked { HAL_AX_PIC_TICK_ASM(); }
#endif
void hal_ax_frame_check(void) __naked { HAL_AX_PIC_FRAME_CHECK_ASM(); }
void hal_ax_request(void) __naked { HAL_AX_PIC_REQUEST_ASM(); }
#pragma restore

void main(void) {
    ax_crc_ta_init(); /* before the tick's timer starts (hal_ax_init): interrupts are off */
    hal_ax_init();
    fw_axis_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) {
        fw_axis_poll();
    }
}
