/* The .nrf model format: the container reader (as `nerfc info` uses it) and the full model
 * load with optimiser state (as `nerfc train --resume`, render and eval use it). */
#include "fuzz_common.h"
#include "io/nrf.h"
#include "model/model.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n) {
    const char *p = fuzz_write("model.nrf", data, n);
    nrf_mf *r = NULL;
    if (fuzz_verdict("container", nrf_mf_open(&r, p)) != NRF_OK) return 0;
    FILE *null = fopen("/dev/null", "w");
    if (null) {
        nrf_mf_print(r, null);
        fclose(null);
    }
    nrf_mf_close(r);
    nrf_model m;
    if (fuzz_verdict("model", nrf_model_load(&m, p, 64, 1)) == NRF_OK) nrf_model_free(&m);
    /* for inference only (render, eval): the load-only architectures (baked assets) too */
    if (nrf_model_load(&m, p, 64, 0) == NRF_OK) nrf_model_free(&m);
    return 0;
}
