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

float *nrf_scratch_reserve(nrf_scratch *s, size_t n) {
    if (n <= s->cap) return s->p;
    size_t cap = s->cap * 2 > n ? s->cap * 2 : n;
    cap = (cap + 4095) & ~(size_t)4095;
    float *p = nrf_alloc(cap * sizeof(float));
    if (!p) return NULL;
    nrf_free(s->p);
    s->p = p;
    s->cap = cap;
    return p;
}

void nrf_scratch_release(nrf_scratch *s) {
    nrf_free(s->p);
    s->p = NULL;
    s->cap = 0;
}
