/* A built-in synthetic scene ("nerfc demo"), ray traced analytically and written as a
 * Blender / NeRF-synthetic-format dataset, so the normal dataset loader reads it.
 *
 * Scene (world units, +z up as in Blender): everything lies inside the cube [-1.2, 1.2]^3.
 * A textured disk of radius 1.2 at z = -0.5 (checker, with a rim band) carries a sphere with a
 * longitude/latitude checker, an axis-aligned box with diagonal stripes, a capped cylinder with
 * horizontal bands (ringed top cap) and a cone with angular sectors. Shading: ambient 0.3 plus
 * Lambertian from one fixed directional light, hard shadows from a shadow ray, a very small
 * Phong highlight on the sphere only; computed in linear RGB, then sRGB-encoded for display.
 *
 * Cameras (exactly as the Blender synthetic data): camera_angle_x = 0.6911112070083618,
 * focal = 0.5 * W / tan(0.5 * camera_angle_x); transform_matrix is camera-to-world, the camera
 * looks down its local -z with +y up (OpenGL convention). Every camera sits at radius 4 from the
 * origin, looks at the origin with world up +z. Train views: a seeded, jittered Fibonacci spiral
 * over elevations 15..60 degrees; val: a ring at 45 degrees; test: a ring at 30 degrees (each
 * ring with a seeded azimuth offset), so held-out views differ from training views. With
 * near 2 and far 6 the whole scene is inside every view frustum and depth range.
 *
 * Ray for pixel (i, j) (column i, row j from the top), sample position (x, y) with the pixel
 * centre at (i + 0.5, j + 0.5): camera-space direction ((x - W/2)/f, -(y - H/2)/f, -1), rotated
 * by the c2w rotation, origin = c2w translation. */
#ifndef NRF_SCENE_SYNTH_H
#define NRF_SCENE_SYNTH_H

#include "core/status.h"

#include <stdint.h>

#define NRF_SYNTH_CAMERA_ANGLE_X 0.6911112070083618
#define NRF_SYNTH_RADIUS 4.0
#define NRF_SYNTH_MAX_SPP 16       /* samples_per_pixel limit (per axis) */
#define NRF_SYNTH_MAX_VIEWS 100000 /* per split */

typedef struct {
    int width, height;          /* default 100 x 100 */
    int n_train, n_val, n_test; /* default 60, 10, 20; n_train >= 1, the others >= 0 */
    int samples_per_pixel;      /* supersampling per axis: s -> s*s stratified jittered samples
                                   (default 2); 1 = one sample at the pixel centre, no jitter */
    uint64_t seed;              /* camera placement and jitter; default 0 */
    /* The object-removal scene (nerfc demo --removal): a banded column (radius 0.22, from the
     * disk up to z = 0.95, at (0, 0.1), casting no shadow) stands between the others.
     * 0: no column, and none of the files below (the default); 1: the training views show it,
     * each with "mask_path" (0 where any sample of a pixel sees the column) and the val and test
     * views do not, with masks of where it would be; 2: no view shows it (the reference run),
     * the val and test views with the same masks. With 1 or 2 every view has "depth_file_path"
     * (16-bit z-depth of the pixel centre's ray, "depth_unit_scale_factor" 1e-4; 0: a miss). */
    int extra_object;
    /* With extra_object: the cameras' azimuths span this many degrees around -90 (a capture
     * from one side, which leaves what the column hides unseen; 0: the full circle). */
    double arc_deg;
} nrf_synth_opts;

void nrf_synth_opts_default(nrf_synth_opts *o);

/* Writes DIR/transforms_{train,val,test}.json and DIR/{train,val,test}/r_<i>.png (RGBA, 8-bit,
 * straight alpha: colour = mean colour of the covered samples, alpha = covered fraction; pixels
 * with no coverage are (0,0,0,0)). Creates DIR as needed; every file is written atomically.
 * Output depends only on the options (not on the OpenMP thread count). */
nrf_status nrf_synth_write(const char *dir, const nrf_synth_opts *o);

/* Traces one ray (origin o, unit direction d). Returns alpha (1 if it hits the scene, else 0)
 * and the display (sRGB-encoded) colour in [0,1] in rgb (0,0,0 on a miss). */
float nrf_synth_trace(const float o[3], const float d[3], float rgb[3]);

/* Camera-to-world matrix (row-major 4x4) of view k of a split ("train", "val" or "test") with
 * n views; the same matrices nrf_synth_write stores. Returns NRF_ERR_ARG on a bad split/index. */
nrf_status nrf_synth_camera(const char *split, int k, int n, uint64_t seed, double c2w[16]);

#endif
