/* fw_proto.c: framing, CRC-32 and message (un)packing. See fw_proto.h and README.md. */
#include "fw_proto.h"

#ifndef FW_PROTO_FULL
#define FW_PROTO_FULL 0  /* 1 on the host: also encode commands and decode telemetry */
#endif

/* CRC-32 of zlib, four bits at a time: a 64-byte table instead of 1 KiB, two lookups per byte */
static const uint32_t crc_nibble[16] = {
    0x00000000UL, 0x1DB71064UL, 0x3B6E20C8UL, 0x26D930ACUL,
    0x76DC4190UL, 0x6B6B51F4UL, 0x4DB26158UL, 0x5005713CUL,
    0xEDB88320UL, 0xF00F9344UL, 0xD6D6A3E8UL, 0xCB61B38CUL,
    0x9B64C2B0UL, 0x86D3D2D4UL, 0xA00AE278UL, 0xBDBDF21CUL};

uint32_t fw_crc32(const uint8_t *p, uint8_t n) {
    uint32_t c = 0xFFFFFFFFUL;
    uint8_t i;
    for (i = 0; i < n; i++) {
        c ^= p[i];
        c = (c >> 4) ^ crc_nibble[c & 0x0Fu];
        c = (c >> 4) ^ crc_nibble[c & 0x0Fu];
    }
    return c ^ 0xFFFFFFFFUL;
}

int16_t fw_msg_len(uint8_t id, uint8_t dir) {
    if (dir == FW_DIR_CMD) {
        switch (id) {
        case FW_MSG_SET_MODE: return 1;
        case FW_MSG_LYAP_SETPOINT: return 12;
        case FW_MSG_CT_SETPOINT: return 24;
        case FW_MSG_LYAP_GAINS: return 24;
        case FW_MSG_CT_GAINS: return 16;
        case FW_MSG_SET_POSE: return 12;
        case FW_MSG_HEARTBEAT: return 0;
        case FW_MSG_GET_STATUS: return 0;
        default: return -1;
        }
    }
    switch (id) {
    case FW_MSG_TELEMETRY: return 48;
    case FW_MSG_STATUS: return 4 * FW_N_COUNTERS;
    default: return -1;
    }
}

/* ---- parser ---- */

void fw_parser_init(fw_parser_t *p, uint8_t dir) {
    uint8_t *b = (uint8_t *)p;
    uint16_t i;
    for (i = 0; i < (uint16_t)sizeof(*p); i++) b[i] = 0;
    p->dir = dir;
}

static void drop(fw_parser_t *p, uint8_t k) {
    uint8_t i;
    if (k >= p->n) {
        p->n = 0;
        return;
    }
    for (i = 0; i < (uint8_t)(p->n - k); i++) p->buf[i] = p->buf[i + k];
    p->n = (uint8_t)(p->n - k);
}

void fw_parser_push(fw_parser_t *p, uint8_t b) {
    if (p->consume) {
        drop(p, p->consume);
        p->consume = 0;
    }
    if (p->n >= FW_RX_FRAME_MAX) {  /* cannot happen if poll runs after every push */
        p->overflow++;
        drop(p, 1);
    }
    p->buf[p->n++] = b;
}

