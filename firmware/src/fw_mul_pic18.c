/* fw_mul_pic18.c: the firmware's 16 x 16 -> 32 multiply on the PIC18 (sdcc pic16 only; see
 * FW_MUL16_ISR / FW_MUL16_BG in fw_port.h). Device-independent (SFRs by address, the same on
 * every PIC18), so tests/test_pic_stack.py runs it on gpsim's 18F4520 against Python.
 *
 * r = a * b, signed, exactly: the body of tools/pil/wmr_mul.h's wmr__mul16s (checked bit for
 * bit against gcc on gpsim there) on a scratch block of its own: unsigned partial products
 * AL*BL, AH*BH, AL*BH, AH*BL with MULWF, then r.hi -= a if b < 0 and r.hi -= b if a < 0. BSR
 * is saved in the block and restored. Two copies, one per context (tick interrupt,
 * background), each with its own block: neither can be entered while it runs. */
#include <stdint.h>
#include "fw_port.h"

fw_mul_t fw_mul_isr_s;
fw_mul_t fw_mul_bg_s;
#pragma save
#pragma disable_warning 85
#define FW__M(S, o) "_" #S "+" #o
#define FW_MUL16_BODY(S) __asm__( \
    "\tMOVFF\t0xFE0, " FW__M(S, 8) "\n\tBANKSEL\t_" #S "\n" \
    "\tMOVF\t" FW__M(S, 0) ", 0, 1\n\tMULWF\t" FW__M(S, 2) ", 1\n" \
    "\tMOVFF\t0xFF4, " FW__M(S, 5) "\n\tMOVFF\t0xFF3, " FW__M(S, 4) "\n" \
    "\tMOVF\t" FW__M(S, 1) ", 0, 1\n\tMULWF\t" FW__M(S, 3) ", 1\n" \
    "\tMOVFF\t0xFF4, " FW__M(S, 7) "\n\tMOVFF\t0xFF3, " FW__M(S, 6) "\n" \
    "\tMOVF\t" FW__M(S, 0) ", 0, 1\n\tMULWF\t" FW__M(S, 3) ", 1\n" \
    "\tMOVF\t0xFF3, 0, 0\n\tADDWF\t" FW__M(S, 5) ", 1, 1\n" \
    "\tMOVF\t0xFF4, 0, 0\n\tADDWFC\t" FW__M(S, 6) ", 1, 1\n" \
    "\tCLRF\t0xFE8, 0\n\tADDWFC\t" FW__M(S, 7) ", 1, 1\n" \
    "\tMOVF\t" FW__M(S, 1) ", 0, 1\n\tMULWF\t" FW__M(S, 2) ", 1\n" \
    "\tMOVF\t0xFF3, 0, 0\n\tADDWF\t" FW__M(S, 5) ", 1, 1\n" \
    "\tMOVF\t0xFF4, 0, 0\n\tADDWFC\t" FW__M(S, 6) ", 1, 1\n" \
    "\tCLRF\t0xFE8, 0\n\tADDWFC\t" FW__M(S, 7) ", 1, 1\n" \
    "\tMOVF\t" FW__M(S, 0) ", 0, 1\n\tBTFSC\t" FW__M(S, 3) ", 7, 1\n\tSUBWF\t" FW__M(S, 6) ", 1, 1\n" \
    "\tMOVF\t" FW__M(S, 1) ", 0, 1\n\tBTFSC\t" FW__M(S, 3) ", 7, 1\n\tSUBWFB\t" FW__M(S, 7) ", 1, 1\n" \
    "\tMOVF\t" FW__M(S, 2) ", 0, 1\n\tBTFSC\t" FW__M(S, 1) ", 7, 1\n\tSUBWF\t" FW__M(S, 6) ", 1, 1\n" \
    "\tMOVF\t" FW__M(S, 3) ", 0, 1\n\tBTFSC\t" FW__M(S, 1) ", 7, 1\n\tSUBWFB\t" FW__M(S, 7) ", 1, 1\n" \
    "\tMOVFF\t" FW__M(S, 8) ", 0xFE0\n\tRETURN\n")
void fw_mul16_isr(void) __naked { FW_MUL16_BODY(fw_mul_isr_s); }
void fw_mul16_bg(void) __naked { FW_MUL16_BODY(fw_mul_bg_s); }
#pragma restore
