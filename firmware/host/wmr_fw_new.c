/* wmr_fw_new.c: host instances on the heap (firmware/src itself allocates nothing). */
#include <stdlib.h>
#include "fw_host_api.h"

wmr_fw_t *wmr_fw_create(void) {
    void *mem = malloc(wmr_fw_size());
    return mem ? wmr_fw_init(mem) : NULL;
}

void wmr_fw_destroy(wmr_fw_t *w) {
    if (!w) return;
    wmr_fw_release(w);
    free(w);
}
