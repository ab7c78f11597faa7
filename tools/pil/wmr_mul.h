/*
 * wmr_mul.h -- fixed-point helpers for the WMR control code (header only).
 *
 *   int32_t wmr_mul16(int16_t a, int16_t b);      exact a*b, 16x16 -> 32 signed
 *   int32_t wmr_sat_add32(int32_t a, int32_t b);  a+b saturated to [INT32_MIN, INT32_MAX]
 *   (WMR_MUL_LAWS_ONLY, which wmr_fixed.h defines, leaves out what the generated laws do not
 *   use: wmr_sat_add32 and the stack-argument wmr_mul32x16_rshr15; sdcc keeps unused static
 *   functions in the object, 0.6 KB of ROM)
 *   PIC18 only: int32_t wmr_mul32x16_rshr15(int32_t a, int16_t b);  round(a*b / 2^15)
 *   exactly, and WMR_MUL32X16_RSHR15 defined to it (wmr_fixed.h keeps its generic macro
 *   elsewhere)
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
 *  - `static` on sdcc: each translation unit that includes this header gets
 *    its own copy of the routines and of their scratch blocks. wmr_mul16 is
 *    `__naked` and relies on sdcc 4.2's pic16 calling convention (args on the
 *    FSR1 stack, result in WREG/PRODL/PRODH/FSR0L); re-check on a new sdcc.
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

/* scratch of the 32x16 multiply: a (0..3), b (4..5), r0..r1 (6..7), hi = r2..r5 (8..11),
 * saved BSR (12) */
static struct { int32_t a; int16_t b; uint8_t r[2]; int32_t hi; uint8_t bsr; } wmr__m32_s;

/*
 * The two multiplies on the PIC18 hardware multiplier, operands and result in a scratch
 * block (no argument pushing, no copying, no result moves): statements
 *   WMR_MUL16S(r, x, y):      r = x * y (exact, int32)
 *   WMR_MUL32X16S(r, x, y):   r = round(x * y / 2^15), half up, exactly (= the generic
 *                             WMR_MUL32X16_RSHR15 of wmr_fixed.h); -2^30 <= x < 2^30
 * for the generated laws (wmr_fixed.h falls back to the expressions elsewhere), and behind
 * them the function form wmr_mul32x16_rshr15 below. One scratch block per
 * translation unit: not reentrant (the motion laws run in the background; the current
 * loop, which runs in the ISR, uses neither).
 */
