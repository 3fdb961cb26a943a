/* Blender / NeRF-synthetic transforms_train.json and the dataset load behind it (image reads,
 * size checks, premultiplied downscale). The scratch folder holds r_0.png (8x6 RGBA) and
 * r_1.png (8x6 RGB) for the input to name. */
#include "fuzz_common.h"
#include "scene/dataset.h"

static uint8_t ramp0(int i) {
    return (uint8_t)(i * 37);
}
static uint8_t ramp1(int i) {
    return (uint8_t)(i * 37 + 1);
}

static void write_images(void) {
    static int done;
    if (done) return;
    done = 1;
    fuzz_write_png("r_0.png", 8, 6, 4, ramp0);
    fuzz_write_png("r_1.png", 8, 6, 3, ramp1);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    write_images();
    fuzz_write("transforms_train.json", data, n);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "train";
    o.downscale = 1 + (int)(n % 2); /* 8x6 divides by 2 */
    nrf_dataset ds;
    if (fuzz_verdict("dataset", nrf_dataset_load_blender(&ds, fuzz_scratch(), &o)) == NRF_OK)
        nrf_dataset_free(&ds);
    return 0;
}
