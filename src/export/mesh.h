/* Surface export: marching cubes over a scalar grid, the density grid of a model, and
 * PLY / OBJ writers. A point cloud is an nrf_mesh without triangles (tri NULL).
 *
 * Winding: triangles are counter-clockwise seen from outside, where "outside" is the side of
 * lower values (lower density), so (b - a) x (c - a) points outwards and the signed volume
 * sum(a . (b x c)) / 6 of a closed surface is positive. Vertex normals point outwards too. */
#ifndef NRF_EXPORT_MESH_H
#define NRF_EXPORT_MESH_H

#include "core/status.h"
#include "model/model.h"

#include <stdint.h>

typedef struct {
    int n_verts, n_tris;
    float *pos;    /* [n_verts][3] */
    float *normal; /* [n_verts][3] unit length, or NULL */
    uint8_t *rgb;  /* [n_verts][3], or NULL */
    int32_t *tri;  /* [n_tris][3], or NULL (a point cloud) */
} nrf_mesh;

void nrf_mesh_free(nrf_mesh *m);

/* Marching cubes (Lorensen & Cline 1987, with the Bourke / Bloyd case table) on a grid of
 * dims[0] x dims[1] x dims[2] samples, x fastest: values[i + dims[0] * (j + dims[1] * k)] sits at
 * origin + (i, j, k) * spacing. The surface is {v = iso}; v >= iso is inside. Each vertex lies
 * on a grid edge (linear interpolation of v) and is shared by all triangles using that edge.
 * Normals: minus the central-difference gradient of v, interpolated along the edge (the
 * triangle normals where the gradient vanishes). rgb stays NULL. An empty surface is not an
 * error (n_tris 0). Limits: dims >= 2 each, fewer than 2^31 vertices and triangles. */
nrf_status nrf_marching_cubes(nrf_mesh *out, const float *values, const int dims[3],
                              const float origin[3], const float spacing[3], float iso);

/* Binary little-endian PLY: vertex x y z (float) [nx ny nz (float)] [red green blue (uchar)],
 * then, when tri is set, face list (uchar count, int indices). Atomic. */
nrf_status nrf_mesh_write_ply(const nrf_mesh *m, const char *path);
/* Wavefront OBJ: "v x y z [r g b]" (vertex-colour extension, colours in [0,1]), "vn" lines,
 * faces "f a//a b//b c//c" (1-based). Atomic. */
nrf_status nrf_mesh_write_obj(const nrf_mesh *m, const char *path);
/* By extension: .ply or .obj (any case); anything else is NRF_ERR_ARG. */
nrf_status nrf_mesh_write(const nrf_mesh *m, const char *path);

/* Orbit view k of n for exports: nrf_orbit_camera in three rings, at the training cameras'
 * elevation and 0.35 rad below and above it. */
void nrf_export_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam);

/* Fixed density iso-level: the density at which a layer 1/64 of the scene box's longest side L
 * is half opaque, ln 2 / (L / 64) (14.8 for the Blender scenes' 3-unit box). The fallback of
 * the calibrated default (nrf_export_mesh). */
float nrf_mesh_default_threshold(const nrf_model *m);

typedef struct {
    int resolution;  /* grid samples per axis, 2..1024 (default 256) */
    float threshold; /* density iso-level; <= 0: calibrated (see nrf_export_mesh) */
    int use_bbox;    /* 0: the model's aabb */
    float bbox[6];   /* min xyz, max xyz */
    int colors;      /* evaluate vertex colours (default 1) */
    int batch;       /* points per field call; 0 (default): as nrf_model_density */
    int progress;    /* progress lines while sampling (default 1) */
} nrf_mesh_opts;

void nrf_mesh_opts_default(nrf_mesh_opts *o);

typedef struct {
    float threshold;                /* the density iso-level used */
    int calibrated;                 /* 1: chosen from the model's own silhouettes */
    float calib_iou;                /* agreement of those silhouettes at that level */
    int calib_opaque;               /* opaque calibration rays */
    float density_min, density_max; /* over the grid */
} nrf_mesh_info;

/* Samples the geometry field's density on the grid, extracts the surface at the threshold and
 * (with o->colors) colours each vertex with the field's colour half a cell outside the surface,
 * looking inwards (direction = -normal). The outermost layer of the grid is treated as empty,
 * so the surface is closed even where the bbox cuts through geometry. ngp fields interpolate
 * edge crossings in log density (their network's own output, near linear across a cell);
 * vanilla fields in density. An empty surface is NRF_ERR_STATE, with the density range found.
 *
 * Default threshold (o->threshold <= 0): the level at which the mesh reproduces the model's own
 * silhouettes. Eight 48-pixel (vanilla: 32) orbit views are rendered; a ray meets the surface
 * {sigma >= T} when the grid's peak along it (trilinear) reaches T, and T is chosen to maximise the
 * IoU between those rays and the rays the renderer makes more than half opaque (exact, over the
 * sorted peaks; no extra field evaluations beyond the render). With fewer than 16 opaque rays the
 * fixed level nrf_mesh_default_threshold is used. Why not a fixed level: the density scale of a
 * model grows with training. Measured silhouette IoU (mesh vs dataset alpha masks) per fixed
 * level: lego_400 ngp at 31.4 dB (256^3): >= 0.99 for 5..25, best 0.995 at 15, 0.934 at 137
 * (one march step half opaque); the demo scene after 150 steps (96^3): best 0.93 at 2..3, 0.24
 * at 15; a 60 s lego run peaks below 10 and has no surface at all above it. info (may be NULL)
 * receives the level used and how it was found. */
nrf_status nrf_export_mesh(nrf_model *m, const nrf_mesh_opts *o, nrf_mesh *out,
                           nrf_mesh_info *info);

#endif
