/* transforms.json (instant-ngp / nerfstudio): the parser and the whole dataset load behind it
 * (normalisation, split, image and mask reads). The scratch folder holds two small valid images
 * the input may name: img.png (8x6 RGBA) and mask.png (8x6 grey). */
#include "fuzz_common.h"
#include "io/image.h"
#include "scene/load.h"

static void write_images(void) {
    static int done;
    if (done) return;
    done = 1;
    nrf_image img;
    char p[4200];
    if (nrf_image_alloc(&img, 8, 6, 4) != NRF_OK) abort();
    for (int i = 0; i < 8 * 6 * 4; i++) img.data[i] = (uint8_t)(i * 37);
    snprintf(p, sizeof p, "%s/img.png", fuzz_scratch());
    if (nrf_image_write_png(p, &img) != NRF_OK) abort();
    nrf_image_free(&img);
    if (nrf_image_alloc(&img, 8, 6, 1) != NRF_OK) abort();
    for (int i = 0; i < 8 * 6; i++) img.data[i] = (uint8_t)(i & 1 ? 255 : 0);
    snprintf(p, sizeof p, "%s/mask.png", fuzz_scratch());
    if (nrf_image_write_png(p, &img) != NRF_OK) abort();
    nrf_image_free(&img);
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
