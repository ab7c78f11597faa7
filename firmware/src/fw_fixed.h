/* fw_fixed.h: fixed-point helpers of the firmware (C99, stdint only, no float).
 * Shifts are by compile-time constants at every call site (FRAC macros of the generated
 * header), so gcc folds them; sdcc inlines the static functions. Right shifts of negative
 * values are arithmetic on gcc and sdcc (toolchain notes); every multiply casts to int32_t
 * first because int is 16 bits on sdcc. */
#ifndef FW_FIXED_H
#define FW_FIXED_H

#include <stdint.h>

/* sdcc emits (and inlines) every static function of a header: on the PIC fw_app.c has
 * its own single copies and includes these only for a format its fast paths do not cover */
#if !defined(__SDCC) || defined(FW_FIXED_GENERIC)
static inline int32_t fw_sat16(int32_t v) {
    return (v > INT16_MAX) ? INT16_MAX : ((v < INT16_MIN) ? INT16_MIN : v);
}

/* v / 2^s rounded half up, s >= 1, no intermediate overflow */
static inline int32_t fw_shr_rnd(int32_t v, int s) {
    return (v >> s) + ((v >> (s - 1)) & 1);
}

/* v * 2^s saturated to int32 */
static inline int32_t fw_shl_sat(int32_t v, int s) {
    if (v > (INT32_MAX >> s)) return INT32_MAX;
    if (v < (INT32_MIN >> s)) return INT32_MIN;
    return v * ((int32_t)1 << s);
}

/* value with F fractional bits -> T fractional bits (round, saturate to int32) */
#define FW_REQ(v, F, T) \
    ((F) == (T) ? (int32_t)(v) \
     : (F) > (T) ? fw_shr_rnd((int32_t)(v), (F) > (T) ? (F) - (T) : 1) \
                 : fw_shl_sat((int32_t)(v), (T) > (F) ? (T) - (F) : 0))

/* narrow an int32 into an argument of a generated function: FW_<FUNC>_<ARG>_LO/HI/_t from
 * fw_formats.h. v is evaluated once. */
static inline int32_t fw_clamp(int32_t v, int32_t lo, int32_t hi) {
    return (v < lo) ? lo : ((v > hi) ? hi : v);
}
#define FW_ARG(FUNC_ARG_T, LO, HI, v) ((FUNC_ARG_T)fw_clamp((v), (LO), (HI)))

/* (v * mul) >> shr for |v| <= 32767, mul <= 32767: a 16x16->32 multiply */
static inline int32_t fw_scale(int32_t v, int16_t mul, int s) {
    return fw_shr_rnd(fw_sat16(v) * (int32_t)mul, s);
}
#endif

#endif