static uint32_t get_u32(const uint8_t *b) {
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static uint8_t parse(fw_parser_t *p, fw_frame_t *f, uint8_t flush) {
    if (p->consume) {
        drop(p, p->consume);
        p->consume = 0;
    }
    for (;;) {
        uint8_t i = 0, total;
        int16_t len;
        while (i < p->n && p->buf[i] != FW_SYNC) i++;
        if (i) {
            p->noise += i;
            drop(p, i);
        }
        if (p->n == 0) return 0;
        if (p->n < 3) {
            if (!flush) return 0;
            p->truncated++;
            drop(p, 1);
            continue;
        }
        len = fw_msg_len(p->buf[2], p->dir);
        if (len < 0 || (uint8_t)len != p->buf[1]) {
            p->bad_header++;
            drop(p, 1);
            continue;
        }
        total = (uint8_t)(FW_HDR_LEN + (uint8_t)len + FW_CRC_LEN);
        if (p->n < total) {
            if (!flush) return 0;
            p->truncated++;
            drop(p, 1);
            continue;
        }
        if (fw_crc32(&p->buf[1], (uint8_t)(3u + (uint8_t)len)) != get_u32(&p->buf[FW_HDR_LEN + (uint8_t)len])) {
            p->bad_crc++;
            drop(p, 1);
            continue;
        }
        p->frames++;
        f->len = (uint8_t)len;
        f->id = p->buf[2];
        f->seq = p->buf[3];
        f->payload = &p->buf[FW_HDR_LEN];
        p->consume = total;
        return 1;
    }
}

uint8_t fw_parser_poll(fw_parser_t *p, fw_frame_t *f) { return parse(p, f, 0); }
uint8_t fw_parser_flush(fw_parser_t *p, fw_frame_t *f) { return parse(p, f, 1); }

/* ---- messages ---- */

static uint8_t *put_u32(uint8_t *o, uint32_t v) {
    o[0] = (uint8_t)v;
    o[1] = (uint8_t)(v >> 8);
    o[2] = (uint8_t)(v >> 16);
    o[3] = (uint8_t)(v >> 24);
    return o + 4;
}
static uint8_t *put_i32s(uint8_t *o, const int32_t *v, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++) o = put_u32(o, (uint32_t)v[i]);
    return o;
}
static const uint8_t *get_i32s(const uint8_t *b, int32_t *v, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++, b += 4) v[i] = (int32_t)get_u32(b);
    return b;
}
static uint8_t nonneg(const int32_t *v, uint8_t n) {
    uint8_t i;
    for (i = 0; i < n; i++)
        if (v[i] < 0) return 0;
    return 1;
}

uint8_t fw_msg_encode(const fw_msg_t *m, uint8_t *out) {
    uint8_t *o = out + FW_HDR_LEN;
    int16_t len = fw_msg_len(m->id, (m->id & 0x80u) ? FW_DIR_TLM : FW_DIR_CMD);
    uint8_t i;
    if (len < 0) return 0;
    switch (m->id) {
#if FW_PROTO_FULL
    case FW_MSG_SET_MODE: *o = m->u.mode; break;
    case FW_MSG_LYAP_SETPOINT: put_i32s(o, m->u.q_d, 3); break;
    case FW_MSG_CT_SETPOINT:
        o = put_i32s(o, m->u.ct_sp.p_d, 2);
        o = put_i32s(o, m->u.ct_sp.p_d_dot, 2);
        put_i32s(o, m->u.ct_sp.p_d_ddot, 2);
        break;
    case FW_MSG_LYAP_GAINS:
        o = put_i32s(o, m->u.lyap_gains.kp, 3);
        put_i32s(o, m->u.lyap_gains.kd, 3);
        break;
    case FW_MSG_CT_GAINS:
        o = put_i32s(o, m->u.ct_gains.kp, 2);
        put_i32s(o, m->u.ct_gains.kd, 2);
        break;
    case FW_MSG_SET_POSE: put_i32s(o, m->u.pose, 3); break;
    case FW_MSG_HEARTBEAT:
    case FW_MSG_GET_STATUS: break;
#endif
    case FW_MSG_TELEMETRY: {
        const fw_telemetry_t *t = &m->u.tlm;
        o = put_u32(o, t->tick);
        o[0] = t->mode; o[1] = t->flags; o[2] = t->last_seq; o[3] = t->reserved;
        o = put_i32s(o + 4, t->q, 3);
        o = put_i32s(o, t->eta, 2);
        o = put_i32s(o, t->i_meas, 2);
        o = put_i32s(o, t->i_ref, 2);
        for (i = 0; i < 2; i++, o += 2) {
            o[0] = (uint8_t)(uint16_t)t->duty[i];
            o[1] = (uint8_t)((uint16_t)t->duty[i] >> 8);
        }
        break;
    }
    case FW_MSG_STATUS: {
        const fw_status_t *s = &m->u.status;
        o = put_u32(o, s->rx_frames); o = put_u32(o, s->rx_bad_header);
        o = put_u32(o, s->rx_bad_crc); o = put_u32(o, s->rx_truncated);
        o = put_u32(o, s->rx_bad_msg);
        o = put_u32(o, s->rx_noise); o = put_u32(o, s->rx_overflow);
        o = put_u32(o, s->tx_dropped); o = put_u32(o, s->motion_late);
        o = put_u32(o, s->motion_skipped); o = put_u32(o, s->current_overrun);
        put_u32(o, s->link_timeouts);
        break;
    }
    default: return 0;
    }
    out[0] = FW_SYNC;
    out[1] = (uint8_t)len;
    out[2] = m->id;
    out[3] = m->seq;
    put_u32(out + FW_HDR_LEN + (uint8_t)len, fw_crc32(out + 1, (uint8_t)(3u + (uint8_t)len)));
    return (uint8_t)(FW_HDR_LEN + (uint8_t)len + FW_CRC_LEN);
}

