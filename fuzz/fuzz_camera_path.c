/* nerfstudio camera-path JSON (`nerfc render --camera-path FILE`). */
#include "fuzz_common.h"
#include "model/paths.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    const char *p = fuzz_write("camera_path.json", data, n);
    nrf_camera_path cp;
    if (fuzz_verdict("camera path", nrf_camera_path_read(p, 64, 48, &cp)) == NRF_OK)
        nrf_camera_path_free(&cp);
    return 0;
}
