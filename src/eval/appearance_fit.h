/* The NeRF-W test protocol for models with per-image appearance codes: a held-out image has no
 * code of its own, so one is fitted (from the mean code, the parameters frozen, Adam on the code
 * alone) to the left half of its pixels, and the image is then scored on its right half only. A
 * model without codes is scored on the same right half, unfitted, so the figures compare. */
#ifndef NRF_EVAL_APPEARANCE_FIT_H
#define NRF_EVAL_APPEARANCE_FIT_H

#include "model/model.h"

#include <stdint.h>

typedef struct {
    int iterations; /* Adam steps on the code (default 64) */
    int rays;       /* rays per step, drawn uniformly from the left half (default 1024) */
    double lr;      /* Adam learning rate (default 0.02; b1 0.9, b2 0.999, eps 1e-8) */
    uint64_t seed;  /* pixel draws and march jitter (default 0); view k uses stream k */
} nrf_fit_opts;

void nrf_fit_opts_default(nrf_fit_opts *o);

/* The split of a w-wide image: the left half is x < nrf_fit_split(w), the right half the rest. */
static inline int nrf_fit_split(int w) {
    return w / 2;
}

/* Fits m's render code to the left half of view `view` (camera cam, ground truth gt [h][w][3]
 * composited on bg) and leaves it set (nrf_appearance_set_code(app, NULL) restores the mean).
 * *mse (may be NULL): the MSE of the last step's batch. A model without codes: nothing is done
 * (NRF_OK). */
nrf_status nrf_appearance_fit(nrf_model *m, const nrf_camera *cam, const float *gt,
                              const float bg[3], int view, const nrf_fit_opts *o, double *mse);

/* The columns [x0, w) of the w x h image src [h][w][3] -> dst [h][w - x0][3]. */
void nrf_image_columns(float *dst, const float *src, int w, int h, int x0);

#endif
