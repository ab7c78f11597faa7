/* fw_alink.h: the axis link between the motion controller (master) and the axis
 * controllers (one per wheel), firmware/README.md "Axis link".
 *
 *   0x5A | TA | SEQ | payload | CRC-32 (4 bytes, little-endian)
 *
 * TA = FW_AL_REQ | mode (master -> both axes: one request per motion period, the bridge
 * mode in TA's bit 0, a 4-byte payload: each wheel's i_ref) or FW_AL_REP | k (axis k ->
 * master, 11-byte payload). The
 * length follows from TA, so a frame is checked from its first three bytes and its CRC.
 * CRC-32/ISO-HDLC (zlib) over TA, SEQ and the payload: a 16-bit CRC would let ~15 of 10^6
 * randomly corrupted frames through. SEQ: the master counts its requests; an axis echoes
 * the SEQ of the request it answers, and the master takes only the reply to its latest
 * request. Integers little-endian, packed byte by byte (no struct images: the request
 * would have padding on gcc). */
#ifndef FW_ALINK_H
#define FW_ALINK_H

#include <stdint.h>
#include "fw_port.h"

#define FW_AL_SYNC 0x5Au
#define FW_AL_REQ 0x40u
#define FW_AL_REP 0x80u
#define FW_AL_HDR 3u
#define FW_AL_CRC 4u
#define FW_AL_REQ_PAYLOAD 4u
#define FW_AL_REP_PAYLOAD 11u
#define FW_AL_REQ_FRAME (FW_AL_HDR + FW_AL_REQ_PAYLOAD + FW_AL_CRC)  /* 11 */
#define FW_AL_REP_FRAME (FW_AL_HDR + FW_AL_REP_PAYLOAD + FW_AL_CRC)  /* 18 */
#define FW_AL_FRAME_MAX FW_AL_REP_FRAME

/* request (both axes): the bridge mode (TA = FW_AL_REQ | mode) and each wheel's current
 * reference */
#define FW_AL_MODE_OFF 0u
#define FW_AL_MODE_ON 1u   /* run the current loop on i_ref */
typedef struct {
    uint8_t mode;
    int16_t i_ref[2];     /* current_loop's i_ref, element k for wheel k, in its format */
} fw_al_req_t;

/* reply flags */
#define FW_AL_BRIDGE_ON 0x01u   /* the current loop drives the bridge */
#define FW_AL_WD_TRIPPED 0x02u  /* the axis watchdog switched the bridge off since the last ON */
typedef struct {
    uint8_t flags;
    uint16_t enc;         /* encoder counter latched when the request arrived, + = forward */
    int16_t i_meas;       /* current_loop's i_meas element of this wheel, in its format */
    int16_t duty;         /* Q15, + = forward */
    uint16_t overruns;    /* current-loop ticks that overran (mod 2^16) */
    uint16_t link_bad;    /* axis side: bad frames + requests missed by SEQ (mod 2^16) */
} fw_al_rep_t;

/* one receiver: accepts frames whose TA is in [ta_lo, ta_hi] (an axis: the request's two
 * TAs; the master: both replies) */
typedef struct {
    uint8_t buf[FW_AL_FRAME_MAX];
    uint8_t n;            /* bytes held */
    uint8_t cons;         /* bytes of the frame fw_al_poll returned, dropped next time */
    uint8_t len;          /* length of the candidate at buf[0] once its header passed, else 0 */
    uint8_t ta_lo;
    uint8_t ta_hi;
    uint16_t bad;         /* candidates dropped (header or CRC) and bytes skipped, mod 2^16 */
} fw_al_rx_t;

uint32_t fw_crc32(const uint8_t FW_DATA *p, uint8_t n);
/* its table: entry i of zlib's byte-wise table as 4 bytes (little-endian) at 4 i */
extern const uint8_t FW_CODE fw_crc_t[1024];
/* zlib's crc32 over data followed by its own CRC (little-endian) is always this */
#define FW_AL_CRC_RESIDUE 0x2144DF1CUL
#if defined(__SDCC_pic16)
/* the PIC18 routine's scratch block: p, n in; c out (the CRC, complemented: zlib's value) */
typedef struct {
    const uint8_t FW_DATA *p;
    uint8_t n;
    uint8_t bsr;
    uint32_t c;           /* written byte by byte by the routine (little-endian) */
} fw_crc_s_t;
extern fw_crc_s_t fw_crc_s;
#endif

void fw_al_rx_init(fw_al_rx_t FW_DATA *r, uint8_t ta_lo, uint8_t ta_hi);
/* append one received byte, then call fw_al_poll until it returns 0 */
void fw_al_push(fw_al_rx_t FW_DATA *r, uint8_t b);
/* 1 when r->buf[0 ..) is a complete valid frame (TA at buf[1], SEQ at buf[2]), dropped at
 * the next call. A candidate that fails is dropped one byte at a time and the search
 * restarts inside it, so a valid frame that begins inside a corrupt one is found. */
uint8_t fw_al_poll(fw_al_rx_t FW_DATA *r);
/* after fw_al_poll returned 0: the bytes that may be appended at FW_AL_END(r) (then r.n +=
 * their count) before fw_al_poll must look again, the same as pushing them one by one and
 * polling after each: the rest of a candidate whose header passed, else up to its sync byte
 * and TA (fw_al_poll returned 0 without a header: n < 2; no frame completes within 2 bytes) */
#define FW_AL_ROOM(r) ((r).len ? (uint8_t)((r).len - (r).n) : (uint8_t)(2u - (r).n))
#define FW_AL_END(r) (&(r).buf[(r).n])
/* frame bytes into out (FW_AL_*_FRAME bytes); return the length */
uint8_t fw_al_req_encode(uint8_t FW_DATA *out, uint8_t seq, const fw_al_req_t FW_DATA *q);
uint8_t fw_al_rep_encode(uint8_t FW_DATA *out, uint8_t axis, uint8_t seq, const fw_al_rep_t FW_DATA *p);
/* payload of the frame fw_al_push returned */
void fw_al_req_decode(const fw_al_rx_t FW_DATA *r, fw_al_req_t FW_DATA *q);
void fw_al_rep_decode(const fw_al_rx_t FW_DATA *r, fw_al_rep_t FW_DATA *p);

#endif
