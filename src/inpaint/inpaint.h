/* Classical 2D inpainting, for filling the masked region of each training image when an object
 * is removed from a capture (train/removal.c).
 *
 * Colour: exemplar-based, multi-scale PatchMatch (Wexler, Shechtman and Irani 2007; Barnes et al.
 * 2009). An image pyramid is built with the hole growing at each coarser level (a coarse pixel is
 * a hole when any of its children is); the coarsest hole starts from the harmonic fill below.
 * At every level, expectation-maximisation rounds alternate a PatchMatch search (random offsets,
 * propagation from scan-order neighbours, random search with a halving radius) of the nearest
 * source patch for every patch that touches the hole, with a vote: each hole pixel becomes the
 * mean of what the overlapping patches' sources say it is, weighted by the patches' similarity.
 * A source patch lies wholly inside the image and wholly in its known part. The nearest-neighbour
 * field is carried to the next finer level (doubled offsets). Deterministic for a given seed and
 * independent of the thread count.
 *
 * Smooth (depth): the harmonic fill (the solution of Laplace's equation in the hole with the
 * known pixels as boundary values), solved coarse to fine with Gauss-Seidel sweeps. A linear
 * ramp is reproduced exactly; depth is filled as inverse depth, which is linear in the image
 * over a plane. */
#ifndef NRF_INPAINT_INPAINT_H
#define NRF_INPAINT_INPAINT_H

#include "core/status.h"

#include <stdint.h>

typedef struct {
    int patch;       /* patch side, odd (7) */
    int em_coarse;   /* EM rounds at the coarsest level (12) */
    int em_fine;     /* at the other levels (4) */
    int pm_iters;    /* PatchMatch passes per EM round (2) */
    int coarse_side; /* the pyramid stops when the shorter side would fall below this (40) */
    uint64_t seed;
} nrf_inpaint_opts;

void nrf_inpaint_opts_default(nrf_inpaint_opts *o);

/* img [h][w][c] (c in 1..4, floats) is filled in place where hole [h*w] is non-zero; known
 * pixels are left as they are. Fails (message set) when nothing is known or memory runs out. */
nrf_status nrf_inpaint_patch(float *img, const uint8_t *hole, int w, int h, int c,
                             const nrf_inpaint_opts *o);

/* Harmonic fill of img [h][w][c] where unknown [h*w] is non-zero (4-neighbour Laplace equation,
 * successive over-relaxation until no value moves by more than 1e-6 of the known value range).
 * Fails when nothing is known or memory runs out. */
nrf_status nrf_inpaint_smooth(float *img, const uint8_t *unknown, int w, int h, int c);

#endif
