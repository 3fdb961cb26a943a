/* COLMAP sparse-model parser: cameras, images and points3D in COLMAP's binary (.bin) or text
 * (.txt) form, into a nrf_scene_desc (scene/desc.h).
 *
 * Each of the three files is read as .bin when that exists, else as .txt; points3D is optional.
 * One frame per image in images.*, sorted by image name; frame.image = image_dir + "/" + name;
 * intrinsics and w, h from the image's camera (COLMAP's pixel convention, centre of the top-left
 * pixel at (0.5, 0.5), is the project's, so cx, cy are copied as they are); c2w from the
 * world-to-camera quaternion and translation via nrf_colmap_to_c2w. Supported camera models:
 * SIMPLE_PINHOLE, PINHOLE (-> NRF_CAM_PINHOLE), SIMPLE_RADIAL, RADIAL, OPENCV (-> NRF_CAM_OPENCV,
 * k[0] = k1, k[1] = k2, p[0] = p1, p[1] = p2) and OPENCV_FISHEYE (-> NRF_CAM_FISHEYE, k1..k4).
 *
 * The files are untrusted: they are read whole with a size limit, every count is checked against
 * the NRF_DESC_MAX_* limits and against the bytes left before anything is allocated, and every
 * malformed record is refused with a one-line message naming the file, the record (and byte
 * offset or line) and what was expected. */
#ifndef NRF_SCENE_COLMAP_H
#define NRF_SCENE_COLMAP_H

#include "core/status.h"
#include "scene/desc.h"

#include <stddef.h>

#define NRF_COLMAP_MAX_BYTES (512ull << 20)      /* cameras.*, images.* */
#define NRF_COLMAP_MAX_POINTS_BYTES (2ull << 30) /* points3D.* */
#define NRF_COLMAP_MAX_NAME 4095                 /* image name length in bytes */
#define NRF_COLMAP_MAX_SIDE (1 << 20)            /* camera width / height in pixels */

/* Finds the model folder of a dataset: the first of DIR/sparse/0, DIR/sparse,
 * DIR/colmap/sparse/0, DIR/distorted/sparse/0 and DIR itself that holds cameras.bin and
 * images.bin, or cameras.txt and images.txt. Writes it to model_dir (cap bytes). NRF_ERR_IO
 * with a message when there is none, NRF_ERR_ARG when the path does not fit. */
nrf_status nrf_colmap_find(const char *dir, char *model_dir, size_t cap);

/* Reads the model in model_dir into d, which is initialised here (any previous contents are
 * not freed). Format "colmap". image_dir may be NULL or "" (frame.image = name). Image names
 * must be relative, without ".." components or control characters, and unique. On error d is
 * left empty (nrf_scene_desc_free'd) and the message is set. */
nrf_status nrf_colmap_load(nrf_scene_desc *d, const char *model_dir, const char *image_dir);

#endif
