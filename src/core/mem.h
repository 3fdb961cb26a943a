/* Aligned allocation. Large buffers are allocated once and reused on hot paths. */
#ifndef NRF_CORE_MEM_H
#define NRF_CORE_MEM_H

#include <stddef.h>

#define NRF_ALIGN 64

/* 64-byte aligned, zero-filled; NULL on failure (sets the error message). */
void *nrf_alloc(size_t bytes);
void nrf_free(void *p);
/* Rounds n up to a multiple of NRF_ALIGN/sizeof(float) floats. */
static inline size_t nrf_pad_floats(size_t n) {
    return (n + 15) & ~(size_t)15;
}

#endif
