/* Surfaces where the rendered depth puts them: TSDF fusion (Curless & Levoy 1996; nerfstudio's
 * `tsdf` mesh export) of depth maps rendered from the training cameras, and the region of
 * interest of a real capture from its sparse points.
 *
 * Each view renders its expected ray distance per pixel (pixels less than half opaque, and those
 * on a depth edge, count as seeing nothing there: free space up to the far plane). A voxel at
 * ray distance r from a view's camera, whose pixel says depth D, gets the signed distance
 * (D - r) / mu clamped to [-1, 1], mu = trunc voxels; voxels more than mu behind the surface a
 * view sees learn nothing from it. The TSDF is the mean over the views; the surface is its zero
 * level (marching cubes), kept only in cubes all of whose corners some view measured, so space
 * no view sees (inside objects, under a table) adds no faces. A floater one view sees and the
 * others see through averages out. */
#ifndef NRF_EXPORT_MESH_TSDF_H
#define NRF_EXPORT_MESH_TSDF_H

#include "export/mesh.h"
#include "scene/dataset.h"

typedef struct {
    const nrf_camera *cams; /* the views (model frame) */
    int n_cams;
    int resolution;    /* voxels along the box's longest side (2..1024) */
    float bbox[6];     /* the region (model frame) */
    float trunc;       /* truncation in voxels (default 4) */
    int downscale;     /* depth maps at 1/N of each camera's resolution (default 1) */
    int max_side;      /* ... and at most this many pixels a side (default 640) */
    float min_opacity; /* pixels below it see nothing (default 0.5) */
    int progress;
} nrf_tsdf_opts;

/* The zero level of the fused TSDF in o->bbox (vertices with normals, no colours). */
nrf_status nrf_tsdf_mesh(nrf_model *m, const nrf_tsdf_opts *o, nrf_mesh *out);

/* The sparse points of a dataset loaded with the model's frame (COLMAP tracks projected into
 * its views, ds->kp): each view's points raised back to 3D (model frame), so a point appears once
 * per view that sees it. *pts malloc'ed [*n][3]; *n 0 (and *pts NULL) when the data has none. */
nrf_status nrf_dataset_sparse_points(const nrf_dataset *ds, float **pts, size_t *n);

/* The box of points: per axis the q and 1 - q quantiles (q in [0, 0.5)), grown by `grow` of its
 * size on every side. NRF_ERR_STATE with fewer than 16 points. */
nrf_status nrf_points_box(const float *pts, size_t n, float q, float grow, float box[6]);

#endif