#pragma save
#pragma disable_warning 85
static void wmr__mul16s(void) __naked
{
    __asm
        MOVFF   0xFE0, _wmr__mul_s+8      ; save BSR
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
        MOVFF   _wmr__mul_s+8, 0xFE0      ; restore BSR
        RETURN
    __endasm;
}
static void wmr__m32s(void) __naked
{
    __asm
        MOVFF   0xFE0, _wmr__m32_s+12       ; save BSR
        BANKSEL _wmr__m32_s
        ; unsigned 32x16 -> 48: r0..r5 (offsets 6..11)
        MOVF    _wmr__m32_s+0, 0, 1       ; W = A0
        MULWF   _wmr__m32_s+4, 1           ; A0*B0 (sets r0, r1)
        MOVFF   0xFF3, _wmr__m32_s+6
        MOVFF   0xFF4, _wmr__m32_s+7
        MOVF    _wmr__m32_s+1, 0, 1       ; W = A1
        MULWF   _wmr__m32_s+5, 1           ; A1*B1 (sets r2, r3)
        MOVFF   0xFF3, _wmr__m32_s+8
        MOVFF   0xFF4, _wmr__m32_s+9
        MOVF    _wmr__m32_s+3, 0, 1       ; W = A3
        MULWF   _wmr__m32_s+5, 1           ; A3*B1 (sets r4, r5)
        MOVFF   0xFF3, _wmr__m32_s+10
        MOVFF   0xFF4, _wmr__m32_s+11
        MOVF    _wmr__m32_s+1, 0, 1       ; W = A1
        MULWF   _wmr__m32_s+4, 1           ; A1*B0 (adds at r1)
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__m32_s+7, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__m32_s+8, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__m32_s+9, 1, 1
        ADDWFC  _wmr__m32_s+10, 1, 1
        ADDWFC  _wmr__m32_s+11, 1, 1
        MOVF    _wmr__m32_s+0, 0, 1       ; W = A0
        MULWF   _wmr__m32_s+5, 1           ; A0*B1 (adds at r1)
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__m32_s+7, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__m32_s+8, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__m32_s+9, 1, 1
        ADDWFC  _wmr__m32_s+10, 1, 1
        ADDWFC  _wmr__m32_s+11, 1, 1
        MOVF    _wmr__m32_s+2, 0, 1       ; W = A2
        MULWF   _wmr__m32_s+4, 1           ; A2*B0 (adds at r2)
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__m32_s+8, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__m32_s+9, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__m32_s+10, 1, 1
        ADDWFC  _wmr__m32_s+11, 1, 1
        MOVF    _wmr__m32_s+2, 0, 1       ; W = A2
        MULWF   _wmr__m32_s+5, 1           ; A2*B1 (adds at r3)
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__m32_s+9, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__m32_s+10, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__m32_s+11, 1, 1
        MOVF    _wmr__m32_s+3, 0, 1       ; W = A3
        MULWF   _wmr__m32_s+4, 1           ; A3*B0 (adds at r3)
        MOVF    0xFF3, 0, 0
        ADDWF   _wmr__m32_s+9, 1, 1
        MOVF    0xFF4, 0, 0
        ADDWFC  _wmr__m32_s+10, 1, 1
        CLRF    0xFE8, 0                  ; W = 0 (keeps C)
        ADDWFC  _wmr__m32_s+11, 1, 1
        ; signed correction (mod 2^48): b < 0 -> r2..r5 -= A ; a < 0 -> r4..r5 -= B
        ; (MOVF leaves C alone, so a skipped or executed SUBWF/SUBWFB chain is consistent)
        MOVF    _wmr__m32_s+0, 0, 1
        BTFSC   _wmr__m32_s+5, 7, 1
        SUBWF   _wmr__m32_s+8, 1, 1
        MOVF    _wmr__m32_s+1, 0, 1
        BTFSC   _wmr__m32_s+5, 7, 1
        SUBWFB  _wmr__m32_s+9, 1, 1
        MOVF    _wmr__m32_s+2, 0, 1
        BTFSC   _wmr__m32_s+5, 7, 1
        SUBWFB  _wmr__m32_s+10, 1, 1
        MOVF    _wmr__m32_s+3, 0, 1
        BTFSC   _wmr__m32_s+5, 7, 1
        SUBWFB  _wmr__m32_s+11, 1, 1
        MOVF    _wmr__m32_s+4, 0, 1
        BTFSC   _wmr__m32_s+3, 7, 1
        SUBWF   _wmr__m32_s+10, 1, 1
        MOVF    _wmr__m32_s+5, 0, 1
        BTFSC   _wmr__m32_s+3, 7, 1
        SUBWFB  _wmr__m32_s+11, 1, 1
        ; + 2^14 (round half up), then R = r >> 15 = (r5..r2 << 1) | bit 7 of r1
        MOVLW   0x40
        ADDWF   _wmr__m32_s+7, 1, 1
        CLRF    0xFE8, 0
        ADDWFC  _wmr__m32_s+8, 1, 1
        ADDWFC  _wmr__m32_s+9, 1, 1
        ADDWFC  _wmr__m32_s+10, 1, 1
        ADDWFC  _wmr__m32_s+11, 1, 1
        RLCF    _wmr__m32_s+7, 0, 1           ; C = bit 15 (result to W, discarded)
        RLCF    _wmr__m32_s+8, 1, 1
        RLCF    _wmr__m32_s+9, 1, 1
        RLCF    _wmr__m32_s+10, 1, 1
        RLCF    _wmr__m32_s+11, 1, 1
        MOVFF   _wmr__m32_s+12, 0xFE0       ; restore BSR
        RETURN
    __endasm;
}
#pragma restore
#define WMR_MUL16S(res_, x_, y_) do { wmr__mul_s.a = (x_); wmr__mul_s.b = (y_); wmr__mul16s(); \
    (res_) = wmr__mul_s.r; } while (0)
/* the result R = r2..r5 (bytes 8..11 of the block: .hi) */
#define WMR_MUL32X16S(res_, x_, y_) do { wmr__m32_s.a = (x_); wmr__m32_s.b = (y_); \
    wmr__m32s(); (res_) = wmr__m32_s.hi; } while (0)

