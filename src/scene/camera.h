/* Pinhole cameras and ray generation. Convention (docs/conventions.md): camera-to-world in the
 * OpenGL/Blender frame, the camera looks down its local -z with +y up and +x right. The ray
 * through pixel (i, j) passes through the pixel centre (i + 0.5, j + 0.5); its camera-space
 * direction is ((i + 0.5 - cx) / fx, -(j + 0.5 - cy) / fy, -1). Ray directions are unit length
 * and distances along rays (near, far, t, depth) are metric in world units. */
#ifndef NRF_SCENE_CAMERA_H
#define NRF_SCENE_CAMERA_H

#include "core/status.h"

typedef struct {
    float c2w[12]; /* row-major 3x4: rotation columns are the camera x, y, z axes; last column the
                      centre */
    float fx, fy, cx, cy;
    int w, h;
    int model;        /* 0 pinhole, 1 OpenCV radial-tangential, 2 OpenCV fisheye (scene/desc.h) */
    float k[4], p[2]; /* distortion: radial k1..k4, tangential p1 p2 (pixels are distorted) */
} nrf_camera;

/* Undistorts normalised OpenCV image coordinates (x right, y down, z = 1) in place: inverts the
 * camera's distortion model by fixed-point iteration (OpenCV's undistortPoints scheme). */
void nrf_camera_undistort(const nrf_camera *c, float *x, float *y);

/* The inverse of nrf_camera_ray for a world point p: its continuous pixel coordinates through
 * the camera's distortion (the forward model that nrf_camera_undistort inverts); 0 when it is
 * behind the camera or off the image. */
int nrf_camera_project(const nrf_camera *c, const float p[3], float *px, float *py);

/* The undistorted image-plane point xy [2] (x right, y down, at z = 1) of pixel (px, py) in
 * continuous pixel coordinates. */
static inline void nrf_camera_plane(const nrf_camera *c, float px, float py, float xy[2]) {
    float x = (px - c->cx) / c->fx, y = (py - c->cy) / c->fy;
    if (c->model) nrf_camera_undistort(c, &x, &y);
    xy[0] = x, xy[1] = y;
}

/* Origin and unit direction of the ray through the image-plane point xy (nrf_camera_plane). */
static inline void nrf_camera_ray_plane(const nrf_camera *c, const float xy[2], float o[3],
                                        float d[3]) {
    float x = xy[0], y = -xy[1], z = -1.0f;
    const float *m = c->c2w;
    float dx = m[0] * x + m[1] * y + m[2] * z;
    float dy = m[4] * x + m[5] * y + m[6] * z;
    float dz = m[8] * x + m[9] * y + m[10] * z;
    float inv = 1.0f / __builtin_sqrtf(dx * dx + dy * dy + dz * dz);
    d[0] = dx * inv, d[1] = dy * inv, d[2] = dz * inv;
    o[0] = m[3], o[1] = m[7], o[2] = m[11];
}

/* Origin and unit direction of the ray through pixel (px, py) given in continuous pixel
 * coordinates (the centre of pixel (i, j) is (i + 0.5, j + 0.5)). */
static inline void nrf_camera_ray(const nrf_camera *c, float px, float py, float o[3], float d[3]) {
    float xy[2];
    nrf_camera_plane(c, px, py, xy);
    nrf_camera_ray_plane(c, xy, o, d);
}

/* Checks that a 4x4 (row-major) transform is finite, rigid (orthonormal rotation, det +1 within
 * tol) with last row 0 0 0 1. Returns NRF_OK or NRF_ERR_FORMAT with a message (no file name). */
nrf_status nrf_check_rigid(const double m[16], double tol);

/* Camera looking from eye at target with world up (for orbits). */
void nrf_camera_look_at(nrf_camera *c, const float eye[3], const float target[3],
                        const float up[3]);

#endif
