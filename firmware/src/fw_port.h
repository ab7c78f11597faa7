/* fw_port.h: what differs between sdcc (PIC18) and gcc (host). */
#ifndef FW_PORT_H
#define FW_PORT_H

/* sdcc: pointers into RAM (2 bytes, FSR) and tables in program memory, instead of the
 * 3-byte generic pointers and RAM copies of const data */
#if defined(__SDCC)
#define FW_DATA __data
#define FW_CODE __code
#else
#define FW_DATA
#define FW_CODE
#endif

/* r = x * y, exact, for int16 x and y (r int32). sdcc would call libsdcc's __mullong (540 B,
 * ~300 cycles, operands in statics: not reentrant). On the PIC18 (hal_pic18f4431.c) a
 * 16x16 -> 32 product on the 8x8 hardware multiplier (MULWF) with its operands and result in
 * a scratch block, as WMR_MUL16S of tools/pil/wmr_mul.h, in two copies: FW_MUL16_ISR for the
 * tick interrupt and FW_MUL16_BG for the background, each with its own block, so that
 * neither routine can be entered twice (tools/pic_stack.py --check: no routine reachable from
 * two of main and the interrupts). Statements; x and y are evaluated once. */
#if defined(__SDCC_pic16)
#include <stdint.h>
typedef struct { int16_t a; int16_t b; int32_t r; uint8_t bsr; } fw_mul_t;
extern fw_mul_t fw_mul_isr_s;
extern fw_mul_t fw_mul_bg_s;
void fw_mul16_isr(void) __naked;
void fw_mul16_bg(void) __naked;
#define FW_MUL16_ISR(res_, x_, y_) \
    do { fw_mul_isr_s.a = (x_); fw_mul_isr_s.b = (y_); fw_mul16_isr(); (res_) = fw_mul_isr_s.r; } while (0)
#define FW_MUL16_BG(res_, x_, y_) \
    do { fw_mul_bg_s.a = (x_); fw_mul_bg_s.b = (y_); fw_mul16_bg(); (res_) = fw_mul_bg_s.r; } while (0)
#else
#define FW_MUL16_ISR(res_, x_, y_) ((res_) = (int32_t)(int16_t)(x_) * (int32_t)(int16_t)(y_))
#define FW_MUL16_BG(res_, x_, y_) FW_MUL16_ISR(res_, x_, y_)
#endif

/* arithmetic x >> s (int32 x, s a literal in [0, 31]) as a whole-byte shift, then < 8 bits:
 * sdcc 4.2.0's pic16 port can get an in-place 32-bit shift by 15 wrong (tools/pil/README.md) */
#define FW_ASR32(x, s) (((x) >> ((s) / 8 * 8)) >> ((s) % 8))

/* host: the firmware's state lives in an instance (fw_host_api.c) reached through per-thread
 * pointers, and its scratch statics are per thread, so threads run instances side by side;
 * empty on the PICs */
#if defined(FW_HOST)
#define FW_HOST_TLS __thread
#else
#define FW_HOST_TLS
#endif

/* message payloads are copied as the byte images of their C structs */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the firmware's message codec assumes a little-endian target"
#endif

#endif
