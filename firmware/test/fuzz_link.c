/* fuzz_link.c: feeds random and mutated frames through the firmware's receive path (UART
 * ring -> parser -> decoder -> handler) and checks, after every frame:
 *   - every valid frame is handled exactly once, in order, with its exact content;
 *   - nothing else is handled (no corrupt frame gets through);
 *   - every byte fed is accounted for: bytes of handled frames + frames dropped for bad
 *     content + bytes dropped (noise, or one byte per rejected candidate) + bytes held;
 *   - each corrupt frame that starts like a frame is rejected at least once.
 * Built with ASan and UBSan (no recovery), so any memory error or UB aborts the run.
 *
 *   fuzz_link --frames N [--seed S]     standalone, deterministic, prints a JSON summary
 * With -DFUZZ_LIBFUZZER it is a libFuzzer target instead: the input seeds the generator
 * and is also fed raw. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fw_app.h"
#include "fw_host_api.h"

#define FAIL(...) do { fprintf(stderr, "fuzz_link: FAIL: " __VA_ARGS__); fputc('\n', stderr); abort(); } while (0)

static uint64_t rng_s;
static uint64_t rnd(void) { /* splitmix64 */
    uint64_t z = (rng_s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}
static uint32_t below(uint32_t n) { return (uint32_t)(rnd() % n); }

/* expected handled frames: a FIFO of encoded frames */
#define QMAX 64
static uint8_t q_frame[QMAX][FW_FRAME_MAX];
static uint8_t q_len[QMAX];
static uint32_t q_head, q_tail;
static uint64_t handled;

static void hook(const fw_msg_t *m) {
    uint8_t buf[FW_FRAME_MAX];
    uint8_t n = fw_msg_encode(m, buf);
    if (q_head == q_tail) FAIL("handled a message that was never sent valid (id 0x%02x seq %u)", m->id, m->seq);
    if (n != q_len[q_tail % QMAX] || memcmp(buf, q_frame[q_tail % QMAX], n) != 0)
        FAIL("handled message differs from the next valid frame (id 0x%02x)", m->id);
    q_tail++;
    handled++;
}

static const uint8_t cmd_ids[] = {FW_MSG_SET_MODE, FW_MSG_LYAP_SETPOINT, FW_MSG_CT_SETPOINT, FW_MSG_LYAP_GAINS,
                                  FW_MSG_CT_GAINS, FW_MSG_SET_POSE, FW_MSG_HEARTBEAT, FW_MSG_GET_STATUS};

/* a valid frame; *content_ok = 0 if its content is out of range (handled as bad_msg) */
static uint8_t make_valid(uint8_t *out, int *content_ok) {
    fw_msg_t m;
    uint8_t i, n;
    memset(&m, 0, sizeof(m));
    m.id = cmd_ids[below(sizeof(cmd_ids))];
    m.seq = (uint8_t)rnd();
    *content_ok = 1;
    switch (m.id) {
    case FW_MSG_SET_MODE:
        m.u.mode = (uint8_t)(below(8) == 0 ? rnd() : below(4));
        *content_ok = m.u.mode <= FW_MODE_FRONT;
        break;
    case FW_MSG_LYAP_GAINS:
    case FW_MSG_CT_GAINS: {
        static const int32_t lkp[3] = FW_LYAP_KP_MAX, lkd[3] = FW_LYAP_KD_MAX;
        static const int32_t ckp[2] = FW_CT_KP_MAX, ckd[2] = FW_CT_KD_MAX;
        int lyap = m.id == FW_MSG_LYAP_GAINS;
        int32_t *g = lyap ? m.u.lyap_gains.kp : m.u.ct_gains.kp;
        int32_t *h = lyap ? m.u.lyap_gains.kd : m.u.ct_gains.kd;
        const int32_t *gmax = lyap ? lkp : ckp, *hmax = lyap ? lkd : ckd;
        uint8_t k = lyap ? 3 : 2;
        for (i = 0; i < k; i++) {
            g[i] = (int32_t)below((uint32_t)gmax[i] + 1u);
            h[i] = (int32_t)below((uint32_t)hmax[i] + 1u);
        }
        switch (below(16)) { /* out of range: negative, or above what the generated code takes */
        case 0: g[below(k)] = -(int32_t)below(1u << 20) - 1; *content_ok = 0; break;
        case 1: i = (uint8_t)below(k); h[i] = hmax[i] + 1 + (int32_t)below(1u << 20); *content_ok = 0; break;
        default: break;
        }
        break;
    }
    default: {
        uint8_t *p = (uint8_t *)&m.u; /* any bit pattern is a valid setpoint or pose */
        for (i = 0; i < (uint8_t)sizeof(m.u); i++) p[i] = (uint8_t)rnd();
    }
    }
    n = fw_msg_encode(&m, out);
    if (n == 0) FAIL("encode");
    return n;
}

