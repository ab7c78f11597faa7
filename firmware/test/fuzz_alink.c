/* fuzz_alink.c: random and mutated frames through the axis-link receiver (fw_alink.c), for
 * both ends: an axis (accepts the requests) and the master (accepts the replies). Checks:
 *   - every valid frame is accepted exactly once, in order, with its exact bytes and fields;
 *   - nothing else is accepted (no corrupted frame, no frame of the other direction);
 *   - fw_al_*_encode builds the same bytes as the reference packer here (own bitwise
 *     CRC-32, not the firmware's table), and decoding gives back the fields.
 * Built with ASan and UBSan (no recovery): any memory error or UB aborts the run.
 *
 *   fuzz_alink --frames N [--seed S]   per end; deterministic; prints a JSON summary
 * With -DFUZZ_LIBFUZZER a libFuzzer target: the input seeds the generator and is fed raw. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fw_alink.h"

#define FAIL(...) do { fprintf(stderr, "fuzz_alink: FAIL: " __VA_ARGS__); fputc('\n', stderr); abort(); } while (0)

static uint64_t rng_s;
static uint64_t rnd(void) { /* splitmix64 */
    uint64_t z = (rng_s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}
static uint32_t below(uint32_t n) { return (uint32_t)(rnd() % n); }

/* the TAs an end accepts: typ and typ | 1 (the axis: the request in either mode; the
 * master: both axes' replies) */
static int accepts(uint8_t ta, uint8_t typ) { return ta == typ || ta == (typ | 1u); }

