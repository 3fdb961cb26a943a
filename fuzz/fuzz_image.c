/* Image decode (PNG / JPEG by content): header-only size probe, then full decodes. */
#include "fuzz_common.h"
#include "io/image.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    const char *p = fuzz_write("image", data, n);
    int w, h;
    if (fuzz_verdict("size", nrf_image_size(p, &w, &h)) != NRF_OK) return 0;
    nrf_image img;
    if (fuzz_verdict("read", nrf_image_read(&img, p, 0)) == NRF_OK) {
        if (img.w != w || img.h != h) abort(); /* the probe and the decode must agree */
        nrf_image_free(&img);
        if (nrf_image_read(&img, p, 4) == NRF_OK) nrf_image_free(&img);
    }
    return 0;
}
