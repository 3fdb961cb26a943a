/* COLMAP sparse model, text (FUZZ_COLMAP_BIN undefined) or binary: the input is cameras,
 * images and points3D joined by FUZZ_SEP (points3D optional, as in COLMAP). */
#include "fuzz_common.h"
#include "scene/colmap.h"

#ifdef FUZZ_COLMAP_BIN
#define EXT ".bin"
#else
#define EXT ".txt"
#endif

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    const uint8_t *parts[3];
    size_t lens[3];
    int k = fuzz_split(data, n, 3, parts, lens);
    static const char *names[3] = {"cameras" EXT, "images" EXT, "points3D" EXT};
    for (int i = 0; i < 3; i++) {
        if (i < k)
            fuzz_write(names[i], parts[i], lens[i]);
        else
            fuzz_remove(names[i]);
    }
    nrf_scene_desc d;
    nrf_scene_desc_init(&d);
    fuzz_verdict("colmap", nrf_colmap_load(&d, fuzz_scratch(), fuzz_scratch()));
    nrf_scene_desc_free(&d);
    return 0;
}
