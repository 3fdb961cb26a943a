/* Per-frame inputs beyond the image, shared by every loader (Blender-style
 * transforms_<split>.json and transforms.json): the mask ("mask_path"), a depth map
 * ("depth_file_path", 16-bit PNG or .npy, values times "depth_unit_scale_factor" dataset units,
 * nerfstudio's convention, default 1e-3: millimetres to metres) and a user's inpaintings of the
 * masked region ("inpaint_path" colour, "inpaint_depth_path" depth in the same units as the
 * depth map).
 *
 * Depth maps hold z-depth (distance along the camera's viewing axis); 0 means no depth. In a
 * dataset they are stored as the expected ray distance in the model's units (the distance the
 * renderer's depth output has): t = z * unit * scale * |(x, y, 1)|, (x, y) the pixel centre's
 * normalised (undistorted) image coordinates and scale the loader's normalisation. */
#ifndef NRF_SCENE_EXTRAS_H
#define NRF_SCENE_EXTRAS_H

#include "core/status.h"
#include "scene/camera.h"
#include "scene/dataset.h"

#include <cjson/cJSON.h>

#define NRF_DEPTH_UNIT_DEFAULT 1e-3

typedef struct {
    char *mask, *depth, *inpaint, *inpaint_depth; /* resolved paths, or NULL (malloc'ed) */
    double depth_unit;                            /* dataset units per stored depth value */
} nrf_frame_extras;

/* "depth_unit_scale_factor" of obj (a file's top level or a frame) into *unit when present:
 * 0 absent, 1 read, -1 malformed (message set, naming file and where). */
int nrf_extras_unit(const char *file, const char *where, const cJSON *obj, double *unit);
/* Reads the extras of frame object fr (paths relative to dir); unit: the file's depth unit
 * (a frame's own "depth_unit_scale_factor" overrides it). Every named file must exist. */
nrf_status nrf_extras_parse(const char *file, const char *where, const char *dir, const cJSON *fr,
                            double unit, nrf_frame_extras *ex);
void nrf_extras_free(nrf_frame_extras *ex);
int nrf_extras_any(const nrf_frame_extras *ex);

/* Allocates the per-pixel arrays of ds (ds->n_pixels pixels) that any of the n extras need
 * (mask set to 1 = kept, depths to 0 = none, inpaintings to 0; ds->given with inpaintings). */
nrf_status nrf_extras_alloc(nrf_dataset *ds, const nrf_frame_extras *ex, int n, size_t stride);
/* Reads frame k's extras into ds (its arrays allocated by nrf_extras_alloc) for the view's camera
 * (w x h after downscaling). Files may be at the view's size or any integer multiple of it (the
 * full-size files of a --downscale run): masks by majority, depths by the mean of the valid
 * values of each block, colours by the mean. model_per_unit: the loader's scale (model units per
 * dataset unit). */
nrf_status nrf_extras_load_view(nrf_dataset *ds, int k, const nrf_frame_extras *ex,
                                double model_per_unit);

/* Reads a depth map (16-bit PNG or .npy of shape [h][w] or [h][w][1]) for camera cam (file at
 * its size or an integer multiple) into t [cam->w * cam->h]: ray distances in model units as
 * described above, 0 where the file has no valid (positive, finite) depth. */
nrf_status nrf_depth_read(const char *path, double unit, const nrf_camera *cam,
                          double model_per_unit, float *t);
/* |(x, y, 1)| of pixel (px, py) (continuous pixel coordinates): ray distance per unit z-depth. */
float nrf_camera_ray_len(const nrf_camera *cam, float px, float py);
/* Scale of a normalising similarity (row-major 3x4): the length of its first column. */
double nrf_xform_scale(const float xform[12]);

#endif