/* reference CRC-32/ISO-HDLC, bit by bit (zlib's crc32) */
static uint32_t ref_crc(const uint8_t *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    int k;
    for (i = 0; i < n; i++) {
        c ^= p[i];
        for (k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return ~c;
}

static uint8_t ref_frame(uint8_t *out, uint8_t ta, uint8_t seq, const uint8_t *payload) {
    uint8_t plen = (ta & FW_AL_REP) ? FW_AL_REP_PAYLOAD : FW_AL_REQ_PAYLOAD, i;
    uint32_t c;
    out[0] = FW_AL_SYNC;
    out[1] = ta;
    out[2] = seq;
    memcpy(out + 3, payload, plen);
    c = ref_crc(out + 1, 2u + plen);
    for (i = 0; i < 4; i++) out[3 + plen + i] = (uint8_t)(c >> (8 * i));
    return (uint8_t)(3 + plen + 4);
}

/* a valid frame of type typ (FW_AL_REQ / FW_AL_REP) with random content; checks the
 * firmware's encoder against the reference */
static uint8_t make_valid(uint8_t *out, uint8_t typ) {
    uint8_t pl[FW_AL_REP_PAYLOAD], enc[FW_AL_FRAME_MAX], n, m, i, axis = (uint8_t)below(2), seq = (uint8_t)rnd();
    for (i = 0; i < sizeof(pl); i++) pl[i] = (uint8_t)rnd();
    if (typ == FW_AL_REQ) { /* one request to both axes, the mode in TA */
        uint8_t mode = (uint8_t)below(2);
        fw_al_req_t q = {mode, {(int16_t)(uint16_t)(pl[0] | pl[1] << 8), (int16_t)(uint16_t)(pl[2] | pl[3] << 8)}};
        n = ref_frame(out, (uint8_t)(FW_AL_REQ | mode), seq, pl);
        m = fw_al_req_encode(enc, seq, &q);
    } else {
        n = ref_frame(out, (uint8_t)(typ | axis), seq, pl);
        fw_al_rep_t r = {pl[0], (uint16_t)(pl[1] | pl[2] << 8), (int16_t)(uint16_t)(pl[3] | pl[4] << 8),
                         (int16_t)(uint16_t)(pl[5] | pl[6] << 8), (uint16_t)(pl[7] | pl[8] << 8),
                         (uint16_t)(pl[9] | pl[10] << 8)};
        m = fw_al_rep_encode(enc, axis, seq, &r);
    }
    if (m != n || memcmp(enc, out, n)) FAIL("encoder differs from the reference (TA 0x%02x)", out[1]);
    return n;
}

/* a corrupt version of valid frame f into out (for a receiver accepting type typ) */
static uint32_t mutate(const uint8_t *f, uint8_t n, uint8_t *out, uint8_t typ) {
    uint32_t i, k, len = n;
    memcpy(out, f, n);
    switch (below(8)) {
    case 0: { /* 1 to 3 distinct bit flips: CRC-32 detects all of them */
        uint32_t pos[3], j;
        int again;
        k = 1 + below(3);
        for (i = 0; i < k; i++) {
            do {
                pos[i] = below(n * 8u);
                again = 0;
                for (j = 0; j < i; j++) again |= pos[j] == pos[i];
            } while (again);
            out[pos[i] / 8] ^= (uint8_t)(1u << (pos[i] % 8));
        }
        break;
    }
    /* truncated, byte lost: a guard byte follows that differs from the one that would
     * complete the original frame again (the wire would hold a valid frame otherwise) */
    case 1: len = 1 + below(n - 1u); out[len] = (uint8_t)(f[len] ^ (1 + below(255))); len++; break;
    case 2:
        k = below(n);
        memmove(out + k, out + k + 1, n - k - 1);
        out[n - 1u] = (uint8_t)(f[n - 1u] ^ (1 + below(255)));
        break;
    case 3: /* a byte inserted, not a copy of its neighbours (that leaves the frame whole) */
        k = 1 + below(n - 1u);
        memmove(out + k + 1, out + k, n - k);
        do out[k] = (uint8_t)rnd(); while (out[k] == f[k] || out[k] == f[k - 1u]);
        len = n + 1u;
        break;
    case 4: { /* random damage of 1 to 4 distinct bytes */
        uint32_t pos[4], j;
        int again;
        k = 1 + below(4);
        for (i = 0; i < k; i++) {
            do {
                pos[i] = below(n);
                again = 0;
                for (j = 0; j < i; j++) again |= pos[j] == pos[i];
            } while (again);
            out[pos[i]] ^= (uint8_t)(1 + below(255));
        }
        break;
    }
    case 5: { /* a good CRC over a TA this end does not accept */
        uint8_t pl[FW_AL_REP_PAYLOAD], ta;
        for (i = 0; i < sizeof(pl); i++) pl[i] = (uint8_t)rnd();
        do {
            ta = (uint8_t)rnd();
            if ((ta & 0xC0u) != FW_AL_REP) ta = (uint8_t)(ta & ~FW_AL_REP); /* only REP means 18 B */
        } while (accepts(ta, typ));
        len = ref_frame(out, ta, (uint8_t)rnd(), pl);
        break;
    }
    case 6: len = make_valid(out, typ == FW_AL_REQ ? FW_AL_REP : FW_AL_REQ); break; /* other direction */
    default: /* garbage, half of it starting with the sync byte */
        len = 1 + below(2 * FW_AL_FRAME_MAX);
        for (i = 0; i < len; i++) out[i] = (uint8_t)rnd();
        if (below(2)) out[0] = FW_AL_SYNC;
    }
    return len;
}

#define QMAX 64
static uint8_t q_frame[QMAX][FW_AL_FRAME_MAX], q_len[QMAX];
static uint64_t q_head, q_tail, accepted;
static fw_al_rx_t rx;

static void accept(void) {
    uint8_t len = (rx.buf[1] & FW_AL_REP) ? FW_AL_REP_FRAME : FW_AL_REQ_FRAME, *f;
    if (q_head == q_tail) FAIL("accepted a frame that was never sent valid (TA 0x%02x)", rx.buf[1]);
    f = q_frame[q_tail % QMAX];
    if (len != q_len[q_tail % QMAX] || memcmp(rx.buf, f, len)) FAIL("accepted frame differs from the next valid one");
    if (rx.buf[1] & FW_AL_REP) {
        fw_al_rep_t r;
        fw_al_rep_decode(&rx, &r);
        if (r.flags != f[3] || r.enc != (uint16_t)(f[4] | f[5] << 8) || r.link_bad != (uint16_t)(f[12] | f[13] << 8))
            FAIL("reply decoded wrongly");
    } else {
        fw_al_req_t q;
        fw_al_req_decode(&rx, &q);
        if (q.mode != (f[1] & 1u) || q.i_ref[0] != (int16_t)(uint16_t)(f[3] | f[4] << 8) ||
            q.i_ref[1] != (int16_t)(uint16_t)(f[5] | f[6] << 8))
            FAIL("request decoded wrongly");
    }
    q_tail++;
    accepted++;
}

/* the last bytes fed: a frame may begin in them and end in the next chunk */
static uint8_t hist[FW_AL_FRAME_MAX];
static uint32_t hist_n;

static void feed(const uint8_t *p, uint32_t n) {
    uint32_t i;
    for (i = 0; i < n; i++) {
        fw_al_push(&rx, p[i]);
        while (fw_al_poll(&rx)) accept();
        if (hist_n == sizeof(hist)) memmove(hist, hist + 1, --hist_n);
        hist[hist_n++] = p[i];
    }
}

/* 1 if the wire would hold a valid frame (for this end) that ends inside chunk c other than
 * c itself when c is the valid frame: the chunks around a corrupt one can complete a frame
 * (a lost sync byte supplied by the chunk before, ...); such a chunk is drawn again */
static uint8_t ambiguous(const uint8_t *c, uint32_t m, int valid, uint8_t typ) {
    uint8_t s[FW_AL_FRAME_MAX + 2 * FW_AL_FRAME_MAX + 2];
    uint32_t n = hist_n + m, j, len;
    memcpy(s, hist, hist_n);
    memcpy(s + hist_n, c, m);
    for (j = 0; j + 1 < n; j++) {
        if (s[j] != FW_AL_SYNC || !accepts(s[j + 1], typ)) continue;
        len = (typ & FW_AL_REP) ? FW_AL_REP_FRAME : FW_AL_REQ_FRAME;
        if (j + len > n || j + len <= hist_n) continue;
        if (valid && j == hist_n) continue;
        if (ref_crc(s + j + 1, len - 5u) == (uint32_t)(s[j + len - 4] | s[j + len - 3] << 8 |
                                                   s[j + len - 2] << 16 | (uint32_t)s[j + len - 1] << 24))
            return 1;
    }
    return 0;
}
static uint64_t redrawn;

typedef struct { uint64_t frames, valid, corrupt, bytes; } tally_t;

static void run(uint64_t n, uint8_t typ, tally_t *t) {
    uint8_t f[FW_AL_FRAME_MAX], c[2 * FW_AL_FRAME_MAX + 2], zero[FW_AL_FRAME_MAX];
    uint64_t k;
    memset(t, 0, sizeof(*t));
    memset(zero, 0, sizeof(zero));
    q_head = q_tail = accepted = 0;
    fw_al_rx_init(&rx, typ, (uint8_t)(typ | 1u));
    hist_n = 0;
    for (k = 0; k < n; k++) {
        uint8_t len = make_valid(f, typ);
        t->frames++;
        if (below(5) < 3) {
            while (ambiguous(f, len, 1, typ)) {
                len = make_valid(f, typ);
                redrawn++;
            }
            if (q_head - q_tail >= QMAX) FAIL("valid frames not accepted: %llu waiting", (unsigned long long)(q_head - q_tail));
            memcpy(q_frame[q_head % QMAX], f, len);
            q_len[q_head % QMAX] = len;
            q_head++;
            t->valid++;
            feed(f, len);
            t->bytes += len;
        } else {
            uint32_t m = mutate(f, len, c, typ);
            while (ambiguous(c, m, 0, typ)) {
                m = mutate(f, len, c, typ);
                redrawn++;
            }
            t->corrupt++;
            feed(c, m);
            t->bytes += m;
        }
    }
    feed(zero, sizeof(zero)); /* noise after the last frame completes any candidate */
    if (q_head != q_tail) FAIL("%llu valid frames never accepted", (unsigned long long)(q_head - q_tail));
}

#ifdef FUZZ_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    tally_t t;
    uint64_t seed = 0;
    size_t i;
    for (i = 0; i < size && i < 8; i++) seed |= (uint64_t)data[i] << (8 * i);
    rng_s = seed;
    run(16, FW_AL_REQ, &t);
    run(16, FW_AL_REP, &t);
    /* the raw input: whatever is accepted must carry a good CRC and an accepted TA */
    fw_al_rx_init(&rx, FW_AL_REQ, FW_AL_REP | 1u);
    for (i = 0; i < size; i++) {
        fw_al_push(&rx, data[i]);
        while (fw_al_poll(&rx)) {
            uint8_t len = (rx.buf[1] & FW_AL_REP) ? FW_AL_REP_FRAME : FW_AL_REQ_FRAME;
            if (rx.buf[0] != FW_AL_SYNC || ref_crc(rx.buf + 1, len - 5u) !=
                    (uint32_t)(rx.buf[len - 4] | rx.buf[len - 3] << 8 | rx.buf[len - 2] << 16 | (uint32_t)rx.buf[len - 1] << 24))
                FAIL("accepted a frame with a bad CRC");
        }
    }
    return 0;
}
#else
int main(int argc, char **argv) {
    uint64_t n = 1000000, seed = 1;
    int i;
    tally_t a, m;
    uint16_t bad_a, bad_m;
    uint64_t acc_a;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--frames")) n = strtoull(argv[i + 1], NULL, 10);
        else if (!strcmp(argv[i], "--seed")) seed = strtoull(argv[i + 1], NULL, 10);
    }
    rng_s = seed;
    run(n, FW_AL_REQ, &a);
    acc_a = accepted;
    bad_a = rx.bad;
    run(n, FW_AL_REP, &m);
    bad_m = rx.bad;
    printf("{\"axis\": {\"frames\": %llu, \"valid\": %llu, \"corrupt\": %llu, \"bytes\": %llu, \"accepted\": %llu, "
           "\"bad_mod_65536\": %u}, \"master\": {\"frames\": %llu, \"valid\": %llu, \"corrupt\": %llu, "
           "\"bytes\": %llu, \"accepted\": %llu, \"bad_mod_65536\": %u}, \"redrawn_ambiguous\": %llu}\n",
           (unsigned long long)a.frames, (unsigned long long)a.valid, (unsigned long long)a.corrupt,
           (unsigned long long)a.bytes, (unsigned long long)acc_a, bad_a, (unsigned long long)m.frames,
           (unsigned long long)m.valid, (unsigned long long)m.corrupt, (unsigned long long)m.bytes,
           (unsigned long long)accepted, bad_m, (unsigned long long)redrawn);
    return 0;
}
#endif