/* the function form of the 32x16 multiply: an ordinary sdcc call around the scratch-block
 * body (no second copy of the MULWF sequence; nothing in the project calls it on its hot
 * path). wmr_mul16 keeps its own stack-argument body above: a C wrapper costs ~38 cycles
 * per call, and the laws' 32x16 fallbacks call it. */
#ifndef WMR_MUL_LAWS_ONLY  /* the generated laws use the statement form WMR_MUL32X16S */
static int32_t wmr_mul32x16_rshr15(int32_t a, int16_t b)
{
    int32_t r;
    WMR_MUL32X16S(r, a, b);
    return r;
}
#define WMR_MUL32X16_RSHR15(a, b) wmr_mul32x16_rshr15((a), (int16_t)(b))
#endif

/*
 * WMR_MUL16K_RSHR(S, r, x, k, s): r = round(x * k / 2^s), half up, exactly as the generic
 * macro of wmr_fixed.h (int16 r and x, k a positive decimal literal <= 32767, s a literal in
 * 9..23, the result fits int16), inline: four MULLW with the constant's bytes, no call.
 * x = XH:XL, k = KH:KL: p = XL KL + (XL KH + XH KL) 2^8 + XH KH 2^16 (unsigned bytes), minus
 * k 2^16 if x < 0; byte 0 of p is never needed (nothing carries out of it) and is not
 * stored. Then + 2^(s-1), bytes 2..3, s - 16 arithmetic shifts right (s < 16: bytes 1..3
 * shifted left by 16 - s first; what comes out of byte 1 or in at its bit 0 is not used).
 * S names a scratch block, declared once per law at file scope by WMR_MUL16K_SCRATCH(S)
 * (the generated C names it after the law): a law running in an ISR (the current loop)
 * and the laws running in the background never share one, unlike wmr_mul16's. A law is
 * still not reentrant with itself. BSR is saved and restored around the asm (sdcc may keep
 * a bank selected across it). About 55 cycles.
 */
#define WMR__STR(x) #x
#define WMR_MUL16K_SCRATCH(S) \
    static volatile struct { int16_t x; uint8_t p1; int16_t hi; uint8_t bsr; } wmr__k_##S;
#define WMR__K(S, o) "_wmr__k_" #S "+" #o
/* + 2^(s-1) into p1..p3 (offsets 2..4), then s - 16 shifts of p3:p2 */
#define WMR__SHR1(S) "\tRLCF\t" WMR__K(S, 4) ", 0, 1\n\tRRCF\t" WMR__K(S, 4) ", 1, 1\n" \
                     "\tRRCF\t" WMR__K(S, 3) ", 1, 1\n"
#define WMR__RND2(S, bit) "\tMOVLW\t" bit "\n\tADDWF\t" WMR__K(S, 3) ", 1, 1\n" \
                          "\tCLRF\t0xFE8, 0\n\tADDWFC\t" WMR__K(S, 4) ", 1, 1\n"
#define WMR__RND1(S, bit) "\tMOVLW\t" bit "\n\tADDWF\t" WMR__K(S, 2) ", 1, 1\n\tCLRF\t0xFE8, 0\n" \
                          "\tADDWFC\t" WMR__K(S, 3) ", 1, 1\n\tADDWFC\t" WMR__K(S, 4) ", 1, 1\n"
#define WMR__SHL1(S) "\tRLCF\t" WMR__K(S, 2) ", 1, 1\n\tRLCF\t" WMR__K(S, 3) ", 1, 1\n" \
                     "\tRLCF\t" WMR__K(S, 4) ", 1, 1\n"
#define WMR__TAIL9(S) WMR__RND1(S, "0x01") WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) \
                      WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S)
#define WMR__TAIL10(S) WMR__RND1(S, "0x02") WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) \
                       WMR__SHL1(S) WMR__SHL1(S)
#define WMR__TAIL11(S) WMR__RND1(S, "0x04") WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) \
                       WMR__SHL1(S)
