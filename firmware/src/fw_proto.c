/* fw_proto.c: framing, CRC-32 and message (un)packing. See fw_proto.h and README.md. */
#include "fw_proto.h"

#ifndef FW_PROTO_FULL
#define FW_PROTO_FULL 0  /* 1 on the host: also encode commands and decode telemetry */
#endif

#ifndef FW_HOST /* host: in the instance (fw_proto.h) */
fw_parser_t fw_rx;
fw_tx_t fw_tx;
fw_counter_t fw_cnt[FW_N_COUNTERS];
#endif

void fw_cnt_inc(uint8_t i) { fw_cnt[i]++; }

void fw_copy(uint8_t FW_DATA *d, const uint8_t FW_DATA *s, uint8_t n) {
    for (; n != 0u; n--) {
        *d = *s;
        d++;
        s++;
    }
}

/* zlib's crc32 over data followed by its own CRC (little-endian) is always this */
#define CRC_RESIDUE 0x2144DF1CUL

/* payload lengths of the commands 0x01..0x08 (0xFF: no such command) */
static const uint8_t FW_CODE cmd_len[9] = {0xFFu, 1u, 12u, 24u, 24u, 16u, 12u, 0u, 0u};

#if FW_PROTO_FULL
int16_t fw_msg_len(uint8_t id, uint8_t dir) {
    if (dir == FW_DIR_CMD) {
        if ((id > FW_MSG_GET_STATUS) || (id == 0u)) {
            return -1;
        }
        return (int16_t)cmd_len[id];
    }
    if (id == FW_MSG_TELEMETRY) {
        return (int16_t)FW_TLM_PAYLOAD;
    }
    return (id == FW_MSG_STATUS) ? (int16_t)FW_STATUS_PAYLOAD : -1;
}
#define LEN_OF(id) (uint8_t)fw_msg_len((id), fw_rx.dir) /* 0xFF: unknown id */
#else
/* the PIC parses commands only */
#define LEN_OF(id) (((id) <= FW_MSG_GET_STATUS) ? cmd_len[(id)] : 0xFFu)
#endif

/* ---- parser ---- */

void fw_parser_init(uint8_t dir) {
    fw_rx.n = 0;
    fw_rx.consume = 0;
    fw_rx.dir = dir;
}

static void drop(uint8_t k) {
    if (k >= fw_rx.n) {
        fw_rx.n = 0;
        return;
    }
    fw_rx.n = (uint8_t)(fw_rx.n - k);
    fw_copy(fw_rx.u.buf, &fw_rx.u.buf[k], fw_rx.n); /* forward copy: overlap is fine */
}

static void drop_consumed(void) {
    if (fw_rx.consume != 0u) {
        drop(fw_rx.consume);
        fw_rx.consume = 0;
    }
}

void fw_parser_push(uint8_t b) {
    drop_consumed();
    if (fw_rx.n >= FW_RX_FRAME_MAX) {  /* cannot happen if poll runs after every push */
        fw_cnt_inc(FW_CNT_RX_OVERFLOW);
        drop(1);
    }
    fw_rx.u.buf[fw_rx.n++] = b;
}

