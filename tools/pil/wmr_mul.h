/*
 * wmr_mul.h -- fixed-point helpers for the WMR control code (header only).
 *
 *   int32_t wmr_mul16(int16_t a, int16_t b);      exact a*b, 16x16 -> 32 signed
 *   int32_t wmr_sat_add32(int32_t a, int32_t b);  a+b saturated to [INT32_MIN, INT32_MAX]
 *
 * On sdcc's pic16 port (PIC18) wmr_mul16 uses the 8x8 hardware multiplier
 * (four MULWF + sign correction) instead of the software 32x32 __mullong that
 * `(int32_t)a * (int32_t)b` compiles to.  Everywhere else it is plain C99 and
 * `static inline`.  Both are bit-identical (checked on gpsim against gcc, see
 * tools/pil/README.md).
 *
 * PIC18 caveats:
 *  - NOT reentrant: operands go through one static scratch block, so do not
 *    call it both from an ISR and from the code that ISR interrupts.
 *  - `static` and `__naked` on sdcc: each translation unit that includes this
 *    header gets its own copy (about 150 bytes of code, 9 bytes of RAM).
 *    It relies on sdcc 4.2's pic16 calling convention (args on the FSR1
 *    stack, result in WREG/PRODL/PRODH/FSR0L); re-check on a new sdcc.
 *  - The asm addresses PRODL/PRODH/WREG/BSR by their absolute SFR addresses,
 *    which are the same on every PIC18.
 *  - Remember: `int` is 16 bits on sdcc.  Never write `int32_t r = a * b;`
 *    with int16 operands -- cast before multiplying, or call wmr_mul16().
 */
#ifndef WMR_MUL_H
#define WMR_MUL_H

#include <stdint.h>

#if defined(__SDCC_pic16)

/* scratch: a (0..1), b (2..3), r (4..7), saved BSR (8); one struct = one bank */
static struct { int16_t a; int16_t b; int32_t r; uint8_t bsr; } wmr__mul_s;

/* __naked: sdcc's pic16 calling convention is used directly.  On entry the
 * arguments are on the software stack at FSR1+1 (a.lo, a.hi, b.lo, b.hi); the
 * 32-bit result is returned in WREG (byte 0), PRODL, PRODH, FSR0L (byte 3);
 * the caller pops the arguments. */
#pragma save
#pragma disable_warning 85
static int32_t wmr_mul16(int16_t a, int16_t b) __naked
{
    __asm
        MOVFF   0xFE0, _wmr__mul_s+8      ; save BSR
        MOVLW   1
        MOVFF   0xFE3, _wmr__mul_s+0      ; a.lo = PLUSW1[1]
        MOVLW   2
        MOVFF   0xFE3, _wmr__mul_s+1      ; a.hi
        MOVLW   3
        MOVFF   0xFE3, _wmr__mul_s+2      ; b.lo
        MOVLW   4
        MOVFF   0xFE3, _wmr__mul_s+3      ; b.hi
        BANKSEL _wmr__mul_s
        ; r = (unsigned)a * (unsigned)b, partial products with MULWF
        MOVF    _wmr__mul_s+0, 0, 1       ; W = AL
        MULWF   _wmr__mul_s+2, 1          ; AL*BL
        MOVFF   0xFF4, _wmr__mul_s+5
        MOVFF   0xFF3, _wmr__mul_s+4
        MOVF    _wmr__mul_s+1, 0, 1       ; W = AH
        MULWF   _wmr__mul_s+3, 1          ; AH*BH
        MOVFF   0xFF4, _wmr__mul_s+7
        MOVFF   0xFF3, _wmr__mul_s+6
        MOVF    _wmr__mul_s+0, 0, 1       ; W = AL
        MULWF   _wmr__mul_s+3, 1          ; AL*BH
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__mul_s+5, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__mul_s+6, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__mul_s+7, 1, 1
        MOVF    _wmr__mul_s+1, 0, 1       ; W = AH
        MULWF   _wmr__mul_s+2, 1          ; AH*BL
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__mul_s+5, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__mul_s+6, 1, 1
        CLRF    0xFE8, 0
        ADDWFC  _wmr__mul_s+7, 1, 1
        ; signed correction: b < 0 -> r.hi -= a ; a < 0 -> r.hi -= b
        ; (MOVF leaves C alone, so each skipped/executed SUBWF/SUBWFB pair is consistent)
        MOVF    _wmr__mul_s+0, 0, 1
        BTFSC   _wmr__mul_s+3, 7, 1
        SUBWF   _wmr__mul_s+6, 1, 1
        MOVF    _wmr__mul_s+1, 0, 1
        BTFSC   _wmr__mul_s+3, 7, 1
        SUBWFB  _wmr__mul_s+7, 1, 1
        MOVF    _wmr__mul_s+2, 0, 1
        BTFSC   _wmr__mul_s+1, 7, 1
        SUBWF   _wmr__mul_s+6, 1, 1
        MOVF    _wmr__mul_s+3, 0, 1
        BTFSC   _wmr__mul_s+1, 7, 1
        SUBWFB  _wmr__mul_s+7, 1, 1
        ; return value: W, PRODL, PRODH, FSR0L
        MOVFF   _wmr__mul_s+7, 0xFE9
        MOVFF   _wmr__mul_s+6, 0xFF4
        MOVFF   _wmr__mul_s+5, 0xFF3
        MOVFF   _wmr__mul_s+8, 0xFE0      ; restore BSR
        MOVFF   _wmr__mul_s+4, 0xFE8      ; W = r.lo (last: MOVFF does not touch W otherwise)
        RETURN
    __endasm;
}
#pragma restore

#else /* plain C99 (gcc host build, or sdcc ports without MULWF) */

static inline int32_t wmr_mul16(int16_t a, int16_t b)
{
    return (int32_t)a * (int32_t)b;
}

#endif

#if defined(__SDCC)
#define WMR__STATIC_INLINE static
#else
#define WMR__STATIC_INLINE static inline
#endif

WMR__STATIC_INLINE int32_t wmr_sat_add32(int32_t a, int32_t b)
{
    if (b > 0 && a > INT32_MAX - b)
        return INT32_MAX;
    if (b < 0 && a < INT32_MIN - b)
        return INT32_MIN;
    return a + b;
}

#endif /* WMR_MUL_H */
