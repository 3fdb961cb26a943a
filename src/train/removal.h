/* Removing a masked object from a capture (the system of Weder et al. 2023, "Removing Objects
 * From Neural Radiance Fields"): every training frame's masked region is inpainted in 2D
 * (colour with inpaint/inpaint.h's PatchMatch, depth with its harmonic fill of inverse depth;
 * or the user's inpaintings, inpaint_path / inpaint_depth_path), and the masked pixels are
 * supervised by those inpaintings, on the view-independent colour where the field has one,
 * weighted by a learned confidence per frame. With depth, the masked pixels that other frames see
 * come first (unless no_reproject): the other frames' pixels outside their masks, carried to 3D by
 * their depth and projected into the frame behind the masked surface, fill them (colour and
 * distance, a z-buffer), and a masked pixel whose ray the other frames see through everywhere is
 * empty; those pixels (seen) are supervised as observations, weight 1 on the colour; the 2D
 * inpainting fills the rest, with its depth kept beyond what other frames see through. The
 * 2D-inpainted pixels weigh
 *     L_k = c_k mean_masked |C - C_inpaint|^2  +  lambda u_k,    c_k = exp(-u_k), u_k >= 0,
 * (lambda = 0.005, the thesis's lambda_reg): the minimum over u_k is c_k = min(1, lambda / mse_k),
 * so frames whose inpaintings disagree with what the others make of the scene weigh less.
 * The u_k are optimised with Adam alongside the field. At `filter_rounds` evenly spaced points
 * of the run the least confident frames (a fraction of those left) stop supervising their
 * masked region, whose pixels are then left out as in a masked NeRF.
 *
 * Without remove_masked the same module only dilates the masks (mask_dilate) and supplies the
 * depth targets of the kept pixels. */
#ifndef NRF_TRAIN_REMOVAL_H
#define NRF_TRAIN_REMOVAL_H

#include "scene/dataset.h"
#include "train/train.h"

#include <stdint.h>

typedef struct {
    const nrf_dataset *ds;
    nrf_supervision sup;
    nrf_dataset draw; /* ds with the mask of the pixels to draw (a shallow copy) */
    uint8_t *hole;    /* [n_pixels] 1: the (dilated) mask removes the pixel; NULL: no masks */
    uint8_t *inp;     /* [n_pixels][4] premultiplied RGBA inpaintings (remove_masked) */
    float *inp_depth; /* [n_pixels] their ray distances (0: none) or NULL */
    uint8_t *seen;    /* [n_pixels] 1: a masked pixel filled from the other frames' depth, NULL */
    float box[6];     /* min, max corner of what the frames see outside their masks (seen) */
    uint8_t *active;  /* [n] 1: frame k's masked region supervises */
    float *u, *u_m, *u_v, *u_g; /* [n] confidence parameters, their Adam moments and gradient */
    int64_t u_step;
    int rounds_done, n_active;
} nrf_removal;

/* Prepares the supervision of ds for training into out_dir (inpaintings computed in parallel
 * over the frames and cached in sup->inpaint_dir or out_dir/inpaint, reused when the cache
 * matches). Fails with one line when remove_masked has no masks to work on. */
nrf_status nrf_removal_init(nrf_removal *r, const nrf_dataset *ds, const nrf_supervision *sup,
                            const char *out_dir);
void nrf_removal_free(nrf_removal *r);
/* The dataset whose mask the pixel sampler draws from. */
const nrf_dataset *nrf_removal_draw_set(const nrf_removal *r);

/* Target of the ray through pixel (x, y) of frame k on background bg: colour, depth (0: none),
 * loss weight and whether it supervises the view-independent colour (an inpainted pixel). */
void nrf_removal_target(const nrf_removal *r, int k, int x, int y, const float bg[3], float tgt[3],
                        float *depth, float *weight, uint8_t *diffuse);
/* After a step whose rays (frames cam [n], inpainted flags diffuse [n], squared colour errors
 * err [n]) reached the parameters: the confidences' gradient and Adam step. */
void nrf_removal_update(nrf_removal *r, int n, const int *cam, const uint8_t *diffuse,
                        const float *err);
/* Filtering: at progress (0..1) past the next round's point, drops the least confident frames;
 * returns 1 when the pixels to draw changed (the sampler is rebuilt). */
int nrf_removal_filter(nrf_removal *r, double progress);
/* out_dir/confidence.json: each frame's confidence and whether it still supervises. */
nrf_status nrf_removal_save(const nrf_removal *r, const char *out_dir);

#endif