uint8_t fw_parser_poll(uint8_t flush) {
    uint8_t i;
    uint8_t len;
    uint8_t c;
    drop_consumed();
    for (;;) {
        i = 0;
        while ((i < fw_rx.n) && (fw_rx.u.buf[i] != FW_SYNC)) {
            i++;
        }
        if (i != 0u) {
            drop(i);
            for (; i != 0u; i--) {
                fw_cnt_inc(FW_CNT_RX_NOISE);
            }
        }
        if (fw_rx.n == 0u) {
            return 0;
        }
        c = FW_CNT_RX_TRUNCATED;
        if (fw_rx.n >= 3u) {
            len = LEN_OF(fw_rx.u.buf[2]);
            if ((len > FW_MAX_PAYLOAD) || (len != fw_rx.u.buf[1])) {
                c = FW_CNT_RX_BAD_HEADER;
            } else if (fw_rx.n >= (uint8_t)(len + FW_HDR_LEN + FW_CRC_LEN)) {
                if (fw_crc32(&fw_rx.u.buf[1], (uint8_t)(len + 3u + FW_CRC_LEN)) == CRC_RESIDUE) {
                    fw_cnt_inc(FW_CNT_RX_FRAMES);
                    fw_rx.consume = (uint8_t)(len + FW_HDR_LEN + FW_CRC_LEN);
                    return 1;
                }
                c = FW_CNT_RX_BAD_CRC;
            } else if (flush == 0u) {
                return 0;
            } else {
                /* flush: the candidate is dropped below (truncated) */
            }
        } else if (flush == 0u) {
            return 0;
        } else {
            /* flush: the candidate is dropped below (truncated) */
        }
        fw_cnt_inc(c);
        drop(1);
    }
}


/* ---- messages ---- */

uint8_t fw_tx_finish(uint8_t id, uint8_t seq) {
    uint32_t c;
    uint8_t len = (id == FW_MSG_STATUS) ? FW_STATUS_PAYLOAD : FW_TLM_PAYLOAD;
    uint8_t i;
    fw_tx.b[0] = FW_SYNC;
    fw_tx.b[1] = len;
    fw_tx.b[2] = id;
    fw_tx.b[3] = seq;
    c = fw_crc32(&fw_tx.b[1], (uint8_t)(3u + len));
    for (i = 0; i < 4u; i++) {
        fw_tx.b[FW_HDR_LEN + len + i] = (uint8_t)c;
        c >>= 8;
    }
    return (uint8_t)(len + FW_HDR_LEN + FW_CRC_LEN);
}

#if FW_PROTO_FULL
uint8_t fw_msg_encode(const fw_msg_t *m, uint8_t *out) {
    uint8_t len = (uint8_t)fw_msg_len(m->id, ((m->id & 0x80u) != 0u) ? FW_DIR_TLM : FW_DIR_CMD);
    uint8_t i;
    uint32_t c;
    if (len > FW_MAX_PAYLOAD) {
        return 0;
    }
    out[0] = FW_SYNC;
    out[1] = len;
    out[2] = m->id;
    out[3] = m->seq;
    fw_copy(&out[FW_HDR_LEN], m->u.b, len);
    c = fw_crc32(&out[1], (uint8_t)(len + 3u));
    for (i = 0; i < 4u; i++) {
        out[FW_HDR_LEN + len + i] = (uint8_t)c;
        c >>= 8;
    }
    return (uint8_t)(len + FW_HDR_LEN + FW_CRC_LEN);
}
#endif

uint8_t fw_frame_check(void) {
    uint8_t id = fw_rx.u.buf[2];
    uint8_t len = fw_rx.u.buf[1];
    uint8_t i;
    if (fw_rx.dir != FW_DIR_CMD) {
        return 0;
    }
    if (id == FW_MSG_SET_MODE) {
        if (fw_rx.u.f.cmd.mode > FW_MODE_FRONT) {
            return 1;
        }
        return 0;
    }
    if ((id == FW_MSG_LYAP_GAINS) || (id == FW_MSG_CT_GAINS)) { /* every element is a gain: >= 0 */
        for (i = 3; i < len; i += 4u) {
            if ((fw_rx.u.f.cmd.b[i] & 0x80u) != 0u) {
                return 1;
            }
        }
    }
    return 0;
}

#if FW_PROTO_FULL
uint8_t fw_msg_decode(fw_msg_t *m) {
    m->id = fw_rx.u.buf[2];
    m->seq = fw_rx.u.buf[3];
    fw_copy(m->u.b, &fw_rx.u.buf[FW_HDR_LEN], fw_rx.u.buf[1]);
    return fw_frame_check();
}
#endif
