#include "core/mem.h"

#include "core/status.h"

#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#define HUGE_PAGE ((size_t)2 << 20)

void *nrf_alloc(size_t bytes) {
    if (bytes == 0) bytes = NRF_ALIGN;
    /* Buffers of a huge page or more are aligned to one and asked for in huge pages: the hash
     * tables and lattices read at random would otherwise miss the TLB on most reads, and the
     * first touch faults in 512 times fewer pages. */
    size_t align = bytes >= HUGE_PAGE ? HUGE_PAGE : NRF_ALIGN;
    size_t rounded = (bytes + align - 1) & ~(align - 1);
    void *p = aligned_alloc(align, rounded);
    if (!p) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory allocating %zu bytes", bytes);
        return NULL;
    }
#ifdef MADV_HUGEPAGE
    if (align == HUGE_PAGE) (void)madvise(p, rounded, MADV_HUGEPAGE);
#endif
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

nrf_status nrf_check_ram(size_t bytes, const char *what) {
    long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
    if (pages <= 0 || page <= 0) return NRF_OK;
    double have = (double)pages * (double)page;
    if ((double)bytes <= have) return NRF_OK;
    return nrf_fail(NRF_ERR_LIMIT,
                    "%s needs %.1f GiB, more than this machine's %.1f GiB of memory (try "
                    "--downscale)",
                    what, (double)bytes / (1 << 30), have / (1 << 30));
}
