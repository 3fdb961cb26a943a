/* A baked radiance field (docs/baked.md): a block-sparse lattice over the field's unit cube
 * (scene/space.h: the aabb for bounded scenes, contracted space for unbounded ones) whose
 * points hold an 8-bit density code, the diffuse colour and NRF_BAKE_FEAT features, and the
 * view MLP of the bake-friendly head (field/field.h). Rendering marches the lattice with
 * trilinear lookups, skipping empty space (block distances and group masks, in contracted space
 * too) and stopping a ray once its transmittance is spent, composites diffuse colour and
 * features, and runs the view MLP once per pixel (SNeRG's deferred shading). */
#ifndef NRF_RENDER_BAKED_H
#define NRF_RENDER_BAKED_H

#include "core/status.h"
#include "field/field.h"

#include <stddef.h>
#include <stdint.h>

#define NRF_BAKED_BLOCK 8                  /* cells per block side */
#define NRF_BAKED_BP (NRF_BAKED_BLOCK + 1) /* lattice points per block side */
#define NRF_BAKED_CH 8                     /* bytes per point: sigma, rgb, features */
#define NRF_BAKED_PTS (NRF_BAKED_BP * NRF_BAKED_BP * NRF_BAKED_BP) /* 729 */
#define NRF_BAKED_BLOCK_BYTES ((size_t)NRF_BAKED_PTS * NRF_BAKED_CH)
#define NRF_BAKED_EMPTY 0xffffffffu
#define NRF_BAKED_FAR 0x80000000u /* nrf_baked.info: an empty block, its distance below */
#define NRF_BAKED_MAX_RES 2048
#define NRF_BAKED_DIST_MAX 16
#define NRF_BAKED_T_FLOOR                                                                          \
    1e-2f /* transmittance at which a ray stops, its opacity then taken as 1 */

typedef struct {
    int res;      /* cells per side of the lattice, a multiple of NRF_BAKED_BLOCK */
    int nb;       /* blocks in the atlas */
    int contract; /* 1: the unit cube is contracted space around the aabb */
    float aabb[6];
    float log_lo, log_hi; /* density code q in 1..255: sigma = exp(lo + (q - 1) (hi - lo) / 254) */
    float step;           /* march step in cells (bounded; the first step of contracted) */
    float near, far;
    /* 1: the field's space is NDC (forward-facing captures, scene/space.h): the lattice is a
     * bounded one over the NDC box, and a camera's rays go into it through nrf_ndc_ray with
     * these image width, height and focal (the model's ndc_w, ndc_h, ndc_f) */
    int ndc;
    float ndc_whf[3];
    uint32_t *index; /* [(res/8)^3] block of each cell block (x fastest), or NRF_BAKED_EMPTY */
    uint8_t *atlas;  /* [nb][9][9][9][8] (x fastest) */
    nrf_view_mlp mlp;
    float lut[256]; /* sigma of each code */
    /* acceleration (nrf_baked_prepare): per block of the index the Chebyshev distance in
     * blocks to the nearest occupied one (0: occupied; capped at NRF_BAKED_DIST_MAX), so the
     * cube of 2 dist - 1 blocks around an empty one is empty; per atlas block a bit for each
     * of its 4^3 groups of 2^3 cells, set where a corner of a cell in the group has density;
     * the box of the occupied blocks in cells */
    uint8_t *dist;
    uint64_t *occ;
    uint32_t *info; /* per block of the index: its atlas block, or 0x80000000 | its distance */
    float occ_lo[3], occ_hi[3];
} nrf_baked;

#define NRF_BAKED_NO_POINT SIZE_MAX

/* The cell of lattice position g (clamped into the lattice) of a lattice of R cells per side:
 * c [3], fractions f [3]; returns the index of its block (the renderers' march inlines it). */
static inline __attribute__((always_inline)) size_t nrf_baked_cell_at(int R, const float g[3],
                                                                      int c[3], float f[3]) {
    for (int k = 0; k < 3; k++) {
        float x = g[k] < 0 ? 0 : g[k] > (float)R ? (float)R : g[k];
        int i = (int)x;
        if (i >= R) i = R - 1;
        c[k] = i;
        f[k] = x - (float)i;
    }
    size_t rb = (size_t)(R / NRF_BAKED_BLOCK);
    return ((size_t)(c[2] >> 3) * rb + (size_t)(c[1] >> 3)) * rb + (size_t)(c[0] >> 3);
}

/* The cell of lattice position g (clamped into the lattice), its fractions f [3] and the flat
 * atlas point (block * NRF_BAKED_PTS + point) of its corner (0,0,0); NRF_BAKED_NO_POINT when
 * its block is empty. */
