/* Blender / NeRF-synthetic transforms_train.json and the dataset load behind it (image reads,
 * size checks, premultiplied downscale). The scratch folder holds r_0.png (8x6 RGBA) and
 * r_1.png (8x6 RGB) for the input to name. */
#include "fuzz_common.h"
#include "io/image.h"
#include "scene/dataset.h"

static void write_images(void) {
    static int done;
    if (done) return;
    done = 1;
    for (int k = 0; k < 2; k++) {
        nrf_image img;
        char p[4200];
        int c = k ? 3 : 4;
        if (nrf_image_alloc(&img, 8, 6, c) != NRF_OK) abort();
        for (int i = 0; i < 8 * 6 * c; i++) img.data[i] = (uint8_t)(i * 37 + k);
        snprintf(p, sizeof p, "%s/r_%d.png", fuzz_scratch(), k);
        if (nrf_image_write_png(p, &img) != NRF_OK) abort();
        nrf_image_free(&img);
    }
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
