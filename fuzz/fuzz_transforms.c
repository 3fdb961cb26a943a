/* transforms.json (instant-ngp / nerfstudio): the parser and the whole dataset load behind it
 * (normalisation, split, image and mask reads). The scratch folder holds two small valid images
 * the input may name: img.png (8x6 RGBA) and mask.png (8x6 grey). */
#include "fuzz_common.h"
#include "scene/load.h"

static uint8_t ramp(int i) {
    return (uint8_t)(i * 37);
}
static uint8_t checker(int i) {
    return (uint8_t)(i & 1 ? 255 : 0);
}

static void write_images(void) {
    static int done;
    if (done) return;
    done = 1;
    fuzz_write_png("img.png", 8, 6, 4, ramp);
    fuzz_write_png("mask.png", 8, 6, 1, checker);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    write_images();
    fuzz_write("transforms.json", data, n);
    static const char *splits[] = {"all", "train", "test"};
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.format = "transforms";
    o.split = splits[n % 3];
    nrf_dataset ds;
    if (fuzz_verdict("dataset", nrf_dataset_load(&ds, fuzz_scratch(), &o)) == NRF_OK)
        nrf_dataset_free(&ds);
    return 0;
}
