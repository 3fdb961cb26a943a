#include "core/mem.h"

#include "core/status.h"

#include <stdlib.h>
#include <string.h>

void *nrf_alloc(size_t bytes) {
    if (bytes == 0) bytes = NRF_ALIGN;
    size_t rounded = (bytes + NRF_ALIGN - 1) & ~(size_t)(NRF_ALIGN - 1);
    void *p = aligned_alloc(NRF_ALIGN, rounded);
    if (!p) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory allocating %zu bytes", bytes);
        return NULL;
    }
    memset(p, 0, rounded);
    return p;
}

void nrf_free(void *p) {
    free(p);
}
