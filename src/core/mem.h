/* Aligned allocation. Large buffers are allocated once and reused on hot paths. */
#ifndef NRF_CORE_MEM_H
#define NRF_CORE_MEM_H

#include "core/status.h"

#include <stddef.h>

#define NRF_ALIGN 64

/* 64-byte aligned, zero-filled; NULL on failure (sets the error message). */
void *nrf_alloc(size_t bytes);
/* Fails (NRF_ERR_LIMIT, "<what> needs X GiB ...") when bytes exceed the machine's physical
 * memory: a request that could only end in the kernel's out-of-memory killer. */
nrf_status nrf_check_ram(size_t bytes, const char *what);
void nrf_free(void *p);
/* Rounds n up to a multiple of NRF_ALIGN/sizeof(float) floats. */
static inline size_t nrf_pad_floats(size_t n) {
    return (n + 15) & ~(size_t)15;
}

/* A grow-on-demand scratch buffer (e.g. one per thread and purpose): reserve returns at least
 * n floats (contents undefined), reusing the allocation while it is large enough. */
typedef struct {
    float *p;
    size_t cap; /* floats */
} nrf_scratch;

float *nrf_scratch_reserve(nrf_scratch *s, size_t n);
void nrf_scratch_release(nrf_scratch *s);

#endif
