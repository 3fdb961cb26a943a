/* Posed images in memory: cameras plus premultiplied RGBA uint8 pixels. */
#ifndef NRF_SCENE_DATASET_H
#define NRF_SCENE_DATASET_H

#include "io/image.h"
#include "scene/camera.h"

#include <stddef.h>
#include <stdint.h>

#define NRF_DATASET_MAX_FRAMES NRF_DEFAULT_MAX_FRAMES /* default of NERFC_MAX_FRAMES */
#define NRF_JSON_MAX_BYTES (64u << 20)

typedef enum { NRF_BG_WHITE = 0, NRF_BG_BLACK = 1, NRF_BG_RANDOM = 2 } nrf_background;

typedef struct {
    int n;            /* number of images */
    nrf_camera *cams; /* n cameras */
    uint8_t *pixels;  /* all images, premultiplied RGBA, image k at offset[k] */
    size_t *offset;   /* byte offset of image k in pixels */
    size_t n_pixels;  /* total pixel count over all images */
    float near, far;  /* ray range in world units */
    float aabb[6];    /* scene bounds min xyz, max xyz */
    int has_alpha;    /* any image carried alpha < 255 */
    uint8_t *mask;    /* NULL, or one byte per pixel (index offset[k] / 4 + y * w + x): 0 = the
                         pixel is left out of training */
    int unbounded;    /* real capture: space beyond the aabb is contracted (scene/space.h) */
    float xform[12];  /* the normalising similarity applied to the input poses (row-major 3x4,
                         input -> model; scene/frame.h) */
    int ndc;          /* forward-facing capture rendered in NDC (scene/space.h) */
    float ndc_whf[3]; /* width, height and focal that define the NDC space */
    char name[64];    /* split name */
    /* per-frame extras (scene/extras.h), indexed as mask; NULL when no frame has them */
    float *depth;         /* expected ray distance in model units, 0 = no depth */
    uint8_t *inpaint;     /* [pixel][3] RGB: the user's inpaintings of the masked region */
    float *inpaint_depth; /* as depth: their depth */
    float depth_scale;    /* model units per dataset unit (the normalisation's scale) */
    uint8_t *given;       /* NULL, or [n]: bit 0 frame k has a given inpainting, bit 1 its depth */
    char **names;         /* NULL, or [n]: each view's image file name (no folder), or NULL */
    /* the sparse points each view sees (COLMAP tracks), projected: view k's are kp[3 kp_off[k]
     * .. 3 kp_off[k + 1]), each (x, y) in continuous pixel coordinates and the ray distance to
     * the point in model units (NULL: none) */
    float *kp;
    size_t *kp_off;
} nrf_dataset;

typedef struct {
    const char *split; /* "train", "val", "test" */
    int downscale;     /* >= 1, integer area averaging */
    float near, far;   /* <= 0: from the data (Blender: 2 and 6) */
    int limit;         /* > 0: first `limit` frames only */
    /* real captures (scene/load.h) */
    const char *format; /* NULL/"auto", "blender", "transforms", "colmap", "llff" */
    int holdout_every;  /* with no split in the data, every Nth frame is a test view (8) */
    const char *center; /* NULL/"auto", "focus", "poses", "points", "none" */
    double scale;       /* > 0: overrides the automatic scale */
    double aabb_scale;  /* --bounded: half-size of the box (default: the data's aabb_scale or 1) */
    int bounded;        /* 1: no contraction, the field covers only the box */
    int ndc;            /* forward-facing captures: 1 NDC rays, 0 not, -1 default (on for LLFF) */
    const float *frame; /* NULL: the normalising similarity is derived from the data; else the
                           model's stored frame (scene/frame.h), applied to the input poses
                           instead (center and scale are then not used) */
} nrf_load_opts;

void nrf_load_opts_default(nrf_load_opts *o);

/* Loads DIR/transforms_<split>.json (Blender/NeRF synthetic format). */
nrf_status nrf_dataset_load_blender(nrf_dataset *ds, const char *dir, const nrf_load_opts *o);
void nrf_dataset_free(nrf_dataset *ds);
/* Records the file name (without its folders) of view k's image at path; allocates the table
 * on first use. NRF_ERR_NOMEM on failure. */
nrf_status nrf_dataset_set_name(nrf_dataset *ds, int k, const char *path);
/* View k's name, or "view K" (buf) when none was recorded. */
const char *nrf_dataset_name(const nrf_dataset *ds, int k, char *buf, size_t cap);

/* Colour of pixel (x, y) of image k composited on bg (RGB in [0,1]). */
static inline void nrf_dataset_pixel(const nrf_dataset *ds, int k, int x, int y, const float bg[3],
                                     float out[3]) {
    const uint8_t *p = ds->pixels + ds->offset[k] + ((size_t)y * ds->cams[k].w + x) * 4;
    float a = p[3] * (1.0f / 255.0f);
    for (int c = 0; c < 3; c++) out[c] = p[c] * (1.0f / 255.0f) + (1.0f - a) * bg[c];
}

/* Premultiplies straight RGBA src and area-averages it by the integer factor f into the
 * w x h premultiplied image dst (w <= src->w / f, h <= src->h / f). Shared by the loaders. */
void nrf_premultiply_area(uint8_t *dst, const nrf_image *src, int f, int w, int h);

nrf_status nrf_parse_background(const char *s, nrf_background *bg);
void nrf_background_rgb(nrf_background b, float rgb[3]);

#endif
