/* Colours of a mesh's surface from the field: the texture atlas's texels and the vertices.
 *
 * A point of the surface takes the field's view-independent colour:
 *   - with the training images (o->images): see below; else
 *   - a model with the view-independent head (train --bakeable): its diffuse colour composited
 *     along a short ray through the point against the normal (export/mesh_texture.c, `window`
 *     before and after the point), as a render would;
 *   - the training images: the mean over every view that sees the
 *     point of its pixel there (bilinear, premultiplied colour over alpha), weighted by cos^2 of
 *     the view's angle to the normal;
 *   - otherwise the mean over the views that see the point (at most `max_views`, the ones that
 *     face it most squarely, weighted by that cosine) of the colour the model renders along the
 *     ray from each view's camera through the point, started `window` before it (so what lies
 *     between the camera and the point never counts). A view sees the point when the point is
 *     in its image, faces its camera, and is no further than the mesh's own depth there (a
 *     z-buffer of the mesh in each view) plus `tolerance`. Points no view sees take the colour
 *     rendered straight against their normal.
 * Texels outside every chart are filled by push-pull (the mean of the nearest filled texels,
 * coarse to fine), so that mipmaps and filtering never reach undefined colour. */
#ifndef NRF_EXPORT_MESH_TEXTURE_H
#define NRF_EXPORT_MESH_TEXTURE_H

#include "export/mesh.h"
#include "export/mesh_uv.h"
#include "scene/dataset.h"

typedef struct {
    const nrf_dataset *images; /* the training views (model frame), or NULL: see above */
    const nrf_camera *cams;    /* views (model frame); NULL: orbit views of the model */
    int n_cams;
    int max_views;   /* views averaged per point (default 4) */
    float window;    /* model units (default: 2 density-grid cells) */
    float tolerance; /* model units: the visibility test's depth slack (default: 2 cells) */
    int max_side;    /* z-buffers at most this many pixels a side (default 512) */
    int batch;       /* field queries per call (0: the model's) */
    int progress;
} nrf_color_opts;

typedef struct {
    int views;     /* views the z-buffers were made for */
    size_t unseen; /* points no view sees */
    int diffuse;   /* 1: the model's view-independent head gave the colours */
    int images;    /* 1: the training images gave them */
} nrf_color_info;

/* rgb [n][3] in [0, 1] of n points pts [n][3] with unit normals nrm [n][3] on the surface of
 * mesh (model frame: its triangles are the occluders). */
nrf_status nrf_surface_colors(nrf_model *m, const nrf_mesh *mesh, const nrf_color_opts *o, int n,
                              const float *pts, const float *nrm, float *rgb, nrf_color_info *info);

/* Fills mesh->tex (tex_w x tex_h from the atlas) with the surface colours of the texels of tm
 * (nrf_texel_map_build), the rest by push-pull, and mesh->rgb with the texture at each vertex. */
nrf_status nrf_mesh_bake_texture(nrf_model *m, nrf_mesh *mesh, const nrf_texel_map *tm,
                                 const nrf_color_opts *o, nrf_color_info *info);

/* Drops the triangles of mesh (model frame) that no view sees: the n_cams cameras and n_sphere
 * views from all around the model's box (a Fibonacci sphere at the training cameras' distance,
 * below the scene too), a triangle seen when its centroid faces the view and lies no deeper
 * than the view's z-buffer of the mesh (plus tolerance) there. What goes are the surfaces
 * inside the solid (the closed bubbles and walls a density field leaves inside objects); what
 * any outside view could see stays. Unused vertices are removed. */
nrf_status nrf_mesh_drop_hidden(const nrf_model *m, nrf_mesh *mesh, const nrf_camera *cams,
                                int n_cams, int n_sphere, float tolerance, int *dropped);

/* Push-pull fill of the texels of rgb [h][w][3] whose known[i] is 0. */
nrf_status nrf_texture_fill(float *rgb, const uint8_t *known, int w, int h);

#endif