uint8_t fw_msg_decode(const fw_frame_t *f, fw_msg_t *m) {
    const uint8_t *b = f->payload;
    m->id = f->id;
    m->seq = f->seq;
    switch (f->id) {
    case FW_MSG_SET_MODE:
        m->u.mode = b[0];
        return m->u.mode <= FW_MODE_COMPUTED_TORQUE ? 0 : 1;
    case FW_MSG_LYAP_SETPOINT: get_i32s(b, m->u.q_d, 3); return 0;
    case FW_MSG_CT_SETPOINT:
        b = get_i32s(b, m->u.ct_sp.p_d, 2);
        b = get_i32s(b, m->u.ct_sp.p_d_dot, 2);
        get_i32s(b, m->u.ct_sp.p_d_ddot, 2);
        return 0;
    case FW_MSG_LYAP_GAINS:
        b = get_i32s(b, m->u.lyap_gains.kp, 3);
        get_i32s(b, m->u.lyap_gains.kd, 3);
        return (uint8_t)!(nonneg(m->u.lyap_gains.kp, 3) && nonneg(m->u.lyap_gains.kd, 3));
    case FW_MSG_CT_GAINS:
        b = get_i32s(b, m->u.ct_gains.kp, 2);
        get_i32s(b, m->u.ct_gains.kd, 2);
        return (uint8_t)!(nonneg(m->u.ct_gains.kp, 2) && nonneg(m->u.ct_gains.kd, 2));
    case FW_MSG_SET_POSE: get_i32s(b, m->u.pose, 3); return 0;
    case FW_MSG_HEARTBEAT:
    case FW_MSG_GET_STATUS: return 0;
#if FW_PROTO_FULL
    case FW_MSG_TELEMETRY: {
        fw_telemetry_t *t = &m->u.tlm;
        uint8_t i;
        t->tick = get_u32(b);
        t->mode = b[4]; t->flags = b[5]; t->last_seq = b[6]; t->reserved = b[7];
        b = get_i32s(b + 8, t->q, 3);
        b = get_i32s(b, t->eta, 2);
        b = get_i32s(b, t->i_meas, 2);
        b = get_i32s(b, t->i_ref, 2);
        for (i = 0; i < 2; i++, b += 2)
            t->duty[i] = (int16_t)(uint16_t)((uint16_t)b[0] | (uint16_t)((uint16_t)b[1] << 8));
        return 0;
    }
    case FW_MSG_STATUS: {
        fw_status_t *s = &m->u.status;
        s->rx_frames = get_u32(b); s->rx_bad_header = get_u32(b + 4);
        s->rx_bad_crc = get_u32(b + 8); s->rx_truncated = get_u32(b + 12);
        s->rx_bad_msg = get_u32(b + 16); s->rx_noise = get_u32(b + 20);
        s->rx_overflow = get_u32(b + 24); s->tx_dropped = get_u32(b + 28);
        s->motion_late = get_u32(b + 32); s->motion_skipped = get_u32(b + 36);
        s->current_overrun = get_u32(b + 40); s->link_timeouts = get_u32(b + 44);
        return 0;
    }
#endif
    default: return 1;
    }
}