/* a corrupt version of valid frame f (length n) into out; returns its length */
static uint32_t mutate(const uint8_t *f, uint8_t n, uint8_t *out, int *kind) {
    uint32_t i, k, len = n;
    memcpy(out, f, n);
    *kind = (int)below(8);
    switch (*kind) {
    case 0: /* 1 to 3 bit flips: CRC-32 detects all of them */
        k = 1 + below(3);
        {
            uint32_t pos[3];
            for (i = 0; i < k; i++) {
                uint32_t j;
                int again;
                do {
                    pos[i] = below(n * 8u);
                    again = 0;
                    for (j = 0; j < i; j++) again |= pos[j] == pos[i];
                } while (again);
                out[pos[i] / 8] ^= (uint8_t)(1u << (pos[i] % 8));
            }
        }
        break;
    case 1: len = 1 + below(n - 1u); break;                       /* truncated */
    case 2: k = below(n); memmove(out + k, out + k + 1, n - k - 1); len = n - 1u; break; /* byte lost */
    case 3: k = 1 + below(n - 1u); memmove(out + k + 1, out + k, n - k); out[k] = (uint8_t)rnd(); len = n + 1u; break;
    case 4: out[1] = (uint8_t)(out[1] + 1 + below(255)); break;   /* wrong LEN */
    case 5: out[2] = (uint8_t)(out[2] + 1 + below(255)); break;   /* wrong ID */
    case 6: /* garbage, half of it starting like a frame */
        len = 1 + below(2 * FW_FRAME_MAX);
        for (i = 0; i < len; i++) out[i] = (uint8_t)rnd();
        if (below(2)) out[0] = FW_SYNC;
        break;
    default: { /* good CRC over a header that is not a command: unknown ID or wrong LEN */
        uint8_t plen = (uint8_t)below(FW_MAX_PAYLOAD + 1), id;
        uint32_t c;
        do id = (uint8_t)rnd(); while (fw_msg_len(id, FW_DIR_CMD) == (int16_t)plen);
        out[0] = FW_SYNC; out[1] = plen; out[2] = id; out[3] = (uint8_t)rnd();
        for (i = 0; i < plen; i++) out[4 + i] = (uint8_t)rnd();
        c = fw_crc32(out + 1, (uint8_t)(3 + plen));
        for (i = 0; i < 4; i++) out[4 + plen + i] = (uint8_t)(c >> (8 * i));
        len = 8u + plen;
    }
    }
    return len;
}

/* The stream must not be ambiguous: no frame with a good header and CRC may start in the
 * bytes already sent and end in the new chunk (a truncated frame completed by the next
 * bytes *is* a valid frame on the wire), nor lie inside a corrupt chunk. Checked
 * independently of the parser, by trying every 0xA5 of the last FW_FRAME_MAX bytes. */
static uint8_t tail[FW_FRAME_MAX + 3 * FW_FRAME_MAX + 1];
static uint32_t tail_n;
static uint64_t regenerated;

static int frame_at(const uint8_t *b, uint32_t avail) {
    int16_t len;
    uint32_t total, c;
    if (avail < 3 || b[0] != FW_SYNC) return 0;
    len = fw_msg_len(b[2], FW_DIR_CMD);
    if (len < 0 || (uint8_t)len != b[1]) return 0;
    total = 8u + (uint32_t)len;
    if (avail < total) return 0;
    c = fw_crc32(b + 1, (uint8_t)(3 + len));
    return b[4 + len] == (uint8_t)c && b[5 + len] == (uint8_t)(c >> 8) && b[6 + len] == (uint8_t)(c >> 16) &&
                   b[7 + len] == (uint8_t)(c >> 24)
               ? (int)total : 0;
}

