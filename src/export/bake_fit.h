/* The parts of the bake that work on the lattice's points (export/bake.c): which points a
 * lookup reads, the copies of a point in neighbouring blocks, and fitting the colour channels
 * and the view MLP to the training views (SNeRG's fine-tuning; with the density too by
 * default). */
#ifndef NRF_EXPORT_BAKE_FIT_H
#define NRF_EXPORT_BAKE_FIT_H

#include "render/baked.h"
#include "scene/dataset.h"

#include <stdint.h>

#define NRF_BAKE_MAX_SAMPLES 1024

typedef struct {
    float w;     /* T alpha */
    float T, dt; /* the transmittance before the sample, and its step */
    float alpha;
    uint32_t pt[8]; /* the flat atlas points of the cell's corners (block * 729 + point) */
    float tw[8];    /* their trilinear weights */
} nrf_bake_sample;

/* The samples with density of one ray (o, d unit, the field's space), in order, as the
 * renderers' march visits them (nrf_baked_march, skipping empty space; b prepared); stops where
 * T < NRF_BAKED_T_FLOOR (*T = 0 then) or after max samples. Returns their count. */
int nrf_bake_march(const nrf_baked *b, const float o[3], const float d[3], nrf_bake_sample *smp,
                   int max, float *T);

typedef struct {
    const nrf_dataset *ds; /* the training views, in the model's frame, with their pixels */
    double seconds;        /* how long to fit (> 0) */
    int steps;             /* and at most this many steps (0: no limit) */
    int rays;              /* rays per step (0: 8192) */
    float bg[3];           /* the background the pixels are composited on */
    float lr, lr_mlp;      /* Adam's learning rates of the lattice and the MLP (0: 1e-2, 2e-3) */
    int init_mlp;          /* 1: the view MLP starts from small random weights and a zero last
                              layer and the features at 0.5 (a model without the head); 0: from
                              the baked values */
    uint64_t seed;
    /* teacher views (optional): cameras between the training ones rendered by the model being
     * baked, rgb [sum of w h][3] composited on bg; a ray is drawn from them with probability
     * teacher_share, so the lattice also learns what the model shows where the training views
     * constrain it little */
    const nrf_camera *tcams;
    int ntcams;
    const float *trgb;
    float teacher_share;
    /* weight of a smoothness prior on the lattice: every point a ray touched is also pulled
     * towards its lattice neighbours within its block, smooth * sum (v - v_neighbour) added to
     * its gradient (on every second step, twice that; 0: none), so points few rays constrain
     * follow their neighbours rather than the noise of those rays */
    float smooth;
    /* 1: the density of every fitted point with density is fitted too (its logarithm, the
     * same Adam and rate), so that surfaces the lattice's trilinear density blurs sharpen
     * again; points without density stay empty */
    int density;
} nrf_bake_fit_opts;

/* Fits the colour channels (diffuse, features) of every needed point and the view MLP (and
 * with o->density the density of the points that hold some) to the training pixels through
 * the renderers' march and deferred shading (Adam, lazily on the points a step touched), then
 * writes them back quantised, every copy of a point alike; the caller rebuilds the blocks'
 * masks (nrf_baked_prepare). Logs the training PSNR before and after. */
nrf_status nrf_bake_fit(nrf_baked *b, const nrf_bake_fit_opts *o);

/* One ray's squared error (summed over RGB) through the fit's march and deferred shading, the
 * fitted points' channels v [][7] and densities sc [] (NULL: the atlas's codes) found through
 * map (flat atlas point -> fitted point); adds d error / d channel to g [][7], with sc d error /
 * d log density to gd [], and sets touched [] of the points it read. The fit's own step, for
 * the tests. */
float nrf_bake_ray_loss(const nrf_baked *b, const uint32_t *map, const float *v, const float *sc,
                        const nrf_view_mlp *mlp, const float o[3], const float d[3],
                        const float gt[3], const float bg[3], float *g, float *gd,
                        uint8_t *touched);

/* The fit's Adam step on the 7 channels of lattice point e: values v, moments m1 m2 [][7], the
 * gradient the sum of nt threads' g (nv floats apart; zeroed), the value clamped to [0, 1];
 * simd: the AVX-512 path (the CPU must have it), the same bits as the scalar one. */
void nrf_bake_adam7(int simd, float *v, float *m1, float *m2, float *g, size_t nv, int nt, size_t e,
                    float lr, float bc1, float bc2);

/* The fit's smoothness prior on lattice point e (values v [][7], map: a flat atlas point's
 * fitted point or NRF_BAKED_EMPTY, f: the flat index of e's canonical copy): sm times the sum
 * of e's differences from its neighbours within the block, added to g [e][7]; simd as above. */
void nrf_bake_prior7(int simd, const float *v, const uint32_t *map, size_t f, size_t e, float sm,
                     float *g);
#endif
