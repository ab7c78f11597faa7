/*
 * PIL demo harness: int16 x int16 -> int32 products and int32 saturating adds.
 *
 * The same file builds with sdcc for PIC18 (run on gpsim, results read from RAM
 * at the .map addresses) and with gcc on the host (prints the same values), so
 * tools/pil/demo/run_demo.py can compare them bit for bit.
 *
 *  - out_c[i]   = (int32_t)va[i] * (int32_t)vb[i]      plain C99 (-> __mullong)
 *  - out_hw[i]  = wmr_mul16(va[i], vb[i])              PIC18 MULWF version
 *  - out_sat[j] = wmr_sat_add32(sa[j], sb[j])
 *  - hash_c / hash_hw: FNV-1a over N_HASH more products of pseudo-random
 *    operands (xorshift16), computed both ways
 *  - mismatch: number of i where the two multiply paths differ (on target)
 *  - mark() is called 4 times: [loop of N_VEC plain-C products] [loop of N_VEC
 *    wmr_mul16] [same loop doing no multiply] -- gpsim's cycle counter at each
 *    mark() entry gives cycles per call.
 */
#include <stdint.h>
#include "wmr_mul.h"

#if defined(__SDCC_pic16)
#include <pic18fregs.h>
#if defined(__18f4431) || defined(__18f2431) || defined(__18f4331) || defined(__18f2331)
#pragma config WDTEN=OFF, LVP=OFF     /* motor-control parts: no XINST, WDT is WDTEN */
/* 768 B of RAM: libsdcc's default 256-byte stack would take a whole bank */
#pragma stack 0x280 128
#else
#pragma config WDT=OFF, XINST=OFF, LVP=OFF
#endif
#endif

#define N_VEC 32
#define N_SAT 10
#define N_HASH 600

/* edge values first, the rest filled with xorshift16 values at run time */
static const int16_t edges[12] = {
    0, 1, -1, 32767, -32768, 2, -2, 181, -182, 1000, 503, -32767
};

int16_t va[N_VEC], vb[N_VEC];
volatile int32_t out_c[N_VEC];
volatile int32_t out_hw[N_VEC];
volatile int32_t out_sat[N_SAT];
volatile uint32_t hash_c, hash_hw;
volatile uint16_t mismatch;
volatile int32_t sink;
volatile uint8_t n_marks;

static const int32_t sa[N_SAT] = {
    0, 2147483647L, 2147483647L, (-2147483647L - 1), (-2147483647L - 1),
    1000000000L, -1000000000L, 2147483000L, -5, 123456789L
};
static const int32_t sb[N_SAT] = {
    0, 1, -1, -1, 1,
    1500000000L, -1500000000L, 647L, 5, -987654321L
};

static uint16_t rng;
static uint16_t xorshift16(void)
{
    rng ^= (uint16_t)(rng << 7);
    rng ^= (uint16_t)(rng >> 9);
    rng ^= (uint16_t)(rng << 8);
    return rng;
}

static uint32_t fnv1a(uint32_t h, int32_t v)
{
    uint8_t k;
    uint32_t u = (uint32_t)v;
    for (k = 0; k < 4; k++) {
        h ^= (uint8_t)(u & 0xFFu);
        h *= 16777619UL;
        u >>= 8;
    }
    return h;
}

void mark(void) { n_marks++; }
void done(void) { n_marks += 0; }

#if !defined(__SDCC)
#include <stdio.h>
static void print_arr(const char *name, const volatile int32_t *p, int n)
{
    int i;
    printf("%s =", name);
    for (i = 0; i < n; i++)
        printf(" %ld", (long)p[i]);
    printf("\n");
}
#endif

int main(void)
{
    uint16_t i, j;

    /* crt0i does not zero globals: initialise everything explicitly */
    rng = 0xACE1u;
    mismatch = 0;
    n_marks = 0;
    for (i = 0; i < N_VEC; i++) {
        if (i / 12 < 2) {            /* 2 x 12 edge pairs, then random */
            va[i] = edges[i % 12];
            vb[i] = edges[(i / 12) * 3 + 1 + (i % 3)];
        } else {
            va[i] = (int16_t)xorshift16();
            vb[i] = (int16_t)xorshift16();
        }
    }
    /* make sure the full corner set is covered */
    va[0] = -32768; vb[0] = -32768;
    va[1] = 32767;  vb[1] = 32767;
    va[2] = -32768; vb[2] = 32767;
    va[3] = -1;     vb[3] = -32768;

    mark();
    for (i = 0; i < N_VEC; i++)
        out_c[i] = (int32_t)va[i] * (int32_t)vb[i];
    mark();
    for (i = 0; i < N_VEC; i++)
        out_hw[i] = wmr_mul16(va[i], vb[i]);
    mark();
    for (i = 0; i < N_VEC; i++)
        sink = (int32_t)va[i] + (int32_t)vb[i];   /* loop overhead reference */
    mark();

    for (i = 0; i < N_VEC; i++)
        if (out_c[i] != out_hw[i])
            mismatch++;

    for (j = 0; j < N_SAT; j++)
        out_sat[j] = wmr_sat_add32(sa[j], sb[j]);

    hash_c = 2166136261UL;
    hash_hw = 2166136261UL;
    for (i = 0; i < N_HASH; i++) {
        int16_t a = (int16_t)xorshift16();
        int16_t b = (int16_t)xorshift16();
        int32_t pc = (int32_t)a * (int32_t)b;
        int32_t ph = wmr_mul16(a, b);
        hash_c = fnv1a(hash_c, pc);
        hash_hw = fnv1a(hash_hw, ph);
        if (pc != ph)
            mismatch++;
    }

    done();
#if defined(__SDCC)
    for (;;)
        ;
#else
    print_arr("out_c", out_c, N_VEC);
    print_arr("out_hw", out_hw, N_VEC);
    print_arr("out_sat", out_sat, N_SAT);
    printf("hash_c = %lu\nhash_hw = %lu\nmismatch = %u\n",
           (unsigned long)hash_c, (unsigned long)hash_hw, (unsigned)mismatch);
    return 0;
#endif
}
