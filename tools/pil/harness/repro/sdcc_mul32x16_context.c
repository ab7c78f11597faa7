/*
 * Reproducer found by the PIL run (tools/pil/harness): the first steps of
 * wmr_current_loop (generated/paper/c/wmr_control.c) for the vector
 * i_ref = -32768, i_meas = 28844, integ = 32767, copied out with wmr_fixed.h.
 *
 *   gcc:                r[7] = t5 = -52950834  (correct: round(-105695232 * 16416 / 2^15))
 *   sdcc 4.2.0 pic16 on gpsim (PIC18F4520, --nolospre --nogcse and default):
 *                       r[7] = t5 = -1
 *
 * It needs the wmr_fixed.h of the first rendering (helpers with run-time shift counts):
 *   git show 48780fe:generated/paper/c/wmr_fixed.h > /tmp/wmr_fixed.h   (and -I/tmp)
 * Cause (found in the .asm): sdcc inlines wmr_mul32x16_rshr here, and in its last line
 * `return (x + (y >> 15)) >> (s - 15u);` it keeps the count s - 15 in r0x16, then reuses
 * r0x16 for byte 3 of the value being shifted (MOVFF r0x1c, r0x16) and shifts by that
 * byte: a register-allocation fault of variable 32-bit shifts, so it depends on the
 * surrounding code. The same code also hits the in-place shift-by-15 fault of
 * sdcc_shr15.c. The generated C now has only literal shift counts and splits every right
 * shift (WMR_ASR32), which avoids both (tools/pil/README.md, "sdcc fault found").
 *   . tools/pil-env.sh; cd /tmp && "$SDCC" $SDCC_PIC16_FLAGS -p18f4520 \
 *       -I/tmp --nolospre --nogcse /work/main/tools/pil/harness/repro/sdcc_mul32x16_context.c
 *   python3 tools/pil/gpsim_run.py /tmp/sdcc_mul32x16_context.cod --int32 r:11
 *   gcc -w -I /tmp tools/pil/harness/repro/sdcc_mul32x16_context.c && ./a.out
 */
#include <stdint.h>
#include "wmr_fixed.h"
#if defined(__SDCC_pic16)
#include <pic18fregs.h>
#pragma config WDT=OFF, XINST=OFF, LVP=OFF
#else
#include <stdio.h>
#endif
volatile int32_t r[12];
int16_t in[3] = {-32768, 28844, 32767};
void done(void) {}
void main(void)
{
    const int16_t a_i_ref_0 = wmr_clamp16(in[0], -27033, 27033);
    const int16_t a_i_meas_0 = wmr_clamp16(in[1], -27033, 27033);
    const int16_t a_integ_0 = wmr_clamp16(in[2], -16384, 16384);
    const int32_t t1 = wmr_max32(-24576, (int32_t)a_i_ref_0);
    const int32_t t2 = wmr_min32(24576, t1);
    const int32_t t3 = -(int32_t)a_i_meas_0 + t2;
    const int32_t t4 = wmr_shl32(t3, 11);
    const int32_t t5 = wmr_mul32x16_rshr(t4, 16416, 15);
    const int32_t t6 = wmr_shl32(a_integ_0, 15) + wmr_rshr32(t5, 1);
    r[0] = a_i_ref_0; r[1] = a_i_meas_0; r[2] = a_integ_0; r[3] = t1; r[4] = t2; r[5] = t3; r[6] = t4; r[7] = t5; r[8] = t6;
    r[9] = wmr_shl32(a_integ_0, 15); r[10] = wmr_rshr32(t5, 1);
    done();
#if defined(__SDCC_pic16)
    for (;;) ;
#else
    { int i; for (i = 0; i < 11; i++) printf("%ld ", (long)r[i]); printf("\n"); }
#endif
}
