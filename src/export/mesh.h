/* Surface export: marching cubes over a scalar grid, the density grid of a model (or the TSDF
 * of its rendered depth, export/mesh_tsdf.h), floaters dropped and the mesh simplified
 * (export/mesh_clean.h), a UV atlas (export/mesh_uv.h) textured from the field
 * (export/mesh_texture.h), and PLY / OBJ (+ MTL + PNG) / glTF 2.0 writers (export/gltf.h). A point
 * cloud is an nrf_mesh without triangles (tri NULL). docs/mesh.md describes the whole pipeline.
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
    /* a texture: uv [n_verts][2] in glTF's convention (u right, v down, (0, 0) the top-left
     * corner of the image's first texel) and tex [tex_h][tex_w][3] RGB (sRGB), row 0 at the
     * top; both NULL without one */
    float *uv;
    uint8_t *tex;
    int tex_w, tex_h;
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

/* The texture's file beside a mesh file: "<path without its extension>.png" (cap bytes). */
nrf_status nrf_mesh_texture_path(const char *path, char *out, size_t cap);

/* Binary little-endian PLY: vertex x y z (float) [nx ny nz (float)] [s t (float)] [red green blue
 * (uchar)], then, when tri is set, face list (uchar count, int indices). With a texture: s t are
 * the texture coordinates with t up (MeshLab's convention: t = 1 - v), the header names the
 * image ("comment TextureFile NAME.png", MeshLab's and Open3D's key) and the image is written
 * beside the file first (nrf_mesh_texture_path). Atomic, each file. */
nrf_status nrf_mesh_write_ply(const nrf_mesh *m, const char *path);
/* Wavefront OBJ: "v x y z [r g b]" (vertex-colour extension, colours in [0,1]), "vn" lines,
 * faces "f a//a b//b c//c" (1-based). With a texture also "vt u t" lines (t = 1 - v), faces
 * "f a/a/a ...", and "mtllib NAME.mtl" / "usemtl": the material file (map_Kd NAME.png) and the
 * image are written beside the OBJ first. Atomic, each file. */
nrf_status nrf_mesh_write_obj(const nrf_mesh *m, const char *path);
/* The formats, chosen by extension (any case). */
typedef enum {
    NRF_MESH_FMT_NONE = 0,
    NRF_MESH_FMT_PLY,
    NRF_MESH_FMT_OBJ,
    NRF_MESH_FMT_GLB,  /* binary glTF 2.0 */
    NRF_MESH_FMT_GLTF, /* glTF 2.0 JSON + NAME.bin + NAME.png */
} nrf_mesh_format;
nrf_mesh_format nrf_mesh_format_of(const char *path);
/* By extension: .ply, .obj, .glb or .gltf (export/gltf.h); anything else is NRF_ERR_ARG. */
nrf_status nrf_mesh_write(const nrf_mesh *m, const char *path);

/* Orbit view k of n for exports: nrf_orbit_camera in three rings, at the training cameras'
 * elevation and 0.35 rad below and above it. */
void nrf_export_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam);

/* Fixed density iso-level: the density at which a layer 1/64 of the scene box's longest side L
 * is half opaque, ln 2 / (L / 64) (14.8 for the Blender scenes' 3-unit box). The fallback of
 * the calibrated default (nrf_export_mesh). */
float nrf_mesh_default_threshold(const nrf_model *m);

/* How the surface is found. */
typedef enum {
    NRF_MESH_AUTO = 0,    /* density on bounded scenes, TSDF on real (unbounded) captures */
    NRF_MESH_DENSITY = 1, /* marching cubes of the density field at a threshold */
    NRF_MESH_TSDF = 2,    /* fusion of depth maps rendered from the training cameras */
} nrf_mesh_method;

typedef struct {
    int resolution;  /* grid samples along the box's longest side, 2..1024; 0 (default): 320 for
                        the density method, 256 for TSDF */
    float threshold; /* density iso-level; <= 0: calibrated (see nrf_export_mesh) */
    int use_bbox;    /* 0: the model's aabb */
    float bbox[6];   /* min xyz, max xyz */
    int colors;      /* colour the mesh: vertex colours, and the texture (default 1) */
    int batch;       /* points per field call; 0 (default): as nrf_model_density */
    int progress;    /* progress lines while sampling (default 1) */
    int method;      /* nrf_mesh_method (default NRF_MESH_AUTO) */
    int faces;       /* simplify to at most this many triangles; 0: keep marching cubes' (default
                        300000) */
    int keep_components; /* keep only the N largest connected pieces; 0: no such limit (default) */
    float min_component; /* drop pieces with fewer than this fraction of the triangles
                            (default 0.01; 0: keep them) */
    int texture_size;    /* side of the square texture atlas; 0: vertex colours only (2048) */
    int drop_hidden;     /* density method: drop the triangles no view from outside sees
                            (export/mesh_texture.h nrf_mesh_drop_hidden; default 1) */
    float tsdf_trunc;    /* TSDF truncation in grid cells (default 4) */
    int tsdf_downscale;  /* depth maps at 1/N of the training cameras' resolution (default 1) */
    const nrf_camera *cams; /* the views that texture and TSDF use (model frame), or NULL: the
                               model's training cameras (orbit views for models without) */
    int n_cams;
    const nrf_dataset *images; /* the training views (model frame) whose pixels colour the
                                  surface (export/mesh_texture.h), or NULL: the field's colour;
                                  a model with the view-independent head uses that either way */
} nrf_mesh_opts;

void nrf_mesh_opts_default(nrf_mesh_opts *o);

typedef struct {
    float threshold;                /* the density iso-level used */
    int calibrated;                 /* 1: chosen from the model's own silhouettes */
    float calib_iou;                /* agreement of those silhouettes at that level */
    int calib_opaque;               /* opaque calibration rays */
    float density_min, density_max; /* over the grid */
    int method;                     /* nrf_mesh_method used (DENSITY or TSDF) */
    int resolution;                 /* the grid's samples along the box's longest side */
    int mc_tris;                    /* triangles out of marching cubes */
    int tris_hidden;                /* of those, inside the solid: seen by no view */
    int components, components_kept, tris_dropped; /* connected pieces, kept, triangles lost */
    int simplified_tris;                           /* after simplification (0: not simplified) */
    int charts;                                    /* UV charts (0: no texture) */
    float atlas_fill;      /* fraction of the texture's texels on the surface */
    float texels_per_unit; /* texture resolution on the surface (model units) */
    int tex_views;         /* cameras the texture was seen from */
    float tex_unseen;      /* fraction of surface texels no camera sees */
    int tex_diffuse;       /* 1: the model's view-independent head gave the colours */
    int tex_images;        /* 1: the training images gave them */
} nrf_mesh_info;

/* The whole export: the surface (o->method), pieces dropped (o->keep_components,
 * o->min_component), simplified to o->faces, and with o->colors a texture atlas of
 * o->texture_size texels a side (or vertex colours only, texture_size 0); vertex colours are
 * always set with o->colors. Everything in the model's frame; the CLI converts.
 *
 * Density method: samples the geometry field's density on the grid, extracts the surface at the
 * threshold and colours it (export/mesh_texture.h). The outermost layer of the grid is treated as
 * empty, so the surface is closed even where the bbox cuts through geometry. ngp fields interpolate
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