static int ambiguous(const uint8_t *x, uint32_t n, int corrupt) {
    /* a corrupt chunk is checked with the 0xA5 that starts the next valid frame after it:
     * a frame cut one byte short whose last byte is 0xA5 would otherwise be completed by
     * every valid frame that follows */
    uint32_t p, end = tail_n + n, all = end + (corrupt ? 1u : 0u);
    memcpy(tail + tail_n, x, n);
    tail[end] = FW_SYNC;
    for (p = 0; p < end; p++) {
        int t = frame_at(tail + p, all - p);
        if (t == 0) continue;
        if (p < tail_n && p + (uint32_t)t > tail_n) return 1; /* crosses into the chunk */
        if (p >= tail_n && (corrupt || p != tail_n)) return 1; /* inside the chunk */
    }
    return 0;
}

static void sent(const uint8_t *x, uint32_t n) {
    uint32_t all = tail_n + n, keep = all < FW_FRAME_MAX ? all : FW_FRAME_MAX;
    memcpy(tail + tail_n, x, n);
    memmove(tail, tail + all - keep, keep);
    tail_n = keep;
}

static void line_idle(void) {
    wmr_fw_link_idle();
    tail_n = 0;
}

typedef struct {
    uint64_t frames, valid, corrupt, bad_content, bytes, handled_bytes, bad_content_bytes, corrupt_framelike;
} tally_t;

static uint64_t dropped_now(void) {
    fw_status_t s;
    wmr_fw_status(&s);
    return (uint64_t)s.rx_noise + s.rx_bad_header + s.rx_bad_crc + s.rx_truncated;
}

static void check_accounting(const tally_t *t) {
    fw_status_t s;
    uint64_t held = fw_rx.n - fw_rx.consume;
    wmr_fw_status(&s);
    if (s.rx_overflow) FAIL("receive overflow");
    if (s.rx_bad_msg != t->bad_content) FAIL("bad_msg %u != %llu", s.rx_bad_msg, (unsigned long long)t->bad_content);
    if (t->bytes != t->handled_bytes + t->bad_content_bytes + dropped_now() + held)
        FAIL("bytes not accounted for: fed %llu, handled %llu + bad content %llu + dropped %llu + held %llu",
             (unsigned long long)t->bytes, (unsigned long long)t->handled_bytes,
             (unsigned long long)t->bad_content_bytes, (unsigned long long)dropped_now(), (unsigned long long)held);
}

static void feed(const uint8_t *p, uint32_t n) {
    while (n) { /* in random pieces, as the UART delivers them */
        uint32_t k = 1 + below(n < 40 ? n : 40);
        wmr_fw_rx(p, k);
        p += k;
        n -= k;
    }
}

