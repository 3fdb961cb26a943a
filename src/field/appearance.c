#include "field/appearance.h"

#include "core/mem.h"

#include <string.h>

nrf_status nrf_appearance_init(nrf_appearance *a, int dim, int n_images, size_t offset,
                               int max_rays) {
    memset(a, 0, sizeof *a);
    if (dim < 1 || dim > NRF_APPEARANCE_MAX_DIM)
        return nrf_fail(NRF_ERR_ARG, "appearance codes of %d floats: 1 to %d", dim,
                        NRF_APPEARANCE_MAX_DIM);
    if (n_images < 1)
        return nrf_fail(NRF_ERR_ARG,
                        "appearance codes need the number of training images (%d given)", n_images);
    if (max_rays < 1) max_rays = 1;
    a->ray_sum = nrf_alloc(sizeof(float) * (size_t)max_rays * (size_t)dim);
    if (!a->ray_sum)
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the appearance codes of %d rays",
                        max_rays);
    a->dim = dim;
    a->n_images = n_images;
    a->offset = offset;
    a->ray_cap = max_rays;
    return NRF_OK;
}

void nrf_appearance_free(nrf_appearance *a) {
    nrf_free(a->ray_sum);
    memset(a, 0, sizeof *a);
}

size_t nrf_appearance_params(const nrf_appearance *a) {
    return (size_t)a->n_images * (size_t)a->dim;
}

void nrf_appearance_init_params(const nrf_appearance *a, float *params, nrf_rng *rng) {
    float *t = params + a->offset;
    for (size_t i = 0, n = nrf_appearance_params(a); i < n; i++)
        t[i] = NRF_APPEARANCE_INIT_STD * nrf_rng_normal(rng);
}

void nrf_appearance_mean(const nrf_appearance *a, const float *params, float *code) {
    const float *t = params + a->offset;
    for (int j = 0; j < a->dim; j++) {
        double s = 0;
        for (int k = 0; k < a->n_images; k++) s += t[(size_t)k * a->dim + j];
        code[j] = a->n_images > 0 ? (float)(s / a->n_images) : 0.0f;
    }
}

void nrf_appearance_render_code(const nrf_appearance *a, const float *params, float *code) {
    if (a->has_code)
        memcpy(code, a->code, sizeof(float) * (size_t)a->dim);
    else
        nrf_appearance_mean(a, params, code);
}

void nrf_appearance_set_code(nrf_appearance *a, const float *code) {
    a->has_code = code != NULL;
    if (code) memcpy(a->code, code, sizeof(float) * (size_t)a->dim);
}

static int has_image(const nrf_appearance *a, const int *cam, int r) {
    return cam && cam[r] >= 0 && cam[r] < a->n_images;
}

void nrf_appearance_fill(const nrf_appearance *a, const float *params, const int *cam, int n_rays,
                         const int *ray_off, const int *ray_cnt, float *cond) {
    /* cam [n_rays], layout [n_rays] -> cond [samples][dim] */
    int D = a->dim;
    if (D <= 0) return;
    float rc[NRF_APPEARANCE_MAX_DIM];
    nrf_appearance_render_code(a, params, rc);
    const float *t = params + a->offset;
    size_t bytes = sizeof(float) * (size_t)D;
#pragma omp parallel for schedule(static) if (n_rays >= 1024)
    for (int r = 0; r < n_rays; r++) {
        const float *src = has_image(a, cam, r) ? t + (size_t)cam[r] * D : rc;
        float *dst = cond + (size_t)ray_off[r] * D;
        for (int j = 0; j < ray_cnt[r]; j++) memcpy(dst + (size_t)j * D, src, bytes);
    }
}

void nrf_appearance_scatter(nrf_appearance *a, float *d_params, const int *cam, int n_rays,
                            const int *ray_off, const int *ray_cnt, const float *d_cond) {
    /* d_cond [samples][dim] -> d_params[offset..] +=, d_code += */
    int D = a->dim;
    if (D <= 0) return;
    NRF_ASSERT(n_rays <= a->ray_cap);
    float *rs = a->ray_sum;
#pragma omp parallel for schedule(static) if (n_rays >= 1024)
    for (int r = 0; r < n_rays; r++) {
        float *s = rs + (size_t)r * D;
        for (int k = 0; k < D; k++) s[k] = 0.0f;
        const float *g = d_cond + (size_t)ray_off[r] * D;
        for (int j = 0; j < ray_cnt[r]; j++)
            for (int k = 0; k < D; k++) s[k] += g[(size_t)j * D + k];
    }
    /* per image, rays in order: each column is one thread's, whatever the thread count */
    float *t = d_params ? d_params + a->offset : NULL;
#pragma omp parallel for schedule(static) if (n_rays >= 4096)
    for (int k = 0; k < D; k++)
        for (int r = 0; r < n_rays; r++) {
            if (!ray_cnt[r]) continue;
            float g = rs[(size_t)r * D + k];
            if (has_image(a, cam, r)) {
                if (t) t[(size_t)cam[r] * D + k] += g;
            } else {
                a->d_code[k] += g;
            }
        }
}
