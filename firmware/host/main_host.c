/* main_host.c: the firmware as a host program. Frames from the PC come on stdin, frames
 * to the PC go to stdout; time is simulated: the serial line delivers bytes at the
 * configured baud rate (10 bits per byte) against the simulated 1/current_hz timer (the
 * motion controller and both axis controllers, joined by the axis link). The
 * robot stands still (encoders fixed, ADC at zero current). At the end a JSON summary of
 * the status counters and the final state goes to stderr.
 *
 *   wmr_fw_host [--ticks N] [--idle-ticks N]
 * runs until stdin is exhausted, then --idle-ticks more (default: 2 link timeouts), or
 * exactly --ticks N ticks if given. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fw_app.h"
#include "fw_host_api.h"

int main(int argc, char **argv) {
    long ticks = -1, idle = 2L * (long)FW_LINK_TIMEOUT_TICKS * FW_MOTION_DIV;
    int i, eof = 0;
    long t = 0, since_eof = 0;
    uint32_t credit = 0; /* bytes the line may deliver, x current_hz */
    uint8_t out[4096];
    fw_status_t s;
    wmr_fw_peek_t pk;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--ticks")) ticks = strtol(argv[i + 1], NULL, 10);
        else if (!strcmp(argv[i], "--idle-ticks")) idle = strtol(argv[i + 1], NULL, 10);
        else { fprintf(stderr, "usage: %s [--ticks N] [--idle-ticks N]\n", argv[0]); return 2; }
    }
    wmr_fw_reset();
    for (t = 0; ticks < 0 ? (!eof || since_eof < idle) : t < ticks; t++) {
        credit += (uint32_t)(FW_UART_BAUD / 10);
        while (!eof && credit >= (uint32_t)FW_CURRENT_HZ) {
            int c = getchar();
            credit -= (uint32_t)FW_CURRENT_HZ;
            if (c == EOF) eof = 1;
            else { uint8_t b = (uint8_t)c; wmr_fw_rx(&b, 1); }
        }
        if (eof) since_eof++;
        wmr_fw_tick();
        uint32_t n = wmr_fw_tx(out, sizeof(out));
        if (n) fwrite(out, 1, n, stdout);
    }
    fflush(stdout);
    wmr_fw_status(&s);
    wmr_fw_peek(&pk);
    fprintf(stderr,
            "{\"ticks\": %ld, \"motion_steps\": %lu, \"mode\": %u, \"motors_on\": %u, \"pwm_enable\": %u, "
            "\"duty\": [%d, %d], \"rx_frames\": %lu, \"rx_bad_header\": %lu, \"rx_bad_crc\": %lu, "
            "\"rx_truncated\": %lu, \"rx_bad_msg\": %lu, \"rx_noise\": %lu, \"link_timeouts\": %lu, "
            "\"motion_late\": %lu}\n",
            t, (unsigned long)pk.tick, pk.mode, pk.motors_on, pk.pwm_enable, pk.duty[0], pk.duty[1],
            (unsigned long)s.rx_frames, (unsigned long)s.rx_bad_header, (unsigned long)s.rx_bad_crc,
            (unsigned long)s.rx_truncated, (unsigned long)s.rx_bad_msg, (unsigned long)s.rx_noise,
            (unsigned long)s.link_timeouts, (unsigned long)s.motion_late);
    return 0;
}