static void run(uint64_t nframes, tally_t *t) {
    uint8_t f[FW_FRAME_MAX], c[3 * FW_FRAME_MAX];
    uint64_t i;
    uint64_t rejected_before = 0;
    int pending_corrupt_framelike = 0;
    wmr_fw_reset();
    wmr_fw_set_msg_hook(hook);
    tail_n = 0;
    regenerated = 0;
    q_head = q_tail = 0;
    handled = 0;
    memset(t, 0, sizeof(*t));
    for (i = 0; i < nframes; i++) {
        int ok, kind;
        uint8_t n = make_valid(f, &ok);
        t->frames++;
        if (below(2)) { /* a corrupt frame */
            uint32_t m = mutate(f, n, c, &kind);
            while (ambiguous(c, m, 1)) {
                regenerated++;
                n = make_valid(f, &ok);
                m = mutate(f, n, c, &kind);
            }
            sent(c, m);
            fw_status_t s;
            wmr_fw_status(&s);
            rejected_before = (uint64_t)s.rx_bad_header + s.rx_bad_crc + s.rx_truncated;
            pending_corrupt_framelike = c[0] == FW_SYNC;
            t->corrupt++;
            t->corrupt_framelike += (uint64_t)pending_corrupt_framelike;
            feed(c, m);
            t->bytes += m;
            if (below(4) == 0) line_idle(); /* the line goes quiet after it */
            continue;
        }
        /* a valid frame */
        uint64_t before = handled, bad_before;
        while (ambiguous(f, n, 0)) {
            regenerated++;
            n = make_valid(f, &ok);
        }
        sent(f, n);
        {
            fw_status_t s0;
            wmr_fw_status(&s0);
            bad_before = s0.rx_bad_msg;
        }
        t->valid++;
        if (ok) {
            memcpy(q_frame[q_head % QMAX], f, n);
            q_len[q_head % QMAX] = n;
            q_head++;
        } else {
            t->bad_content++;
            t->bad_content_bytes += n;
        }
        feed(f, n);
        t->bytes += n;
        if (ok) t->handled_bytes += n;
        {
            fw_status_t s1;
            wmr_fw_status(&s1);
            /* it may wait behind an unfinished corrupt candidate until the line goes quiet */
            if (ok ? handled == before : s1.rx_bad_msg == bad_before) line_idle();
            wmr_fw_status(&s1);
            if (ok ? handled != before + 1 : s1.rx_bad_msg != bad_before + 1)
                FAIL("valid frame %llu lost", (unsigned long long)i);
        }
        if (q_head != q_tail) FAIL("%u valid frames not handled", q_head - q_tail);
        if (pending_corrupt_framelike) {
            fw_status_t s;
            wmr_fw_status(&s);
            if ((uint64_t)s.rx_bad_header + s.rx_bad_crc + s.rx_truncated == rejected_before)
                FAIL("corrupt frame (starting with 0xA5) was not counted");
            pending_corrupt_framelike = 0;
        }
        check_accounting(t);
        if (below(64) == 0) wmr_fw_run(1 + below(20)); /* the timer runs meanwhile */
    }
    line_idle();
    check_accounting(t);
    if (fw_rx.n - fw_rx.consume) FAIL("bytes held after the line went quiet");
}

#ifdef FUZZ_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    tally_t t;
    uint64_t seed = 0;
    size_t i;
    for (i = 0; i < size && i < 8; i++) seed |= (uint64_t)data[i] << (8 * i);
    rng_s = seed;
    run(16, &t);
    /* the raw input as a byte stream: nothing may be handled that is not in it */
    wmr_fw_reset();
    wmr_fw_set_msg_hook(NULL);
    for (i = 0; i < size; i += 255) wmr_fw_rx(data + i, (uint32_t)(size - i < 255 ? size - i : 255));
    wmr_fw_link_idle();
    {
        fw_status_t s;
        wmr_fw_status(&s);
        if (s.rx_noise + s.rx_bad_header + s.rx_bad_crc + s.rx_truncated > size) FAIL("dropped more than fed");
    }
    return 0;
}
#else
int main(int argc, char **argv) {
    uint64_t n = 1000000, seed = 1;
    int i;
    tally_t t;
    fw_status_t s;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--frames")) n = strtoull(argv[i + 1], NULL, 10);
        else if (!strcmp(argv[i], "--seed")) seed = strtoull(argv[i + 1], NULL, 10);
    }
    rng_s = seed;
    run(n, &t);
    wmr_fw_status(&s);
    printf("{\"frames\": %llu, \"valid\": %llu, \"corrupt\": %llu, \"corrupt_framelike\": %llu, "
           "\"bad_content\": %llu, \"bytes\": %llu, \"handled\": %llu, \"rx_frames\": %lu, "
           "\"rx_bad_header\": %lu, \"rx_bad_crc\": %lu, \"rx_truncated\": %lu, \"rx_bad_msg\": %lu, "
           "\"rx_noise\": %lu, \"regenerated_ambiguous\": %llu, \"lost\": 0, \"accepted_corrupt\": 0}\n",
           (unsigned long long)t.frames, (unsigned long long)t.valid, (unsigned long long)t.corrupt,
           (unsigned long long)t.corrupt_framelike, (unsigned long long)t.bad_content,
           (unsigned long long)t.bytes, (unsigned long long)handled, (unsigned long)s.rx_frames,
           (unsigned long)s.rx_bad_header, (unsigned long)s.rx_bad_crc, (unsigned long)s.rx_truncated,
           (unsigned long)s.rx_bad_msg, (unsigned long)s.rx_noise, (unsigned long long)regenerated);
    return 0;
}
#endif
