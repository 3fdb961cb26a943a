/* LLFF captures (Mildenhall et al. 2019; the format of the NeRF "real forward-facing" scenes):
 * DIR/poses_bounds.npy holds N rows of 17 values, a row-major 3x5 matrix [R | t | hwf] per
 * image followed by the near and far depth bounds, and DIR/images[_<factor>]/ the images.
 * The loader follows load_llff.py of the original NeRF code:
 *   - the rotation columns of poses_bounds are [down, right, backwards]; they are reordered to
 *     [right, up, backwards] by poses = [col1, -col0, col2, t], which is the OpenGL convention
 *     of docs/conventions.md;
 *   - hwf = (H, W, focal) at the resolution poses_bounds was made for;
 *   - bounds and translations are scaled by 1 / (min bound * 0.75), so the smallest near bound
 *     becomes 1 / 0.75;
 *   - the poses are recentred: the average pose (mean centre, normalised mean z axis, mean y
 *     axis as up) is computed and every pose is multiplied on the left by its inverse. */
#ifndef NRF_SCENE_LLFF_H
#define NRF_SCENE_LLFF_H

#include "scene/desc.h"

#define NRF_LLFF_BD_FACTOR 0.75
#define NRF_LLFF_MAX_DOWNSCALE 64

/* Fills d (which need not be initialised: it is reset first, and left empty on failure) from
 * the LLFF capture in dir. Images are the *.png, *.jpg, *.jpeg, *.PNG, *.JPG regular files
 * (names starting with '.' skipped) of one folder, sorted by strcmp; their number must equal
 * the number of poses.
 *   downscale > 1 and DIR/images_<downscale>/ exists: that folder is used; the first image is
 *     read for its size (w, h of every frame) and the intrinsics are scaled by the actual
 *     factor (fx = focal * w / W, fy = focal * h / H, cx = w / 2, cy = h / 2);
 *   otherwise DIR/images/: w = h = 0 (the size is taken from the files, and the later stage
 *     downsamples); fx = fy = focal, cx = W / 2, cy = H / 2 from hwf.
 * Frames get c2w (OpenGL, rigid, scaled and recentred), per-frame near/far (scaled), split
 * NRF_SPLIT_ANY; d->format is "llff" and d->forward_facing = 1. downscale must be in
 * [1, NRF_LLFF_MAX_DOWNSCALE]. */
nrf_status nrf_llff_load(nrf_scene_desc *d, const char *dir, int downscale);

/* render_path_spiral of load_llff.py for the frames of d (as loaded above): about the average
 * pose, looking at the focus depth 1 / ((1 - 0.75) / close + 0.75 / inf) with close = 0.9 *
 * smallest bound and inf = 5 * largest bound, radii the 90th percentile of |centre| per axis,
 * 2 rotations, zrate 0.5, up = normalised mean y axis. Writes n_frames row-major 4x4 rigid
 * camera-to-world matrices (OpenGL convention) to c2w; does nothing when d has no frames or
 * n_frames <= 0. */
void nrf_llff_spiral(const nrf_scene_desc *d, int n_frames, double (*c2w)[16]);

#endif
