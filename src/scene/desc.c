#include "scene/desc.h"

#include "core/limits.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void nrf_scene_desc_init(nrf_scene_desc *d) {
    memset(d, 0, sizeof *d);
}

void nrf_scene_desc_free(nrf_scene_desc *d) {
    for (int i = 0; i < d->n; i++) {
        free(d->frames[i].image);
        free(d->frames[i].mask);
        nrf_extras_free(&d->frames[i].ex);
    }
    free(d->frames);
    free(d->points);
    free(d->track_off);
    free(d->track_img);
    memset(d, 0, sizeof *d);
}

nrf_frame *nrf_scene_desc_add(nrf_scene_desc *d) {
    if (d->n >= nrf_limit.frames) {
        nrf_fail(NRF_ERR_LIMIT, "more than %lld frames (NERFC_MAX_FRAMES)", nrf_limit.frames);
        return NULL;
    }
    if (d->n == d->cap) {
        int ncap = d->cap ? 2 * d->cap : 16;
        nrf_frame *f = realloc(d->frames, sizeof *f * (size_t)ncap);
        if (!f) {
            nrf_fail(NRF_ERR_NOMEM, "out of memory for %d frames", d->n + 1);
            return NULL;
        }
        d->frames = f;
        d->cap = ncap;
    }
    nrf_frame *f = &d->frames[d->n++];
    memset(f, 0, sizeof *f);
    f->split = NRF_SPLIT_ANY;
    f->model = NRF_CAM_PINHOLE;
    f->c2w[0] = f->c2w[5] = f->c2w[10] = f->c2w[15] = 1.0;
    return f;
}

void nrf_colmap_to_c2w(const double q[4], const double t[3], double c2w[16]) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double n = sqrt(w * w + x * x + y * y + z * z);
    if (n > 0) w /= n, x /= n, y /= n, z /= n;
    /* R: world -> camera (OpenCV: +z forward, +y down) */
    double R[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
                   2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                   2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
    /* camera -> world: R^T, centre -R^T t; OpenCV -> OpenGL: negate the y and z columns */
    for (int r = 0; r < 3; r++) {
        c2w[r * 4 + 0] = R[0 * 3 + r];
        c2w[r * 4 + 1] = -R[1 * 3 + r];
        c2w[r * 4 + 2] = -R[2 * 3 + r];
        c2w[r * 4 + 3] = -(R[0 * 3 + r] * t[0] + R[1 * 3 + r] * t[1] + R[2 * 3 + r] * t[2]);
    }
    c2w[12] = c2w[13] = c2w[14] = 0;
    c2w[15] = 1;
}
