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
    if (hal_pic_tick_pending() != 0u) fw_tick_isr();
}

/* low priority: PC link and axis link, ~56 entries per motion period (36 reply bytes, 20
 * request bytes at 1 Mbaud). Written in assembly: sdcc's prologue and epilogue of the C
 * version saved and restored 16 registers (~50 cycles of its ~100 per entry); this saves
 * the four it uses (W, STATUS, BSR, FSR0) into isr_low_ctx (tools/pil/image_run.py finds
 * the entries and exits by the writes and reads of isr_low_ctx[0]). In order: EUSART2 receive
 * (RC2IF: al_buf[al_head] = RCREG2, the head advances unless the ring is full), its
 * overrun restart, transmit (TX2IE and TX2IF: TXREG2 = *al_p++, TX2IE off after the last
 * byte), then EUSART1 the same with rx_lost counted. SFRs by address (access bank). */
uint8_t isr_low_ctx[5]; /* STATUS, W, BSR, FSR0L, FSR0H (hal_pic18f26k22.h) */
#define HAL_RX_RING(RCIF_REG, RCIF_BIT, RCREG, BUF, HEAD, TAIL, MASK, FULL, L) \
    "\tBTFSS\t" RCIF_REG ", " RCIF_BIT ", 0\n\tBRA\t" L "_done\n" \
    "\tBANKSEL\t" HEAD "\n\tMOVF\t" HEAD ", 0, 1\n\tLFSR\t0, " BUF "\n" \
    "\tMOVFF\t" RCREG ", 0xFEB\n" /* PLUSW0: BUF[head] */ \
    "\tINCF\t0xFE8, 0, 0\n\tANDLW\t" MASK "\n" \
    "\tBANKSEL\t" TAIL "\n\tCPFSEQ\t" TAIL ", 1\n\tBRA\t" L "_put\n" FULL "\tBRA\t" L "_done\n" \
    L "_put:\n\tBANKSEL\t" HEAD "\n\tMOVWF\t" HEAD ", 1\n" L "_done:\n"
#define HAL_TX_PTR(TXIE_REG, TXIF_REG, BIT, TXREG, PTR, N, L) \
    "\tBTFSS\t" TXIE_REG ", " BIT ", 0\n\tBRA\t" L "_done\n" \
    "\tBTFSS\t" TXIF_REG ", " BIT ", 0\n\tBRA\t" L "_done\n" \
    "\tMOVFF\t" PTR ", 0xFE9\n\tMOVFF\t" PTR "+1, 0xFEA\n\tMOVFF\t0xFEE, " TXREG "\n" \
    "\tMOVFF\t0xFE9, " PTR "\n\tMOVFF\t0xFEA, " PTR "+1\n" \
    "\tBANKSEL\t" N "\n\tDECF\t" N ", 1, 1\n\tBTFSC\t0xFD8, 2, 0\n\tBCF\t" TXIE_REG ", " BIT ", 0\n" L "_done:\n"
#define HAL_OERR(RCSTA, L, LOST) \
    "\tBTFSS\t" RCSTA ", 1, 0\n\tBRA\t" L "_done\n\tBCF\t" RCSTA ", 4, 0\n\tBSF\t" RCSTA ", 4, 0\n" LOST L "_done:\n"
/* rx_lost++ (uint32, each byte banked: the carry runs up) */
#define HAL_LOST_INC(L) \
    "\tBANKSEL\t_rx_lost\n\tINCF\t_rx_lost, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+1\n\tINCF\t_rx_lost+1, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+2\n\tINCF\t_rx_lost+2, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+3\n\tINCF\t_rx_lost+3, 1, 1\n" L "_lost:\n"
/* the ring masks as assembly literals below (gpasm takes no C suffix) */
typedef char isr_low_masks_match[AL_MASK == 127u && RX_MASK == 31u ? 1 : -1];
#pragma save
#pragma disable_warning 85
void isr_low(void) __interrupt(2) __naked {
    __asm__(
        "\tMOVFF\t0xFD8, _isr_low_ctx\n\tMOVFF\t0xFE8, _isr_low_ctx+1\n\tMOVFF\t0xFE0, _isr_low_ctx+2\n"
        "\tMOVFF\t0xFE9, _isr_low_ctx+3\n\tMOVFF\t0xFEA, _isr_low_ctx+4\n"
        HAL_RX_RING("0xFA4", "5", "0xF74", "_al_buf", "_al_head", "_al_tail", "127", "", "isr_l_rc2")
        HAL_OERR("0xF71", "isr_l_oe2", "")
        HAL_TX_PTR("0xFA3", "0xFA4", "4", "0xF73", "_al_p", "_al_n", "isr_l_tx2")
        HAL_RX_RING("0xF9E", "5", "0xFAE", "_rx_buf", "_rx_head", "_rx_tail", "31", HAL_LOST_INC("isr_l_rf1"), "isr_l_rc1")
        HAL_OERR("0xFAB", "isr_l_oe1", HAL_LOST_INC("isr_l_ol1"))
        HAL_TX_PTR("0xF9D", "0xF9E", "4", "0xFAD", "_tx_p", "_tx_n", "isr_l_tx1")
        "\tMOVFF\t_isr_low_ctx+4, 0xFEA\n\tMOVFF\t_isr_low_ctx+3, 0xFE9\n\tMOVFF\t_isr_low_ctx+2, 0xFE0\n"
        "\tMOVFF\t_isr_low_ctx+1, 0xFE8\n\tMOVFF\t_isr_low_ctx, 0xFD8\n\tRETFIE\t0\n");
}
#pragma restore

void main(void) {
    hal_init();
    fw_init();
    RCON |= 0x80;             /* IPEN: two interrupt priorities */
    INTCON |= 0xC0;           /* GIEH, GIEL */
    for (;;) {
        fw_background();
    }
}
