/* Point-cloud export: one coloured, oriented point per confidently opaque rendered pixel. */
#ifndef NRF_EXPORT_POINTS_H
#define NRF_EXPORT_POINTS_H

#include "export/mesh.h"

typedef struct {
    int max_points;       /* keep at most this many (default 1000000) */
    float min_opacity;    /* pixels must be more opaque than this (default 0.9) */
    int orbit_views;      /* views when no cameras are given (default 60) */
    int orbit_w, orbit_h; /* orbit image size; 0: the training resolution (else 400) */
    float normal_step;    /* finite-difference step; 0: 1/128 of the aabb's longest side */
    uint64_t seed;        /* subsampling */
    int progress;         /* progress lines (default 1) */
} nrf_points_opts;

void nrf_points_opts_default(nrf_points_opts *o);

/* Renders each of the n_cams cameras (cams NULL: o->orbit_views orbit views in three rings
 * around the training elevation, nrf_orbit_camera) and turns each pixel whose opacity exceeds
 * o->min_opacity into a point at its expected depth, o + (depth / opacity) d, coloured with the
 * rendered colour (un-premultiplied) and oriented by the unit negative density gradient
 * (central differences with step h, 1/128 of the aabb's longest side by default, taken h in
 * front of the point along the ray; -d where it vanishes). With more
 * candidates than o->max_points, a uniform subset (seeded reservoir sampling) is kept. out is a
 * point cloud (tri NULL). No candidate at all is NRF_ERR_STATE. */
nrf_status nrf_export_points(nrf_model *m, const nrf_camera *cams, int n_cams,
                             const nrf_points_opts *o, nrf_mesh *out);

#endif