static inline size_t nrf_baked_cell_point(const nrf_baked *b, const float g[3], float f[3]) {
    int c[3];
    uint32_t blk = b->index[nrf_baked_cell_at(b->res, g, c, f)];
    if (blk == NRF_BAKED_EMPTY) return NRF_BAKED_NO_POINT;
    return (size_t)blk * NRF_BAKED_PTS +
           (size_t)(((c[2] & 7) * NRF_BAKED_BP + (c[1] & 7)) * NRF_BAKED_BP + (c[0] & 7));
}

/* A camera's ray o, d (the model's frame, d unit) into the lattice's space: through NDC where
 * the lattice is in NDC (d stays unit), else as it is. */
void nrf_baked_ray_in(const nrf_baked *b, float o[3], float d[3]);

void nrf_baked_free(nrf_baked *b);
/* Allocates index and atlas for res and nb (limits checked first); sets the lut from the
 * range. */
nrf_status nrf_baked_alloc(nrf_baked *b, int res, int nb);
void nrf_baked_set_lut(nrf_baked *b);
/* After index and log range are final: the code table and the acceleration structures. */
nrf_status nrf_baked_prepare(nrf_baked *b);
/* cell [nb]: the index position (block cell, x fastest) of every atlas block, or
 * NRF_BAKED_EMPTY for a block no index entry names. Allocated here (free()). */
nrf_status nrf_baked_block_cells(const nrf_baked *b, uint32_t **cell);
/* The block cell bc [3] of atlas block i from cell [] (rb blocks per side). */
static inline void nrf_baked_cell_of_block(const uint32_t *cell, int rb, int i, int bc[3]) {
    bc[0] = (int)(cell[i] % rb), bc[1] = (int)(cell[i] / rb % rb), bc[2] = (int)(cell[i] / rb / rb);
}

/* The other copy j (1..7: bits for the axes on which it lies in the neighbour block) of local
 * lattice point l of the block at cell bc: its atlas block *o and point *p; 0 if there is
 * none. */
int nrf_baked_other_copy(const nrf_baked *b, const int bc[3], const int l[3], int j, uint32_t *o,
                         int *p);

/* read [nb * 729]: 1 for the points some lookup reads (a corner of a cell with density at a
 * corner), in any of the point's copies. Allocated here (free()). */
nrf_status nrf_baked_read_points(const nrf_baked *b, const uint32_t *cell, uint8_t **read);

/* Zeroes the colour channels of the lattice points no lookup reads (every cell around them,
 * in every block that holds the point, has no density at its corners): renders stay the same,
 * and the atlas deflates better. */
nrf_status nrf_baked_clear_unread(nrf_baked *b);
/* 8-bit density code of sigma (0: below exp(log_lo)). */
uint8_t nrf_baked_code(const nrf_baked *b, float sigma);

/* Lookup at a lattice position g (in cells, [0, res]^3): sigma and 7 colour channels (rgb,
 * features in [0,1]); 0 when the block is empty. The scalar reference and the SIMD path. */
float nrf_baked_lookup_ref(const nrf_baked *b, const float g[3], float ch[7]);
float nrf_baked_lookup(const nrf_baked *b, const float g[3], float ch[7]);

/* The view MLP over n composited samples: diffuse [n][3], feat [n][NRF_BAKE_FEAT], dir [n][3]
 * -> rgb [n][3]; SIMD (16 at a time) where the CPU has it, else nrf_view_mlp_eval. */
void nrf_baked_shade(const nrf_view_mlp *v, int n, const float *diffuse, const float *feat,
                     const float *dir, float *rgb);

/* Renders n rays (o, d unit [n][3], in the field's space) on background bg -> rgb [n][3],
 * depth [n], opacity [n] (either may be NULL). Parallel over rays. */
nrf_status nrf_baked_render(const nrf_baked *b, int n, const float *o, const float *d,
                            const float bg[3], float *rgb, float *depth, float *opacity);

/* One ray of the renderers' march (o, d unit, in the field's space) without compositing:
 * visit(ctx, t, dt, g) for its samples in order (t along the ray, dt the step its alpha takes,
 * g [3] its lattice position in cells), until visit returns 0 or the ray ends. skip = 1: only the
 * samples nrf_baked_render looks up (those in the empty boxes of nrf_baked_prepare's
 * structures are passed over, and a bounded ray starts at the box of the occupied blocks);
 * skip = 0: every sample (those skipped have no density). The sample positions
 * (docs/baked.md, "Rendering") are the same either way. */
typedef int (*nrf_baked_visit)(void *ctx, float t, float dt, const float g[3]);
void nrf_baked_march(const nrf_baked *b, const float o[3], const float d[3], int skip,
                     nrf_baked_visit visit, void *ctx);

/* The visibility of the atlas blocks from n rays (o, d unit [n][3], the field's space): each
 * wmax [nb] is raised to the largest share of a ray's colour the block gives (the sum of the
 * weights T alpha of the ray's samples in it) over the rays. Parallel. */
nrf_status nrf_baked_visibility(const nrf_baked *b, int n, const float *o, const float *d,
                                float *wmax);

#endif
