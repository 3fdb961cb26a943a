/* A parsed capture before any image is read: one record per frame (image path, pose, intrinsics,
 * distortion) plus what the format says about the scene (sparse points, bounds, instant-ngp
 * scale hints). Every format parser (transforms.json, COLMAP, LLFF) fills one of these; a
 * single stage (scene/load.c) then normalises the scene, splits it and reads the images.
 * Parsers never allocate from a size read in a file before checking it against a limit and
 * against the file's size. */
#ifndef NRF_SCENE_DESC_H
#define NRF_SCENE_DESC_H

#include "core/limits.h"
#include "core/status.h"
#include "scene/extras.h"

#include <stddef.h>

#define NRF_DESC_MAX_FRAMES NRF_DEFAULT_MAX_FRAMES /* default of NERFC_MAX_FRAMES */
#define NRF_DESC_MAX_POINTS NRF_DEFAULT_MAX_POINTS /* default of NERFC_MAX_POINTS */
#define NRF_DESC_MAX_CAMERAS 100000

typedef enum {
    NRF_CAM_PINHOLE = 0, /* no distortion */
    NRF_CAM_OPENCV = 1,  /* radial k1 k2 k3 (k4 unused) + tangential p1 p2 (OpenCV/COLMAP) */
    NRF_CAM_FISHEYE = 2  /* OpenCV fisheye (equidistant) k1..k4 */
} nrf_cam_model;

typedef enum {
    NRF_SPLIT_ANY = -1,
    NRF_SPLIT_TRAIN = 0,
    NRF_SPLIT_VAL = 1,
    NRF_SPLIT_TEST = 2
} nrf_split;

typedef struct {
    char *image;             /* resolved path of the image file (malloc'ed) */
    char *mask;              /* resolved path of a mask image, or NULL (malloc'ed) */
    nrf_frame_extras ex;     /* depth and inpaintings (scene/extras.h; its mask is in mask) */
    double c2w[16];          /* camera-to-world, row-major 4x4, OpenGL convention
                                (docs/conventions.md: looks down -z, +y up); rigid */
    double fx, fy, cx, cy;   /* pixels, for an image of w x h */
    int w, h;                /* size the intrinsics refer to; 0 = take it from the image file */
    int model;               /* nrf_cam_model */
    double k[4], p[2];       /* distortion: radial k1..k4, tangential p1 p2 */
    int split;               /* nrf_split given by the format, or NRF_SPLIT_ANY */
    double near, far;        /* per-frame depth bounds (LLFF), <= 0 when unknown */
    double angle_x, angle_y; /* field of view (radians) used when fx/fy are 0 (transforms.json
                                camera_angle_x/y with the size taken from the image) */
    uint32_t src_id;         /* the format's id of the image (COLMAP image_id), 0: none */
} nrf_frame;

typedef struct {
    char format[16]; /* "transforms", "colmap", "llff" */
    int n, cap;
    nrf_frame *frames;
    size_t n_points; /* sparse points (COLMAP points3D), world xyz, same frame as the poses */
    float *points;   /* [n_points][3] (malloc'ed) or NULL */
    /* COLMAP's tracks: the images (nrf_frame.src_id) that see point i are
     * track_img[track_off[i] .. track_off[i + 1]) (malloc'ed; NULL: none known) */
    uint32_t *track_off, *track_img;
    /* instant-ngp hints (transforms.json); has_ngp_* = 0 when absent */
    int has_aabb_scale;
    double aabb_scale;
    int has_ngp_box; /* transforms.json gave "scale"/"offset": the instant-ngp unit cube */
    double ngp_scale, ngp_offset[3];
    int n_missing;      /* frames skipped because their image file is missing */
    int forward_facing; /* LLFF: cameras all look one way (NDC rays by default) */
    int has_pre;        /* the parser moved the file's poses (LLFF recentring and scaling): */
    double pre[12];     /* x = pre x_file (row-major 3x4 similarity), so the input frame is the
                           file's and not the parser's */
} nrf_scene_desc;

void nrf_scene_desc_init(nrf_scene_desc *d);
void nrf_scene_desc_free(nrf_scene_desc *d);
/* Appends a zeroed frame (split NRF_SPLIT_ANY, model pinhole, c2w identity) and returns it,
 * or NULL when out of memory or past NRF_DESC_MAX_FRAMES (message set). */
nrf_frame *nrf_scene_desc_add(nrf_scene_desc *d);

/* Converts a COLMAP/OpenCV world-to-camera rotation (quaternion qw qx qy qz) and translation
 * into an OpenGL-convention camera-to-world matrix. */
void nrf_colmap_to_c2w(const double q[4], const double t[3], double c2w[16]);

#endif