#define WMR__TAIL12(S) WMR__RND1(S, "0x08") WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S)
#define WMR__TAIL13(S) WMR__RND1(S, "0x10") WMR__SHL1(S) WMR__SHL1(S) WMR__SHL1(S)
#define WMR__TAIL14(S) WMR__RND1(S, "0x20") WMR__SHL1(S) WMR__SHL1(S)
#define WMR__TAIL15(S) WMR__RND1(S, "0x40") WMR__SHL1(S)
#define WMR__TAIL16(S) WMR__RND1(S, "0x80")
#define WMR__TAIL17(S) WMR__RND2(S, "0x01") WMR__SHR1(S)
#define WMR__TAIL18(S) WMR__RND2(S, "0x02") WMR__SHR1(S) WMR__SHR1(S)
#define WMR__TAIL19(S) WMR__RND2(S, "0x04") WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S)
#define WMR__TAIL20(S) WMR__RND2(S, "0x08") WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S)
#define WMR__TAIL21(S) WMR__RND2(S, "0x10") WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) \
                       WMR__SHR1(S)
#define WMR__TAIL22(S) WMR__RND2(S, "0x20") WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) \
                       WMR__SHR1(S) WMR__SHR1(S)
#define WMR__TAIL23(S) WMR__RND2(S, "0x40") WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S) \
                       WMR__SHR1(S) WMR__SHR1(S) WMR__SHR1(S)
#define WMR_MUL16K_RSHR(S, res_, x_, k, s) do { \
    wmr__k_##S.x = (x_); \
    __asm__("\tMOVFF\t0xFE0, " WMR__K(S, 5) "\n" \
            "\tBANKSEL\t" WMR__K(S, 0) "\n" \
            "\tMOVF\t" WMR__K(S, 0) ", 0, 1\n" \
            "\tMULLW\tLOW(D'" WMR__STR(k) "')\n" \
            "\tMOVFF\t0xFF4, " WMR__K(S, 2) "\n" \
            "\tMOVF\t" WMR__K(S, 1) ", 0, 1\n" \
            "\tMULLW\tHIGH(D'" WMR__STR(k) "')\n" \
            "\tMOVFF\t0xFF3, " WMR__K(S, 3) "\n" \
            "\tMOVFF\t0xFF4, " WMR__K(S, 4) "\n" \
            "\tMOVF\t" WMR__K(S, 0) ", 0, 1\n" \
            "\tMULLW\tHIGH(D'" WMR__STR(k) "')\n" \
            "\tMOVF\t0xFF3, 0, 0\n" \
            "\tADDWF\t" WMR__K(S, 2) ", 1, 1\n" \
            "\tMOVF\t0xFF4, 0, 0\n" \
            "\tADDWFC\t" WMR__K(S, 3) ", 1, 1\n" \
            "\tCLRF\t0xFE8, 0\n" \
            "\tADDWFC\t" WMR__K(S, 4) ", 1, 1\n" \
            "\tMOVF\t" WMR__K(S, 1) ", 0, 1\n" \
            "\tMULLW\tLOW(D'" WMR__STR(k) "')\n" \
            "\tMOVF\t0xFF3, 0, 0\n" \
            "\tADDWF\t" WMR__K(S, 2) ", 1, 1\n" \
            "\tMOVF\t0xFF4, 0, 0\n" \
            "\tADDWFC\t" WMR__K(S, 3) ", 1, 1\n" \
            "\tCLRF\t0xFE8, 0\n" \
            "\tADDWFC\t" WMR__K(S, 4) ", 1, 1\n" \
            "\tMOVLW\tLOW(D'" WMR__STR(k) "')\n" \
            "\tBTFSC\t" WMR__K(S, 1) ", 7, 1\n" \
            "\tSUBWF\t" WMR__K(S, 3) ", 1, 1\n" \
            "\tMOVLW\tHIGH(D'" WMR__STR(k) "')\n" \
            "\tBTFSC\t" WMR__K(S, 1) ", 7, 1\n" \
            "\tSUBWFB\t" WMR__K(S, 4) ", 1, 1\n" \
            WMR__TAIL##s(S) \
            "\tMOVFF\t" WMR__K(S, 5) ", 0xFE0\n"); \
    (res_) = wmr__k_##S.hi; \
} while (0)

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

#ifndef WMR_MUL_LAWS_ONLY  /* not used by the generated laws */
WMR__STATIC_INLINE int32_t wmr_sat_add32(int32_t a, int32_t b)
{
    if (b > 0 && a > INT32_MAX - b)
        return INT32_MAX;
    if (b < 0 && a < INT32_MIN - b)
        return INT32_MIN;
    return a + b;
}
#endif

#endif /* WMR_MUL_H */
