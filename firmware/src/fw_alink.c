/* fw_alink.c: axis-link frames (fw_alink.h) and the CRC-32 both links use. */
#include "fw_alink.h"

/* CRC-32 of zlib, four bits at a time: a 64-byte table instead of 1 KiB, two lookups per byte */
static const uint32_t FW_CODE crc_nibble[16] = {
    0x00000000UL, 0x1DB71064UL, 0x3B6E20C8UL, 0x26D930ACUL,
    0x76DC4190UL, 0x6B6B51F4UL, 0x4DB26158UL, 0x5005713CUL,
    0xEDB88320UL, 0xF00F9344UL, 0xD6D6A3E8UL, 0xCB61B38CUL,
    0x9B64C2B0UL, 0x86D3D2D4UL, 0xA00AE278UL, 0xBDBDF21CUL};

static uint32_t crc;

uint32_t fw_crc32(const uint8_t FW_DATA *p, uint8_t n) {
    uint8_t k, i;
    crc = 0xFFFFFFFFUL;
    for (; n; n--) {
        crc ^= *p++;
        for (k = 0; k < 2u; k++) {
            i = (uint8_t)((uint8_t)crc & 0x0Fu);
            crc >>= 4;
            crc ^= crc_nibble[i];
        }
    }
    return ~crc;
}
/* zlib's crc32 over data followed by its own CRC (little-endian) is always this */
#define CRC_RESIDUE 0x2144DF1CUL

void fw_al_rx_init(fw_al_rx_t FW_DATA *r, uint8_t ta_lo, uint8_t ta_hi) {
    r->n = r->cons = 0;
    r->ta_lo = ta_lo;
    r->ta_hi = ta_hi;
    r->bad = 0;
}

/* frame length of a TA, 0 if not accepted */
static uint8_t al_len(const fw_al_rx_t FW_DATA *r, uint8_t ta) {
    if (ta < r->ta_lo || ta > r->ta_hi) return 0;
    return (ta & FW_AL_REP) ? FW_AL_REP_FRAME : FW_AL_REQ_FRAME;
}

static void al_drop(fw_al_rx_t FW_DATA *r, uint8_t k) {
    uint8_t i;
    r->n = (uint8_t)(r->n - k);
    for (i = 0; i < r->n; i++) r->buf[i] = r->buf[i + k];
}

void fw_al_push(fw_al_rx_t FW_DATA *r, uint8_t b) {
    if (r->cons) {
        al_drop(r, r->cons);
        r->cons = 0;
    }
    r->buf[r->n++] = b; /* n < FW_AL_FRAME_MAX after fw_al_poll returned 0 */
}

uint8_t fw_al_poll(fw_al_rx_t FW_DATA *r) {
    uint8_t len;
    if (r->cons) {
        al_drop(r, r->cons);
        r->cons = 0;
    }
    for (;;) {
        while (r->n && r->buf[0] != FW_AL_SYNC) { /* skip to a sync byte */
            al_drop(r, 1);
            r->bad++;
        }
        if (r->n < 2u) return 0;
        len = al_len(r, r->buf[1]);
        if (len == 0) {
            al_drop(r, 1);
            r->bad++;
            continue;
        }
        if (r->n < len) return 0;
        if (fw_crc32(&r->buf[1], (uint8_t)(len - 1u)) == CRC_RESIDUE) {
            r->cons = len;
            return 1;
        }
        al_drop(r, 1);
        r->bad++;
    }
}

static uint8_t al_finish(uint8_t FW_DATA *out, uint8_t ta, uint8_t seq, uint8_t len) {
    uint32_t c;
    uint8_t i;
    out[0] = FW_AL_SYNC;
    out[1] = ta;
    out[2] = seq;
    c = fw_crc32(&out[1], (uint8_t)(len - 1u - FW_AL_CRC));
    for (i = 0; i < 4u; i++) {
        out[len - FW_AL_CRC + i] = (uint8_t)c;
        c >>= 8;
    }
    return len;
}

uint8_t fw_al_req_encode(uint8_t FW_DATA *out, uint8_t axis, uint8_t seq, const fw_al_req_t FW_DATA *q) {
    out[3] = q->mode;
    out[4] = (uint8_t)(uint16_t)q->i_ref;
    out[5] = (uint8_t)((uint16_t)q->i_ref >> 8);
    return al_finish(out, (uint8_t)(FW_AL_REQ | axis), seq, FW_AL_REQ_FRAME);
}

static void put16(uint8_t FW_DATA *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static uint16_t get16(const uint8_t FW_DATA *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

uint8_t fw_al_rep_encode(uint8_t FW_DATA *out, uint8_t axis, uint8_t seq, const fw_al_rep_t FW_DATA *p) {
    out[3] = p->flags;
    put16(&out[4], p->enc);
    put16(&out[6], (uint16_t)p->i_meas);
    put16(&out[8], (uint16_t)p->duty);
    put16(&out[10], p->overruns);
    put16(&out[12], p->link_bad);
    return al_finish(out, (uint8_t)(FW_AL_REP | axis), seq, FW_AL_REP_FRAME);
}

void fw_al_req_decode(const fw_al_rx_t FW_DATA *r, fw_al_req_t FW_DATA *q) {
    q->mode = r->buf[3];
    q->i_ref = (int16_t)get16(&r->buf[4]);
}

void fw_al_rep_decode(const fw_al_rx_t FW_DATA *r, fw_al_rep_t FW_DATA *p) {
    p->flags = r->buf[3];
    p->enc = get16(&r->buf[4]);
    p->i_meas = (int16_t)get16(&r->buf[6]);
    p->duty = (int16_t)get16(&r->buf[8]);
    p->overruns = get16(&r->buf[10]);
    p->link_bad = get16(&r->buf[12]);
}
