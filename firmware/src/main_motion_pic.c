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

/* low priority: the motion tick (PC-link watchdog, release of the motion step); the link
 * interrupt below may nest inside it (a byte every 160 cycles on the axis link) */
void isr_low(void) __interrupt(2);
void isr_low(void) __interrupt(2) {
    if (hal_pic_tick_pending() != 0u) {
        fw_tick_isr();
    }
}

/* high priority: PC link and axis link, ~47 entries per motion period (36 reply bytes, 11
 * request bytes at 1 Mbaud). Written in assembly, and high priority so that W, STATUS and
 * BSR come back from the shadow registers (RETFIE 1: only the high-priority interrupt may
 * use them, and no other code does); it saves FSR0 only, into isr_link_ctx
 * (tools/pil/image_run.py finds the entries and exits by the write and the read of
 * isr_link_ctx[0]). One source per entry, the axis link's first (a source still pending
 * enters again at once): EUSART2 receive (RC2IF: al_buf[al_head] = RCREG2, the head
 * advances unless the ring is full; then its overrun restart), transmit (TX2IE and TX2IF:
 * TXREG2 = *al_p++, TX2IE off after the last byte), then EUSART1 the same with rx_lost
 * counted. SFRs by address (access bank); every path leaves through one epilogue. */
uint8_t isr_link_ctx[2]; /* FSR0L, FSR0H (hal_pic18f26k22.h) */
void isr_link(void) __naked;
#define HAL_RX_RING(RCIF_REG, RCIF_BIT, RCREG, BUF, HEAD, TAIL, MASK, FULL, L, NEXT) \
    "\tBTFSS\t" RCIF_REG ", " RCIF_BIT ", 0\n\tBRA\t" NEXT "\n" \
    "\tBANKSEL\t" HEAD "\n\tMOVF\t" HEAD ", 0, 1\n\tLFSR\t0, " BUF "\n" \
    "\tMOVFF\t" RCREG ", 0xFEB\n" /* PLUSW0: BUF[head] */ \
    "\tINCF\t0xFE8, 0, 0\n\tANDLW\t" MASK "\n" \
    "\tBANKSEL\t" TAIL "\n\tCPFSEQ\t" TAIL ", 1\n\tBRA\t" L "_put\n" FULL "\tBRA\t" L "_done\n" \
    L "_put:\n\tBANKSEL\t" HEAD "\n\tMOVWF\t" HEAD ", 1\n" L "_done:\n"
#define HAL_TX_PTR(TXIE_REG, TXIF_REG, BIT, TXREG, PTR, N, NEXT) \
    "\tBTFSS\t" TXIE_REG ", " BIT ", 0\n\tBRA\t" NEXT "\n" \
    "\tBTFSS\t" TXIF_REG ", " BIT ", 0\n\tBRA\t" NEXT "\n" \
    "\tMOVFF\t" PTR ", 0xFE9\n\tMOVFF\t" PTR "+1, 0xFEA\n\tMOVFF\t0xFEE, " TXREG "\n" \
    "\tMOVFF\t0xFE9, " PTR "\n\tMOVFF\t0xFEA, " PTR "+1\n" \
    "\tBANKSEL\t" N "\n\tDECF\t" N ", 1, 1\n\tBTFSC\t0xFD8, 2, 0\n\tBCF\t" TXIE_REG ", " BIT ", 0\n" \
    "\tBRA\tisr_h_exit\n"
/* an overrun stops the receiver: restart it (CREN off, on) */
#define HAL_OERR(RCSTA, L, LOST) \
    "\tBTFSS\t" RCSTA ", 1, 0\n\tBRA\tisr_h_exit\n\tBCF\t" RCSTA ", 4, 0\n\tBSF\t" RCSTA ", 4, 0\n" LOST \
    "\tBRA\tisr_h_exit\n"
/* rx_lost++ (uint32, each byte banked: the carry runs up) */
#define HAL_LOST_INC(L) \
    "\tBANKSEL\t_rx_lost\n\tINCF\t_rx_lost, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+1\n\tINCF\t_rx_lost+1, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+2\n\tINCF\t_rx_lost+2, 1, 1\n\tBNC\t" L "_lost\n" \
    "\tBANKSEL\t_rx_lost+3\n\tINCF\t_rx_lost+3, 1, 1\n" L "_lost:\n"
/* the ring masks as assembly literals below (gpasm takes no C suffix) */
typedef char isr_link_masks_match[AL_MASK == 127u && RX_MASK == 31u ? 1 : -1];
#pragma save
#pragma disable_warning 85
void isr_link(void) __naked {
    __asm__(
        "\tMOVFF\t0xFE9, _isr_link_ctx\n\tMOVFF\t0xFEA, _isr_link_ctx+1\n"
        HAL_RX_RING("0xFA4", "5", "0xF74", "_al_buf", "_al_head", "_al_tail", "127", "", "isr_h_rc2", "isr_h_tx2")
        HAL_OERR("0xF71", "isr_h_oe2", "")
        "isr_h_tx2:\n"
        HAL_TX_PTR("0xFA3", "0xFA4", "4", "0xF73", "_al_p", "_al_n", "isr_h_rc1")
        "isr_h_rc1:\n"
        HAL_RX_RING("0xF9E", "5", "0xFAE", "_rx_buf", "_rx_head", "_rx_tail", "31", HAL_LOST_INC("isr_h_rf1"), "isr_h_rc1", "isr_h_tx1")
        HAL_OERR("0xFAB", "isr_h_oe1", HAL_LOST_INC("isr_h_ol1"))
        "isr_h_tx1:\n"
        HAL_TX_PTR("0xF9D", "0xF9E", "4", "0xFAD", "_tx_p", "_tx_n", "isr_h_exit")
        "isr_h_exit:\n"
        "\tMOVFF\t_isr_link_ctx+1, 0xFEA\n\tMOVFF\t_isr_link_ctx, 0xFE9\n\tRETFIE\t1\n");
}
/* the vector (its body would overlap the low vector at 0x18) */
void isr_high(void) __interrupt(1) __naked;
void isr_high(void) __interrupt(1) __naked {
    __asm__("\tGOTO\t_isr_link\n");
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
