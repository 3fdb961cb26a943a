/* A UV atlas for a mesh, and the surface point behind each of its texels.
 *
 * Charts: each triangle takes the axis (+-x, +-y, +-z) its normal is closest to, smoothed so a
 * triangle follows its neighbours' axis when most of them agree and it faces that axis within
 * 60 degrees; a chart is a connected region of triangles of one axis, projected orthographically
 * along that axis (each triangle keeps at least half of its area). A triangle whose projection
 * would cover a texel the chart already covers (a fold, a spiral) starts a chart of its own, so
 * no two triangles share texels. Charts are packed as rectangles, tallest first, in shelves into
 * the square texture, at the largest scale (texels per unit of length, the same for every chart)
 * where they fit, each with `pad` texels of gutter on every side so that filtering and dilation
 * past a chart's border never reach another chart. */
#ifndef NRF_EXPORT_MESH_UV_H
#define NRF_EXPORT_MESH_UV_H

#include "export/mesh.h"

typedef struct {
    int charts;
    float texels_per_unit; /* the packing scale */
    float fill;            /* fraction of the texture's texels inside triangles */
} nrf_uv_info;

/* Gives m (triangles, no uv yet) texture coordinates in a size x size atlas (size 16..16384,
 * pad 1..16): vertices on chart seams are split (positions, normals and colours copied), m->uv
 * set; m->tex stays NULL (the caller fills it), m->tex_w = m->tex_h = size. */
nrf_status nrf_mesh_uv_atlas(nrf_mesh *m, int size, int pad, nrf_uv_info *info);

/* What each texel of m's atlas shows: the point of the surface (model frame) and its normal
 * (the interpolated vertex normal), for the texels inside a triangle and those within `border`
 * texels of one (the nearest point of the nearest triangle of the texel's chart); state 1
 * inside, 2 border, 0 nothing (pos and normal undefined). */
typedef struct {
    int w, h;
    float *pos;     /* [h][w][3] */
    float *normal;  /* [h][w][3] */
    uint8_t *state; /* [h][w] */
    size_t n_inside, n_border;
} nrf_texel_map;

nrf_status nrf_texel_map_build(const nrf_mesh *m, int border, nrf_texel_map *tm);
void nrf_texel_map_free(nrf_texel_map *tm);

#endif
