/* Compares two model files of the same shape (tests/test_mpi.py): one line of JSON with the
 * largest absolute parameter difference, the relative L2 distance of the parameters and of the
 * Adam moments, and both steps. Exit 2 when a file does not load or the shapes differ. */
#include "model/model.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static double rel_l2(const float *a, const float *b, size_t n) {
    double d = 0, s = 0;
    for (size_t i = 0; i < n; i++) {
        double e = (double)a[i] - b[i];
        d += e * e;
        s += (double)a[i] * a[i];
    }
    return s > 0 ? sqrt(d / s) : sqrt(d);
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: model_diff A.nrf B.nrf\n");
        return 2;
    }
    nrf_model a, b;
    if (nrf_model_load(&a, argv[1], 0, 1) != NRF_OK) {
        fprintf(stderr, "model_diff: %s\n", nrf_last_error());
        return 2;
    }
    if (nrf_model_load(&b, argv[2], 0, 1) != NRF_OK) {
        fprintf(stderr, "model_diff: %s\n", nrf_last_error());
        nrf_model_free(&a);
        return 2;
    }
    int rc = 0;
    if (a.n_params != b.n_params || strcmp(a.ops->name, b.ops->name) || !a.adam_m || !b.adam_m) {
        fprintf(stderr, "model_diff: the models differ in shape\n");
        rc = 2;
    } else {
        double mx = 0;
        for (size_t i = 0; i < a.n_params; i++) {
            double e = fabs((double)a.params[i] - b.params[i]);
            if (!(e <= mx)) mx = e;
        }
        printf("{\"n_params\":%zu,\"max_abs\":%.9g,\"rel_l2\":%.9g,\"m_rel_l2\":%.9g,"
               "\"v_rel_l2\":%.9g,\"step_a\":%lld,\"step_b\":%lld,\"rays_next_a\":%d,"
               "\"rays_next_b\":%d}\n",
               a.n_params, mx, rel_l2(a.params, b.params, a.n_params),
               rel_l2(a.adam_m, b.adam_m, a.n_params), rel_l2(a.adam_v, b.adam_v, a.n_params),
               (long long)a.step, (long long)b.step, a.rays_next, b.rays_next);
    }
    nrf_model_free(&a);
    nrf_model_free(&b);
    return rc;
}
