/*
 * Minimal reproducer of the sdcc 4.2.0 pic16 fault behind the PIL mismatches of the
 * first generated laws (tools/pil/README.md, "sdcc fault"): a 32-bit right shift by 15
 * whose result sdcc allocates to the operand's own registers.
 *
 *   r = a + ((b + 16384) >> 15)   with a = 0, b = -1134575620 (so y = b + 16384 = -1134559236)
 *   correct (gcc):  -34625  (y >> 15)
 *   sdcc pic16:     -34626  (default options and --nolospre --nogcse alike)
 *
 * The code for `y >> 15` (y in r0x00..r0x03, result in the same registers) is
 *     MOVF r0x01,W / MOVWF r0x00 / MOVF r0x02,W / MOVWF r0x01     <- bytes moved down first
 *     RLCF r0x01,W / RLCF r0x02,W / MOVWF r0x00 ...               <- then read again
 * so bit 0 of the result is bit 7 of byte 2 instead of byte 1: off by one whenever those
 * bits differ. (The shift-by-8-then-by-7 code of shiftR2Left2Result reads its operand
 * after it moved the bytes; shifts by 1..14, 16..31, and left shifts, were right here.)
 * In a smaller function the result lands in other registers and the answer is right, which
 * is why it looked context-dependent. Work-around in the generated code (wmr_fixed.h):
 * WMR_ASR32(x, s) = (x >> (s / 8 * 8)) >> (s % 8): a byte shift, then < 8 bits.
 *
 *   . tools/pil-env.sh; cd /tmp && "$SDCC" $SDCC_PIC16_FLAGS -p18f4520 \
 *       /work/main/tools/pil/harness/repro/sdcc_shr15.c
 *   python3 /work/main/tools/pil/gpsim_run.py /tmp/sdcc_shr15.cod --int32 r:3
 *     -> r = [-34626, -34625, -34625]   (r[0] wrong; r[1], r[2]: the work-around forms)
 *   gcc -w tools/pil/harness/repro/sdcc_shr15.c && ./a.out   -> -34625 -34625 -34625
 */
#include <stdint.h>
#if defined(__SDCC_pic16)
#include <pic18fregs.h>
#pragma config WDT=OFF, XINST=OFF, LVP=OFF
#else
#include <stdio.h>
#endif
volatile int32_t r[3];
int32_t in[2];
void done(void) {}
void main(void)
{
    in[0] = 0;
    in[1] = INT32_C(-1134575620);
    { int32_t a = in[0]; int32_t b = in[1]; int32_t y = b + 16384L; r[0] = a + (y >> 15); }
    { int32_t a = in[0]; int32_t b = in[1]; int32_t y = b + 16384L; r[1] = a + ((y >> 8) >> 7); }
    { int32_t a = in[0]; int32_t b = in[1]; int32_t y = b + 16384L; r[2] = a + ((y >> 14) >> 1); }
    done();
#if defined(__SDCC_pic16)
    for (;;) ;
#else
    printf("%ld %ld %ld\n", (long)r[0], (long)r[1], (long)r[2]);
#endif
}
