/* NumPy .npy reader (LLFF poses_bounds.npy). */
#include "fuzz_common.h"
#include "io/npy.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    const char *p = fuzz_write("a.npy", data, n);
    nrf_npy a;
    if (fuzz_verdict("npy", nrf_npy_read(p, (size_t)64 << 20, &a)) == NRF_OK) {
        double sum = 0; /* touch every value: the count must match the buffer */
        for (size_t i = 0; i < a.count; i++) sum += a.data[i];
        if (sum == 1234.5678e300) abort(); /* keeps the loop */
        nrf_npy_free(&a);
    }
    return 0;
}
