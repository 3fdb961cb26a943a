/* Occupancy grid (instant-ngp): a res^3 grid of density estimates over the aabb, kept as an
 * exponential moving maximum of the field's density, and a bitfield of cells whose density
 * passes a threshold. Rays march only through occupied cells. */
#ifndef NRF_RENDER_OCCGRID_H
#define NRF_RENDER_OCCGRID_H

#include "core/rng.h"
#include "core/status.h"
#include "scene/camera.h"
#include "scene/space.h"

#include <stdint.h>

typedef struct nrf_occgrid {
    int res;
    float aabb[6];  /* bounded: the grid's box; contracted: the inner box (scene/space.h) */
    int contract;   /* 1: the grid covers all of space in contracted coordinates */
    float *density; /* [res^3], x fastest */
    uint8_t *bits;  /* [res^3 / 8] */
    /* coarse levels of the bitfield: level l = 1 .. mip_levels has (res >> l)^3 cells, one byte
     * each (x fastest), set when any of the cells of the bitfield it covers is occupied; the
     * bounded march jumps over the largest empty one (nrf_occgrid_build_mip keeps them) */
    uint8_t *mip;
    size_t mip_off[8]; /* level l starts at mip + mip_off[l] */
    int mip_levels;
    float threshold; /* last threshold used */
    double occupied_frac;
    /* scratch for updates */
    float *pts, *sig;
    uint32_t *cells;
    int scratch_cap;
    /* 1: the ranks of a job update the grid together (training over MPI): every rank draws the
     * same points, evaluates its share of them, and all apply every value in the same order */
    int shared;
} nrf_occgrid;

nrf_status nrf_occgrid_init(nrf_occgrid *g, int res, const float aabb[6], int contract);
void nrf_occgrid_free(nrf_occgrid *g);

/* The density callback evaluates sigma at n world points (n <= max batch it was told). */
typedef void (*nrf_density_fn)(void *ctx, int n, const float *xyz, float *sigma);

/* One update: evaluates the density at a jittered point in each selected cell and sets
 * density = max(density * decay, new). all_cells: every cell; otherwise n_uniform random
 * cells plus n_occupied random occupied cells. Then rebuilds the bitfield with
 * threshold = min(max_threshold, mean density). batch: points per callback. */
nrf_status nrf_occgrid_update(nrf_occgrid *g, nrf_density_fn fn, void *ctx, int all_cells,
                              int n_uniform, int n_occupied, float decay, float max_threshold,
                              int batch, nrf_rng *rng);

/* Marks every cell that no camera of cams[n] sees (the cell's bounding sphere lies outside each
 * camera's frustum beyond distance `near`) as never occupied: its density is set to -1, updates
 * leave it there, and the bitfield never sets it (instant-ngp's untrained cells). Cameras are in
 * the grid's space (world, not NDC). Returns the fraction of cells left seen. */
double nrf_occgrid_mark_unseen(nrf_occgrid *g, const nrf_camera *cams, int n, float near);

/* Rebuilds the bitfield from the densities with the given threshold (and its coarse levels). */
void nrf_occgrid_rebuild_bits(nrf_occgrid *g, float threshold);
/* Rebuilds the coarse levels from the bitfield (after writing g->bits directly). */
void nrf_occgrid_build_mip(nrf_occgrid *g);

static inline int nrf_occgrid_cell_of(const nrf_occgrid *g, const float p[3]) {
    int c[3];
    float uu[3];
    nrf_space_to_unit(g->aabb, g->contract, p, uu);
    for (int k = 0; k < 3; k++) {
        float u = uu[k];
        int i = (int)(u * (float)g->res);
        if (u < 0.0f || i >= g->res) return -1;
        c[k] = i;
    }
    return c[0] + g->res * (c[1] + g->res * c[2]);
}

static inline int nrf_occgrid_test(const nrf_occgrid *g, int cell) {
    return (g->bits[cell >> 3] >> (cell & 7)) & 1;
}

/* Marches a ray (o, unit d) from t_start to far (inside the grid), skipping unoccupied cells
 * (bounded grids: to the exit of the largest empty cell of the coarse levels around it, then on
 * to the next step of the dt lattice: the samples of a march that tests every step);
 * writes up to max_out sample positions t_out (and their step lengths dt_out, if not NULL) and
 * returns their count. *t_next receives where the march stopped (for resuming), or +inf at the
 * end. The step is dt, or with cone > 0, clamp(t * cone, dt, dt_max) (cone-proportional steps
 * for unbounded scenes: the samples of a pixel's cone stay about equally spaced in
 * contracted space). */
int nrf_occgrid_march(const nrf_occgrid *g, const float o[3], const float d[3], float t_start,
                      float far, float dt, float cone, float dt_max, int max_out, float *t_out,
                      float *dt_out, float *t_next);

/* Step length at distance t (see nrf_occgrid_march). */
static inline float nrf_march_dt(float t, float dt, float cone, float dt_max) {
    if (cone <= 0.0f) return dt;
    float s = t * cone;
    return s < dt ? dt : s > dt_max ? dt_max : s;
}

/* Ray-aabb intersection: returns 0 on a miss, else [*t0, *t1]. */
int nrf_ray_aabb(const float aabb[6], const float o[3], const float d[3], float *t0, float *t1);

#endif
